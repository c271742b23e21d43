"""``handover-studio bench-labels``: propagate a box over N frames of a recording, with a peer tracker.

The default propagator is the fast tracker (its Siamese matcher runs asynchronously, so not every
frame waits for NanoTrack). The issue's target: 300 frames of 640x480 in <= 5 s (CVAT's tracker runs
one frame per request, seconds each). Times include decoding every JPEG frame of the recording and
writing the keys to SQLite. NanoTrack and the fast tracker need the ONNX weights (``--models-dir`` or
``$HANDOVER_STUDIO_MODELS``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from app.commands._args import int_in


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-labels",
        help="time tracker-assisted propagation over 300 frames of 640x480 (and a peer, CSRT)",
        description=__doc__,
    )
    p.add_argument("--frames", type=int_in(2, 100_000), default=300)
    p.add_argument("--width", type=int_in(16, 4096), default=640)
    p.add_argument("--height", type=int_in(16, 4096), default=480)
    p.add_argument("--backend", default="fast", help="the propagator to time (fast, nanotrack, csrt, kcf)")
    p.add_argument("--peer", default="csrt", help="the propagator to compare with ('' for none)")
    p.add_argument("--models-dir", default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from app.labels.propagation import propagate
    from app.labels.store import LabelStore
    from app.labels.synthetic import write_scene
    from app.recording.reader import Recording
    from pipelines.metrics import iou

    out: dict[str, Any] = {"frames": args.frames, "size": f"{args.width}x{args.height}"}
    with tempfile.TemporaryDirectory() as tmp:
        rec_path = Path(tmp) / "bench_labels.mcap"
        truth = write_scene(rec_path, args.frames, args.width, args.height)
        with Recording.open(rec_path) as rec:
            t0 = time.perf_counter()
            for i in range(len(rec)):
                rec.frame(i)
            out["decode_s"] = round(time.perf_counter() - t0, 3)
        for name in [args.backend] + ([args.peer] if args.peer else []):
            store = LabelStore(tmp, author="bench", db_path=Path(tmp) / f"{name}.sqlite")
            key = "bench_labels.mcap"
            store.set_box(key, 1, 0, tuple(truth[0]))
            # a fresh reader per run: its frame cache must not favour the second tracker
            with Recording.open(rec_path, cache_bytes=1 << 20) as rec:
                res = propagate(
                    store,
                    key,
                    1,
                    rec.frame,
                    0,
                    args.frames - 1,
                    backend=name,
                    models_dir_path=args.models_dir,
                )
            labels = store.resolve(key, 1, args.frames)
            boxes = np.array([lab.box_xywh if lab and lab.box_xywh else (np.nan,) * 4 for lab in labels])
            out[name] = {
                "seconds": round(res.seconds, 3),
                "fps": round(res.fps, 1),
                "frames_propagated": len(res.keys),
                "reason": res.reason,
                "mean_iou_vs_truth": round(float(iou(boxes, truth).mean()), 3),
            }
            store.close()
    if args.peer and args.peer in out and args.backend in out:
        out["speedup_vs_peer"] = round(out[args.peer]["seconds"] / max(out[args.backend]["seconds"], 1e-9), 2)
    out["target_s"] = 5.0
    out["meets_target"] = (
        out[args.backend]["seconds"] <= 5.0 and out[args.backend]["frames_propagated"] == args.frames - 1
    )
    if args.json:
        print(json.dumps(out))
    else:
        print(f"propagation over {args.frames} frames of {out['size']} (decode alone {out['decode_s']} s):")
        for name in [args.backend] + ([args.peer] if args.peer else []):
            r = out[name]
            print(
                f"  {name:10s} {r['seconds']:7.2f} s  {r['fps']:6.1f} fps  {r['frames_propagated']} frames ({r['reason']})"
                f"  mean IoU vs truth {r['mean_iou_vs_truth']:.3f}"
            )
        if "speedup_vs_peer" in out:
            print(f"  {args.backend} is {out['speedup_vs_peer']}x the speed of {args.peer}")
        print(f"  target <= 5 s: {'met' if out['meets_target'] else 'NOT met'}")
    return 0
