"""The pose pipeline on the real labelled clips: is the person found, and is the object mask on the cup?

``python -m app.eval.pose_real [--clips NAME,...] [--every N] [--jobs J] [--out DIR] [--set FIELD=VALUE ...]
[--tracker [--tracker-set FIELD=VALUE ...]]``
prints two markdown tables per run (one row per clip, then all clips):

- **keypoints**: frames whose upper body (shoulders and arms) is in view -- every frame of these clips,
  checked on contact sheets of every 10th frame; the head is often cut off by the top of the image --
  and in how many of them the pipeline finds the person (keypoints with both shoulders and at least
  ``min_found`` of the 8 required keypoints: the frame is not filtered), how many of those needed one of
  mediapipe's retries (``PoseResult.extras["keypoint_retry"]``) and, of those, how many the landmark model
  found on a region (of a person box or of a face: ``roi*`` / ``face_roi*``) rather than a crop;
- **object mask**: the in-hand frames (:data:`IN_HAND`) and in how many of them the mask's bounding box
  has IoU >= 0.5 with the labelled box of the cup (``recordings/labels/``, GOT-10k). The label is a
  box, so the mask is compared through its bounding box (``PoseResult.mask_box_xywh``, frame pixels).

Each clip runs in a fresh pipeline, frames in order; with ``--out`` the per-frame figures go to
``DIR/<clip>.csv``. The clips live in ``../shared/data`` (third-party videos, never copied here).
"""

from __future__ import annotations

import argparse
import csv
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SHARED_DATA = REPO.parent / "shared" / "data"
LABELS = REPO / "recordings" / "labels"

#: clip name -> (video under ../shared/data, label folder under recordings/labels)
CLIPS: dict[str, tuple[str, str]] = {
    "handover_c1": ("corsmal/handover_c1.mp4", "corsmal/handover_c1"),
    "handover_c2": ("corsmal/handover_c2.mp4", "corsmal/handover_c2"),
    **{
        n: (f"corsmal_benchmark/{n}.mp4", f"corsmal_benchmark/{n}")
        for n in (
            "cup1_left_cut", "cup1_middle_cut", "cup1_right_cut", "cup2_left_cut", "cup2_middle_cut",
            "cup2_right_cut", "cup3_left_cut", "cup3_middle_cut", "cup3_right_cut", "cup4_left_cut",
            "cup4_middle_cut", "cup4_right_cut", "redcup_subject1_grasp1", "redcup_subject1_grasp2",
        )
    },
}  # fmt: skip

#: First and last in-hand frame of each clip (inclusive): from the frame the person's hand lifts the cup
#: off the table to the last frame the hand still holds it (released to the gripper, or the clip's end).
#: Read by eye from crops around the labelled box, every 5th frame (every 3rd for the two CORSMAL views,
#: where the dataset's annotation puts the start of the handover at frame 56).
IN_HAND: dict[str, tuple[int, int]] = {
    "handover_c1": (56, 76),
    "handover_c2": (56, 76),
    "cup1_left_cut": (55, 149),
    "cup1_middle_cut": (60, 135),
    "cup2_left_cut": (65, 130),
    "cup2_middle_cut": (65, 130),
    "cup2_right_cut": (65, 209),
    "cup3_left_cut": (62, 135),
    "cup3_middle_cut": (65, 145),
    "cup4_left_cut": (70, 209),
    "cup4_middle_cut": (80, 145),
    "redcup_subject1_grasp1": (65, 130),
    # the four clips labelled last, read the same way (every 5th frame)
    "cup1_right_cut": (70, 195),
    "cup3_right_cut": (60, 125),
    "cup4_right_cut": (95, 185),
    "redcup_subject1_grasp2": (60, 130),
}

IOU_THRESHOLD = 0.5


@dataclass(frozen=True)
class ClipResult:
    name: str
    frames: int
    found: int
    found_by_retry: int
    in_hand: int
    mask_found: int
    mask_ok: int
    mean_iou: float
    rows: list[dict[str, Any]]
    tracker_ok: int = 0  # in-hand frames whose tracker box has IoU >= 0.5 (0 without the tracker)
    found_by_region: int = 0  # found by the landmark model on a region (a retry named roi* / face_roi*)
    mask_ok_tracker_ok: int = 0  # ... and the mask too


def box_iou(a: np.ndarray | None, b: np.ndarray) -> float:
    """IoU of two ``(x, y, w, h)`` boxes (0 when ``a`` is None)."""
    if a is None:
        return 0.0
    ax0, ay0, aw, ah = (float(v) for v in a)
    bx0, by0, bw, bh = (float(v) for v in b)
    iw = max(0.0, min(ax0 + aw, bx0 + bw) - max(ax0, bx0))
    ih = max(0.0, min(ay0 + ah, by0 + bh) - max(ay0, by0))
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    return inter / union if union > 0 else 0.0


def load_boxes(folder: Path) -> np.ndarray:
    return np.loadtxt(folder / "groundtruth.txt", delimiter=",", ndmin=2)


def run_clip(
    name: str,
    every: int = 1,
    overrides: dict[str, Any] | None = None,
    tracker: bool = False,
    tracker_overrides: dict[str, Any] | None = None,
) -> ClipResult:
    """Run a fresh pose pipeline over ``name``'s frames in order and score it. With ``tracker``, the
    fast tracker runs beside it (started from the first labelled box, as ``bench-tracking`` starts it;
    every frame is tracked, also with ``every`` > 1; its defaults with ``tracker_overrides``) and its box
    is the pose pipeline's object box."""
    from app.eval.pose_features import pose_steps
    from app.recording.sources import open_source
    from pipelines.occlusion_pose.runner import PoseConfig, PosePipeline

    video, labels = CLIPS[name]
    gt = load_boxes(LABELS / labels)
    lo, hi = IN_HAND[name]
    pipe = PosePipeline(PoseConfig(**(overrides or {})), load_model=True)
    track = None
    if tracker:
        from pipelines.fast_tracking.config import TrackerConfig
        from pipelines.fast_tracking.runner import FastTracker

        # lockstep: the Siamese matcher in step with the frames, so the boxes do not hang on the load
        cfg = TrackerConfig(**{"siamese_mode": "lockstep", **(tracker_overrides or {})})
        track = FastTracker(cfg, models_dir=pipe.models_dir)
    x, y, w, h = (float(v) for v in gt[0])
    rows: list[dict[str, Any]] = []
    with open_source(SHARED_DATA / video) as rec:
        for frame, object_box, r in pose_steps(rec, pipe, every=every, tracker=track, init_box=(x, y, w, h)):
            i = frame.index
            iou = box_iou(r.mask_box_xywh, gt[i])
            tracker_iou = box_iou(object_box, gt[i]) if object_box is not None else float("nan")
            box = r.mask_box_xywh
            rows.append(
                {
                    "frame": i,
                    "found": int(not r.filtered),
                    "retry": r.extras.get("keypoint_retry", ""),
                    "in_hand": int(lo <= i <= hi),
                    "mask": "" if box is None else " ".join(str(int(v)) for v in box),
                    "label": " ".join(str(int(v)) for v in gt[i]),
                    "object_box": "" if object_box is None else " ".join(str(int(v)) for v in object_box),
                    "iou": round(iou, 3),
                    "tracker_iou": round(tracker_iou, 3),
                    "reason": r.reason,
                }
            )
    held = [x for x in rows if x["in_hand"]]
    return ClipResult(
        name=name,
        frames=len(rows),
        found=sum(x["found"] for x in rows),
        found_by_retry=sum(1 for x in rows if x["found"] and x["retry"]),
        found_by_region=sum(
            1 for x in rows if x["found"] and str(x["retry"]).startswith(("roi", "face_roi"))
        ),
        in_hand=len(held),
        mask_found=sum(1 for x in held if x["mask"]),
        mask_ok=sum(1 for x in held if x["iou"] >= IOU_THRESHOLD),
        mean_iou=float(np.mean([x["iou"] for x in held])) if held else float("nan"),
        rows=rows,
        tracker_ok=sum(1 for x in held if x["tracker_iou"] >= IOU_THRESHOLD),
        mask_ok_tracker_ok=sum(
            1 for x in held if x["tracker_iou"] >= IOU_THRESHOLD and x["iou"] >= IOU_THRESHOLD
        ),
    )


def pct(a: int, b: int) -> str:
    return f"{100.0 * a / b:.1f}" if b else "-"


def tables(results: list[ClipResult]) -> str:
    out = [
        "| clip | frames, upper body in view | person found | % | found by a retry | of those, on a region |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        out.append(
            f"| {r.name} | {r.frames} | {r.found} | {pct(r.found, r.frames)} | {r.found_by_retry} | "
            f"{r.found_by_region} |"
        )
    n, f, b, g = (
        sum(getattr(r, k) for r in results) for k in ("frames", "found", "found_by_retry", "found_by_region")
    )
    out.append(f"| **all** | {n} | {f} | **{pct(f, n)}** | {b} | {g} |")
    out += [
        "",
        "| clip | in-hand frames | mask found | mask box IoU >= 0.5 | % | mean IoU |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        out.append(
            f"| {r.name} | {r.in_hand} | {r.mask_found} | {r.mask_ok} | {pct(r.mask_ok, r.in_hand)} | "
            f"{r.mean_iou:.3f} |"
        )
    h, m, k = (sum(getattr(r, x) for r in results) for x in ("in_hand", "mask_found", "mask_ok"))
    mean = float(np.mean([x["iou"] for r in results for x in r.rows if x["in_hand"]])) if h else float("nan")
    out.append(f"| **all** | {h} | {m} | {k} | **{pct(k, h)}** | {mean:.3f} |")
    if any(r.tracker_ok for r in results):
        out += [
            "",
            "| clip | in-hand frames | tracker box IoU >= 0.5 | mask IoU >= 0.5 there | % of those |",
            "|---|---|---|---|---|",
        ]
        for r in results:
            out.append(
                f"| {r.name} | {r.in_hand} | {r.tracker_ok} | {r.mask_ok_tracker_ok} | "
                f"{pct(r.mask_ok_tracker_ok, r.tracker_ok)} |"
            )
        t, b = sum(r.tracker_ok for r in results), sum(r.mask_ok_tracker_ok for r in results)
        out.append(f"| **all** | {h} | {t} | {b} | **{pct(b, t)}** |")
    return "\n".join(out)


def _parse_set(items: list[str]) -> dict[str, Any]:
    from app.commands._overrides import parse_overrides
    from pipelines.occlusion_pose.runner import PoseConfig

    return dict(parse_overrides(PoseConfig, items))


def _parse_tracker_set(items: list[str]) -> dict[str, Any]:
    from app.commands._overrides import parse_overrides
    from pipelines.fast_tracking.config import TrackerConfig

    return dict(parse_overrides(TrackerConfig, items, reserved={"siamese_mode": "nothing: it is lockstep"}))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.eval.pose_real", description=__doc__.split("\n")[0])
    ap.add_argument("--clips", default=",".join(CLIPS), help="comma-separated clip names (default: all)")
    ap.add_argument("--every", type=int, default=1, help="every N-th frame")
    ap.add_argument("--jobs", type=int, default=1, help="clips run in this many processes")
    ap.add_argument("--out", type=Path, default=None, help="folder for per-frame CSVs")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument(
        "--tracker", action="store_true", help="run the fast tracker beside it; its box is the object box"
    )
    ap.add_argument(
        "--tracker-set",
        dest="tracker_overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a TrackerConfig field for --tracker (as bench-tracking's --set)",
    )
    args = ap.parse_args(argv)
    names = [c for c in args.clips.split(",") if c]
    unknown = [c for c in names if c not in CLIPS]
    if unknown:
        print(f"unknown clip(s) {', '.join(unknown)}; known: {', '.join(CLIPS)}", file=sys.stderr)
        return 2
    from pipelines.common.errors import HandoverStudioError

    try:
        overrides = _parse_set(args.overrides)
        tracker_overrides = _parse_tracker_set(args.tracker_overrides)
    except HandoverStudioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    missing = [c for c in names if not (SHARED_DATA / CLIPS[c][0]).is_file()]
    if missing:
        print(f"{SHARED_DATA}: missing the video(s) of {', '.join(missing)}", file=sys.stderr)
        return 2
    k = len(names)
    jobs = (names, [args.every] * k, [overrides] * k, [args.tracker] * k, [tracker_overrides] * k)
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            results = list(ex.map(run_clip, *jobs))
    else:
        results = [run_clip(*job) for job in zip(*jobs, strict=True)]
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        for r in results:
            with open(args.out / f"{r.name}.csv", "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(r.rows[0]))
                w.writeheader()
                w.writerows(r.rows)
    print(tables(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
