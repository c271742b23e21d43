"""``handover-studio pose REC.mcap --out DIR``: run the occlusion-pose pipeline on every frame of a recording
and write ``predictions.csv``, ``stages.csv`` and (with joint ground truth) ``metrics.json``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.commands._args import positive_int
from app.commands._image_limit import add_max_image_pixels
from app.commands.train_pose import add_pipeline_args, pipeline_config

NO_COLOUR = "no colour image"  # PoseResult.reason of a frame without one (pipelines.occlusion_pose.runner)

STAGES: tuple[str, ...] = (
    "defisheye",
    "keypoints",
    "angles",
    "segmentation",
    "mask",
    "descriptor",
    "dnn",
    "total",
)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "pose",
        help="predict the robot's 14 arm joints per frame (occlusion-pose pipeline)",
        description="Run de-fisheye, keypoints, arm correction, object mask, descriptors and the DNN on every "
        "frame; write DIR/predictions.csv, DIR/stages.csv and, when the recording has joint ground truth, "
        "DIR/metrics.json (mae_deg, rmse_deg, rt_s_median, filtered_frames).",
    )
    p.add_argument("recording", help="an .mcap recording, or a video file (colour only: mediapipe keypoints)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--model", default=None, metavar="MODEL.pt", help="default: the project's trained model")
    p.add_argument("--every", type=positive_int, default=1, help="process every N-th frame")
    add_pipeline_args(p)
    add_max_image_pixels(p)
    p.set_defaults(func=run)


def write_outputs(
    out: Path, results: list[Any], gts: list[Any], joint_names: tuple[str, ...]
) -> dict[str, Any]:
    """predictions.csv, stages.csv and (when there is ground truth) metrics.json; returns the metrics.

    Each file is written under a temporary name; all are renamed together once every one is complete."""
    from app.atomic import Outputs
    from pipelines.common.errors import HandoverStudioError

    if out.exists() and not out.is_dir():
        raise HandoverStudioError(f"--out {out}: a file is there; the output is a folder")
    try:
        with Outputs() as outs:
            metrics = _write(outs, out, results, gts, joint_names)
            outs.commit()
    except OSError as e:
        raise HandoverStudioError(
            f"{e.filename or out}: cannot write the output: {e.strerror or e}"
        ) from None
    return metrics


def _write(
    outs: Any, out: Path, results: list[Any], gts: list[Any], joint_names: tuple[str, ...]
) -> dict[str, Any]:
    import csv
    import json

    import numpy as np

    from pipelines.occlusion_pose.train import joint_errors_deg

    with open(outs.path(out / "predictions.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "log_time_ns", *joint_names])
        for r in results:
            vals = ["" if r.joints_deg is None else f"{r.joints_deg[n]:.3f}" for n in joint_names]
            w.writerow([r.index, r.t_ns, *vals])
    with open(outs.path(out / "stages.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "log_time_ns", "keypoints_found", "filtered", "reason", "correction_left",
                    "correction_right", "mask_found", "mask_x", "mask_y", "mask_w", "mask_h",
                    *[f"{s}_ms" for s in STAGES]])  # fmt: skip
        for r in results:
            box = ["", "", "", ""] if r.mask_box_xywh is None else [int(v) for v in r.mask_box_xywh]
            w.writerow([r.index, r.t_ns, r.keypoints_found, int(r.filtered), r.reason,
                        int(r.correction_applied.get("left", False)), int(r.correction_applied.get("right", False)),
                        int(r.mask is not None), *box,
                        *[f"{r.latency_ms.get(s, 0.0):.3f}" for s in STAGES]])  # fmt: skip
    metrics: dict[str, Any] = {
        "frames": len(results),
        "filtered_frames": int(sum(r.filtered for r in results)),
        "rt_s_median": float(np.median([r.latency_ms["total"] for r in results]) / 1000.0)
        if results
        else None,
        "mask_found_frames": int(sum(r.mask is not None for r in results)),
    }
    pairs = [(r, g) for r, g in zip(results, gts, strict=True) if np.all(np.isfinite(g))]
    if pairs:
        ok = [(r, g) for r, g in pairs if not r.filtered and r.joints_deg is not None]
        pred = np.array([[r.joints_deg[n] for n in joint_names] for r, _ in ok]).reshape(-1, len(joint_names))
        gt = np.array([g for _, g in ok]).reshape(-1, len(joint_names))
        metrics.update(joint_errors_deg(pred, gt))
        metrics["evaluated_frames"] = len(ok)
        outs.write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    return metrics


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from app.eval.pose_features import run_recording
    from app.recording.sources import open_source
    from pipelines.occlusion_pose.runner import PosePipeline

    config = pipeline_config(args)
    if not Path(args.recording).exists():  # before the model and its backends load
        from pipelines.common.errors import HandoverStudioError

        raise HandoverStudioError(f"{args.recording}: no such recording")
    pipe = PosePipeline(config, model_path=Path(args.model) if args.model else None)
    if pipe.model is None:
        from pipelines.common.errors import HandoverStudioError

        raise HandoverStudioError("no pose model: pass --model MODEL.pt (train one with train-pose)")
    with open_source(Path(args.recording)) as rec:
        n = len(rec)
    # progress on a terminal only: a script's stderr keeps just the one line an error prints
    with tqdm(total=(n + args.every - 1) // args.every, desc="pose", unit="frame", disable=None) as bar:
        results, gts, _ = run_recording(
            Path(args.recording), pipe, every=args.every, on_result=lambda _r: bar.update(1)
        )
    if results and all(r.reason == NO_COLOUR for r in results):
        from pipelines.common.errors import HandoverStudioError

        raise HandoverStudioError(
            f"{args.recording}: no frame could be used: none of its {len(results)} frames has a decodable "
            "colour image; nothing written"
        )
    metrics = write_outputs(Path(args.out), results, gts, pipe.model.joint_names)
    print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in metrics.items()))
    return 0
