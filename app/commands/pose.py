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
    p.add_argument(
        "--tracker",
        action="store_true",
        help="run the fast tracker beside it (every frame); its box is the object box the mask is sought "
        "in, as in the dashboard with both pipelines on",
    )
    p.add_argument(
        "--init-box",
        default=None,
        metavar="X,Y,W,H",
        help="with --tracker: its first box in pixels; default: the recording's ground-truth box of frame 0 "
        "when it has one (as the dashboard starts it), else the tracker's detector",
    )
    p.add_argument(
        "--tracker-set",
        action="append",
        default=[],
        dest="tracker_overrides",
        metavar="NAME=VALUE",
        help="with --tracker: any TrackerConfig field (repeatable); siamese_mode is lockstep unless set "
        "here (deterministic, as `track`)",
    )
    p.add_argument(
        "--models-dir",
        default=None,
        help="model weights folder (default: $HANDOVER_STUDIO_MODELS, else ../shared/models beside the repository)",
    )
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
                    "object_box_x", "object_box_y", "object_box_w", "object_box_h",
                    *[f"{s}_ms" for s in STAGES]])  # fmt: skip
        for r in results:
            box = ["", "", "", ""] if r.mask_box_xywh is None else [int(v) for v in r.mask_box_xywh]
            given = r.extras.get("object_box")  # the tracker's, with --tracker
            obox = ["", "", "", ""] if given is None else [f"{v:.2f}" for v in given]
            w.writerow([r.index, r.t_ns, r.keypoints_found, int(r.filtered), r.reason,
                        int(r.correction_applied.get("left", False)), int(r.correction_applied.get("right", False)),
                        int(r.mask is not None), *box, *obox,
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


def tracker_config(items: list[str]) -> Any:
    """The tracker ``pose --tracker`` runs: TrackerConfig with ``--tracker-set`` applied, lockstep unless
    set (a wrong field or value fails before anything loads)."""
    from app.commands._overrides import apply_overrides, parse_overrides
    from pipelines.fast_tracking.config import TrackerConfig

    overrides = {"siamese_mode": "lockstep", **parse_overrides(TrackerConfig, items)}
    cfg = apply_overrides(TrackerConfig(), overrides)
    cfg.check()
    return cfg


def first_box(rec: Any, given: str | None) -> tuple[float, float, float, float] | None:
    """The tracker's first box: ``--init-box``, else frame 0's ground-truth box (the dashboard's start),
    else None (its detector starts it)."""
    from app.commands.track import check_box_on_image, parse_box
    from app.server.workers import gt_box_of

    frame = rec.frame(0)
    box = parse_box(given) if given else gt_box_of(frame)
    if box is not None and given and frame.color is not None:
        check_box_on_image(box, frame.color.shape[1], frame.color.shape[0], "--init-box")
    return box


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from app.eval.pose_features import run_recording
    from app.recording.sources import open_source
    from pipelines.common.errors import HandoverStudioError
    from pipelines.occlusion_pose.runner import PosePipeline

    config = pipeline_config(args)
    if (args.init_box or args.tracker_overrides) and not args.tracker:
        raise HandoverStudioError("--init-box and --tracker-set need --tracker")
    tcfg = tracker_config(args.tracker_overrides) if args.tracker else None
    if not Path(args.recording).exists():  # before the model and its backends load
        raise HandoverStudioError(f"{args.recording}: no such recording")
    models_dir = Path(args.models_dir) if args.models_dir else None
    pipe = PosePipeline(config, model_path=Path(args.model) if args.model else None, models_dir=models_dir)
    if pipe.model is None:
        raise HandoverStudioError("no pose model: pass --model MODEL.pt (train one with train-pose)")
    with open_source(Path(args.recording)) as rec:
        n = len(rec)
        init_box = first_box(rec, args.init_box) if n and tcfg is not None else None
    tracker = None
    if tcfg is not None:
        from pipelines.fast_tracking.runner import FastTracker

        tracker = FastTracker(tcfg, models_dir=pipe.models_dir)
    # progress on a terminal only: a script's stderr keeps just the one line an error prints
    with tqdm(total=(n + args.every - 1) // args.every, desc="pose", unit="frame", disable=None) as bar:
        results, gts, _ = run_recording(
            Path(args.recording), pipe, every=args.every, on_result=lambda _r: bar.update(1),
            tracker=tracker, init_box=init_box,
        )  # fmt: skip
    if results and all(r.reason == NO_COLOUR for r in results):
        raise HandoverStudioError(
            f"{args.recording}: no frame could be used: none of its {len(results)} frames has a decodable "
            "colour image; nothing written"
        )
    metrics = write_outputs(Path(args.out), results, gts, pipe.model.joint_names)
    print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in metrics.items()))
    return 0
