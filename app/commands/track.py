"""``handover-studio track REC --out DIR``: run the fast tracker over a recording (or a video file).

Writes ``DIR/boxes.txt`` (GOT-10k results: ``x,y,w,h`` per colour frame, ``0,0,0,0`` where there is
no box), ``DIR/stages.csv`` (per frame: each source's box, the filter's box and covariance, the
Siamese score and delay, per-stage latency) and, when ground truth is found, ``DIR/metrics.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from app.atomic import Outputs
from app.commands._args import positive_int
from app.commands._image_limit import add_max_image_pixels
from app.commands._overrides import add_set_option
from app.recording.sources import VIDEO_SUFFIXES, VideoSource, open_source  # noqa: F401 (re-exported)

log = logging.getLogger(__name__)

LATENCY_COLUMNS = ("init", "flow", "depth", "kalman", "grasp", "fused", "siamese_worker")


# pipelines.fast_tracking.config.ABLATIONS, spelled here so --help needs no heavy import (a test checks)
ABLATION_CHOICES = ("full", "siamese", "siamese_flow", "siamese_flow_depth", "compensated", "simple")
FLOW_MEASURE_CHOICES = ("auto", "box", "motion")  # = config.FLOW_MEASURES, likewise
SIZE_DISTANCE_CHOICES = ("box", "segment")  # = config.SIZE_DISTANCES, likewise
DEPTH_SEGMENT_CHOICES = ("parts", "best")  # = config.DEPTH_SEGMENTS, likewise


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "track",
        help="run the fast handover tracker over a recording; boxes, per-stage CSV and metrics",
        description="Run the fast tracker (detector / wrist init, optical flow, depth segmentation, THOR "
        "Siamese worker, adaptive delay-compensated Kalman filter, cuboid grasp) over REC (.mcap, or a video "
        "file). Writes DIR/boxes.txt (GOT-10k), DIR/stages.csv and, with ground truth, DIR/metrics.json.",
    )
    p.add_argument("recording", help="an .mcap recording (or a video file: colour only)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--init-box",
        default=None,
        metavar="X,Y,W,H",
        help="initial box in pixels; 'gt' = the first ground-truth box; default: detector, then wrist keypoints",
    )
    p.add_argument(
        "--gt",
        default=None,
        help="ground truth: a GOT-10k folder or groundtruth.txt (default: the recording's gt topic, else NAME.gt/)",
    )
    p.add_argument(
        "--models-dir",
        default=None,
        help="model weights folder (default: $HANDOVER_STUDIO_MODELS, else ../shared/models beside the repository)",
    )
    p.add_argument(
        "--matcher",
        default="nanotrack-thor",
        help="Siamese matcher: nanotrack-thor (NanoTrack v2 ONNX, shared search), nanotrack (cv2.TrackerNano) or ncc",
    )
    p.add_argument(
        "--ablation", default="full", choices=ABLATION_CHOICES, help="tracker variant (paper Table 2)"
    )
    p.add_argument(
        "--flow-measure",
        default="motion",
        choices=FLOW_MEASURE_CHOICES,
        help="what the flow gives the filter: its box, its motion only, or auto (the box while its "
        "features lie inside the object, the motion when they sit on its outline)",
    )
    p.add_argument(
        "--depth-size-distance",
        default="box",
        choices=SIZE_DISTANCE_CHOICES,
        help="where depth's size measure takes the object's distance: the near depth in the predicted "
        "box's centre (sized from the initial box on), or the depth segment's median (sized from the "
        "first plausible segment on)",
    )
    p.add_argument(
        "--depth-segment",
        default="parts",
        choices=DEPTH_SEGMENT_CHOICES,
        help="which depth segments are the object: the one best overlapping the prediction and the parts "
        "at its depth that complete it (a joystick's base and stick), or the best one alone (the paper's)",
    )
    p.add_argument(
        "--siamese-mode",
        default="lockstep",
        choices=("lockstep", "thread"),
        help="lockstep: Siamese every --siamese-period frames, that many frames late (deterministic); "
        "thread: a real worker thread (its delay depends on the machine)",
    )
    p.add_argument("--siamese-period", type=positive_int, default=3)
    p.add_argument("--detector", default="yolox", help="detector backend, or 'none'")
    p.add_argument(
        "--keypoints", default="mediapipe", help="keypoint backend for the wrist fallback, or 'none'"
    )
    p.add_argument("--max-frames", type=positive_int, default=None, help="stop after N frames")
    p.add_argument("--role", action="append", default=[], metavar="ROLE=TOPIC", help="override a stream role")
    add_set_option(
        p,
        "any other TrackerConfig field (repeatable; e.g. reanchor_iou=0.3, flow_std=0.04,0.12, "
        "box_in_image=off), applied after the options above",
    )
    add_max_image_pixels(p)
    p.set_defaults(func=run)


def parse_box(text: str, flag: str = "--init-box") -> tuple[float, float, float, float]:
    from pipelines.common.errors import HandoverStudioError

    try:
        vals = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        raise HandoverStudioError(f"{flag} must be x,y,w,h numbers, got {text!r}") from None
    if len(vals) != 4 or not all(abs(v) < 1e9 for v in vals) or vals[2] <= 0 or vals[3] <= 0:
        raise HandoverStudioError(f"{flag} must be x,y,w,h finite numbers with w, h > 0, got {text!r}")
    return (vals[0], vals[1], vals[2], vals[3])


def check_box_on_image(box: tuple[float, float, float, float], width: int, height: int, where: str) -> None:
    """Refuse a box that does not overlap the ``width`` x ``height`` image; warn when it crosses an edge."""
    from pipelines.common.errors import HandoverStudioError

    x, y, w, h = box
    if x >= width or y >= height or x + w <= 0 or y + h <= 0:
        raise HandoverStudioError(
            f"{where} {x:g},{y:g},{w:g},{h:g} lies outside the {width}x{height} image; nothing to track there"
        )
    if x < 0 or y < 0 or x + w > width or y + h > height:
        log.warning("%s %g,%g,%g,%g extends past the %dx%d image", where, x, y, w, h, width, height)


def load_ground_truth(
    rec_path: Path, source: Any, gt_arg: str | None
) -> tuple[np.ndarray, np.ndarray, str] | None:
    """``(boxes (N,4), absent (N,), where)`` from --gt, the recording's gt topic, or NAME.gt/; else None."""
    gt = find_ground_truth(rec_path, source, gt_arg)
    return None if gt is None else (gt.boxes, gt.absent, gt.source)


def find_ground_truth(rec_path: Path, source: Any, gt_arg: str | None) -> Any:
    """:func:`load_ground_truth` as an ``app.eval.tracking.GroundTruth`` (with cover when known)."""
    from app.eval.tracking import GroundTruth, gt_from_got10k, gt_from_topic
    from pipelines.common.errors import HandoverStudioError

    n = len(source)
    if gt_arg:
        p = Path(gt_arg)
        folder = p.parent if p.is_file() else p
        if p.is_file() and p.name != "groundtruth.txt":
            from app.labels.formats.got10k import read_box_rows

            boxes = read_box_rows(p, "--gt box file")
            if len(boxes) != n:
                raise HandoverStudioError(f"{p} has {len(boxes)} boxes, the recording has {n} frames")
            return GroundTruth(boxes, np.zeros(n, bool), str(p))
        gt = gt_from_got10k(folder, n)
        if gt is None:
            raise HandoverStudioError(f"--gt {gt_arg}: no groundtruth.txt there")
        return gt
    if hasattr(source, "roles"):
        gt = gt_from_topic(source)
        if gt is not None:
            return gt
    return gt_from_got10k(rec_path.with_suffix(".gt"), n)


def _fmt_box(b: np.ndarray | None) -> list[str]:
    return ["", "", "", ""] if b is None else [f"{v:.2f}" for v in b]


@contextlib.contextmanager
def _writing(out: Path) -> Iterator[None]:
    """OSErrors while writing the outputs (a full disk, no permission) as one line naming the file."""
    from pipelines.common.errors import HandoverStudioError

    try:
        yield
    except OSError as e:
        raise HandoverStudioError(
            f"{e.filename or out}: cannot write the output: {e.strerror or e}"
        ) from None


def track_source(
    source: Any,
    tracker: Any,
    init_box: tuple[float, float, float, float] | None,
    max_frames: int | None = None,
) -> Iterator[Any]:
    """Reset ``tracker`` on ``init_box`` (None = detect) and yield ``(frame, result)`` for each frame;
    ``result`` is None for a frame without a colour image (one that could not be decoded) or whose
    image is not the size of the first one (the tracker compares consecutive images), which the tracker
    skips."""
    tracker.reset(init_box)
    n = len(source) if max_frames is None else min(len(source), max_frames)
    size: tuple[int, ...] | None = None
    warned = False
    for i in range(n):
        frame = source.frame(i)
        if frame.color is not None:
            size = size or tuple(frame.color.shape[:2])
            if tuple(frame.color.shape[:2]) != size:
                if not warned:
                    h, w = frame.color.shape[:2]
                    log.warning(
                        "%s: frame %d is %dx%d, the first colour frame %dx%d; frames of another size are skipped",
                        getattr(source, "path", "the recording"),
                        frame.index,
                        w,
                        h,
                        size[1],
                        size[0],
                    )
                    warned = True
                yield frame, None
                continue
        yield frame, (None if frame.color is None else tracker.step(frame))


def run(args: argparse.Namespace) -> int:
    from app.commands._overrides import apply_overrides, parse_overrides
    from app.commands.info import parse_roles
    from pipelines.common.errors import HandoverStudioError
    from pipelines.fast_tracking.config import TrackerConfig
    from pipelines.fast_tracking.runner import SOURCES, FastTracker
    from pipelines.metrics import protocol_blocks, tracking_metrics

    overrides = parse_overrides(TrackerConfig, getattr(args, "overrides", []))  # a wrong one fails first
    apply_overrides(TrackerConfig(), overrides).check()
    rec_path = Path(args.recording)
    if not rec_path.exists():
        raise HandoverStudioError(f"{rec_path}: no such recording")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise HandoverStudioError(f"--out {out}: a file is there; the output is a folder")
    source = open_source(rec_path, parse_roles(args.role))
    try:
        if len(source) == 0:
            raise HandoverStudioError(
                f"{rec_path}: no colour frames to track (no colour topic, or it is empty)"
            )
        truth = find_ground_truth(rec_path, source, args.gt)
        gt = None if truth is None else (truth.boxes, truth.absent, truth.source)
        image_size: tuple[int, int] | None = None  # GOT-10k's clip bound: the colour image's size
        init_box: tuple[float, float, float, float] | None = None
        if args.init_box == "gt":
            if gt is None:
                raise HandoverStudioError(f"--init-box gt: {rec_path} has no ground truth")
            first = next(
                (i for i in range(len(gt[0])) if not gt[1][i] and np.all(np.isfinite(gt[0][i]))), None
            )
            if first != 0:
                raise HandoverStudioError(
                    f"--init-box gt: the object is not labelled in frame 0 of {rec_path}"
                )
            x, y, w, h = (float(v) for v in gt[0][0])
            init_box = (x, y, w, h)
        elif args.init_box:
            init_box = parse_box(args.init_box)
        none = ("", "none")
        cfg = TrackerConfig(
            matcher=args.matcher,
            ablation=args.ablation,
            flow_measure=args.flow_measure,
            depth_size_distance=args.depth_size_distance,
            depth_segment=args.depth_segment,
            siamese_mode=args.siamese_mode,
            siamese_period=args.siamese_period,
            detector=None if args.detector in none else args.detector,
            keypoints=None if args.keypoints in none else args.keypoints,
        )
        cfg = apply_overrides(cfg, overrides)
        tracker = FastTracker(cfg, models_dir=Path(args.models_dir) if args.models_dir else None)
        boxes: list[np.ndarray | None] = []
        fused_ms: list[float] = []
        header = ["frame", "t_ns", "x", "y", "w", "h", "var_cx", "var_cy", "var_w", "var_h"]
        for s in SOURCES:
            header += [f"{s}_x", f"{s}_y", f"{s}_w", f"{s}_h"]
        header += [
            "siamese_score",
            "siamese_delay_frames",
            "fused",
            "rejected",
            "flow_measure",
            "flow_check",
            "init_source",
            "approach_state",
            "ee_distance_m",
        ]
        header += [f"ms_{c}" for c in LATENCY_COLUMNS]
        used = 0
        # every output is written under a temporary name and renamed once the run is complete
        with Outputs() as outs, _writing(out):
            try:
                with outs.path(out / "stages.csv").open("w", newline="") as fcsv:
                    writer = csv.writer(fcsv)
                    writer.writerow(header)
                    for frame, r in track_source(source, tracker, init_box, args.max_frames):
                        if r is None:  # no colour image: an empty row, no box
                            boxes.append(None)
                            fused_ms.append(float("nan"))
                            writer.writerow([frame.index, frame.t_ns] + [""] * (len(header) - 2))
                            continue
                        if used == 0 and init_box is not None:
                            h_px, w_px = frame.color.shape[:2]
                            check_box_on_image(
                                init_box, w_px, h_px, f"--init-box ({rec_path.name} frame {frame.index}):"
                            )
                        used += 1
                        image_size = image_size or (int(frame.color.shape[1]), int(frame.color.shape[0]))
                        boxes.append(r.box_xywh)
                        fused_ms.append(r.latency_ms.get("fused", float("nan")))
                        var = [""] * 4 if r.box_cov is None else [f"{v:.3f}" for v in np.diag(r.box_cov)]
                        row = [r.index, r.t_ns, *_fmt_box(r.box_xywh), *var]
                        for s in SOURCES:
                            row += _fmt_box(r.sources.get(s))
                        row += [
                            "" if r.siamese_score is None else f"{r.siamese_score:.3f}",
                            "" if r.siamese_delay_frames is None else r.siamese_delay_frames,
                            "+".join(r.fused),
                            "+".join(r.rejected),
                            r.flow_measure,
                            f"{r.flow_check:.2f}",
                            r.init_source,
                            r.approach_state,
                            "" if r.ee_distance_m is None else f"{r.ee_distance_m:.3f}",
                        ]
                        row += [
                            f"{r.latency_ms[c]:.3f}" if c in r.latency_ms else "" for c in LATENCY_COLUMNS
                        ]
                        writer.writerow(row)
            finally:
                tracker.close()
            if used == 0:
                topic = getattr(source, "roles", {}).get("color", "")
                raise HandoverStudioError(
                    f"{rec_path}{f' [topic {topic}]' if topic else ''}: no frame could be used: none of its "
                    f"{len(boxes)} frames has a decodable colour image; nothing written"
                )
            if used < len(boxes):
                log.warning(
                    "%s: %d of %d frames have no usable colour image (not decodable, or another size); their rows are empty and their boxes 0,0,0,0",
                    rec_path,
                    len(boxes) - used,
                    len(boxes),
                )
            outs.write_text(
                out / "boxes.txt",
                "".join("0,0,0,0\n" if b is None else ",".join(f"{v:.2f}" for v in b) + "\n" for b in boxes),
            )
            summary: dict[str, Any] = {
                "recording": str(rec_path),
                "frames": len(boxes),
                "latency_ms_median": float(np.nanmedian(fused_ms)) if used else float("nan"),
                "config": dataclasses.asdict(cfg),  # every setting the run used, --set's included
            }
            if gt is not None and truth is not None:
                n = len(boxes)
                m = tracking_metrics(boxes, gt[0][:n], gt[1][:n])
                cover = None if truth.cover is None else truth.cover[:n]
                blocks = protocol_blocks(boxes, gt[0][:n], gt[1][:n], cover, image_size)
                # the flat keys are the paper block's (older readers use them); the blocks name their protocol
                flat = {k: m[k] for k in ("iou_mean", "iou_min", "precision", "ncle", "n_frames", "n_lost")}
                summary = {**flat, **summary, "gt": gt[2], **blocks}
                outs.write_text(out / "metrics.json", json.dumps(summary, indent=2) + "\n")
            outs.commit()
        print(
            f"tracked {summary['frames']} frames of {rec_path.name}: fused latency median "
            f"{summary['latency_ms_median']:.1f} ms"
            + (
                f"; IoU {summary['iou_mean']:.3f}, min IoU {summary['iou_min']:.3f}, P {summary['precision']:.3f}, "
                f"nCLE {summary['ncle']:.3f} ({gt[2]})"
                if gt is not None
                else "; no ground truth"
            )
        )
        if gt is not None:
            g, o = summary["got10k"], summary["otb"]
            print(
                f"got10k: AO {g['ao']:.3f}, SR50 {g['sr50']:.3f}, SR75 {g['sr75']:.3f} ({g['n_frames']} frames); "
                f"otb: AUC {o['success_auc']:.3f}, precision 20 px {o['precision_20px']:.3f}"
            )
        print(
            f"wrote {out / 'boxes.txt'}, {out / 'stages.csv'}" + (", metrics.json" if gt is not None else "")
        )
    finally:
        source.close()
    return 0
