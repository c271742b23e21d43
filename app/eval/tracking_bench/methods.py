"""The methods the bench compares, each run over one decoded sequence: ours (the fast tracker, one
ablation of it) and OpenCV's trackers, all started on the sequence's first ground-truth box.

Ours runs its Siamese worker in lockstep (every ``period``-th frame, delivered ``period`` frames late),
so a run gives the same boxes on any machine.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable

    from app.eval.tracking_bench.data import Sequence_
    from pipelines.fast_tracking.config import TrackerConfig
    from pipelines.fast_tracking.runner import TrackResult

OURS = {  # method name -> ablation; rows of the paper's Table 2
    "THOR-f (siamese only)": "siamese",
    "THOR-fo (+flow)": "siamese_flow",
    "THOR-fod (ours, full)": "full",
    "compensated (no adaptation)": "compensated",
    "simple KF": "simple",
}
PEERS = ("CSRT", "KCF", "MIL", "NanoTrack")
DEFAULT_SIAMESE_PERIOD = 3  # the paper's 10 Hz Siamese at 30 fps; runs saved without the field had it


def first_box(seq: Sequence_) -> int:
    """The first frame whose object is labelled (present, finite, non-empty); -1 when none is."""
    for i in range(len(seq.gt)):
        if not seq.absent[i] and np.all(np.isfinite(seq.gt[i])) and seq.gt[i][2] > 0:
            return i
    return -1


def track(
    seq: Sequence_,
    cfg: TrackerConfig,
    models_dir: Path | None,
    *,
    given_box: bool = True,
    states: list[str] | None = None,
    on_result: Callable[[int, TrackResult], None] | None = None,
) -> tuple[np.ndarray, list[float]]:
    """Ours with ``cfg`` over ``seq``: ``(boxes (N, 4) xywh, NaN where none; fused latency ms a frame)``.

    ``given_box``: started on the first truth box, from its frame; else from frame 0 by the tracker's
    own start (the detector, then wrist keypoints). ``states`` collects the approach state a frame;
    ``on_result(frame index, result)`` sees every frame's result."""
    from pipelines.fast_tracking.runner import FastTracker

    tracker = FastTracker(cfg, models_dir=models_dir)
    out = np.full((len(seq.frames), 4), np.nan)
    lat: list[float] = []
    first = first_box(seq) if given_box else 0
    try:
        if given_box:
            x, y, w, h = (float(v) for v in seq.gt[first])
            tracker.reset((x, y, w, h))
        else:
            tracker.reset(None)
        for i in range(first, len(seq.frames)):
            r = tracker.step(seq.frames[i])
            if r.box_xywh is not None:
                out[i] = r.box_xywh
            if i > first:
                lat.append(r.latency_ms["fused"])
            if states is not None:
                states.append(r.approach_state)
            if on_result is not None:
                on_result(i, r)
    finally:
        tracker.close()
    return out, lat


def run_ours(
    seq: Sequence_,
    ablation: str,
    matcher: str,
    models_dir: Path | None,
    period: int = 3,
    states: list[str] | None = None,
    depth_segment: str = "parts",
    box_in_image: bool = True,
    overrides: dict[str, Any] | None = None,
) -> tuple[np.ndarray, list[float]]:
    """One of ours (``ablation``) from the first truth box, without a detector or keypoints."""
    from pipelines.fast_tracking.config import TrackerConfig

    cfg = TrackerConfig(
        matcher=matcher,
        ablation=ablation,
        depth_segment=depth_segment,
        box_in_image=box_in_image,
        siamese_mode="lockstep",
        siamese_period=period,
        detector=None,
        keypoints=None,
    )
    if overrides:  # checked against TrackerConfig when the bench was asked for
        cfg = dataclasses.replace(cfg, **overrides)
    return track(seq, cfg, models_dir, states=states)


def make_opencv_tracker(name: str, models_dir: Path | None) -> Any:
    """``cv2.Tracker<name>`` (``NanoTrack``: ``cv2.TrackerNano`` with the NanoTrack v2 ONNX weights)."""
    import cv2

    from pipelines.common.detectors import find_model

    if name == "NanoTrack":
        p = cv2.TrackerNano_Params()  # type: ignore[attr-defined]
        p.backbone = str(find_model("nanotrack_v2_backbone.onnx", models_dir, what="NanoTrack backbone"))
        p.neckhead = str(find_model("nanotrack_v2_head.onnx", models_dir, what="NanoTrack head"))
        return cv2.TrackerNano_create(p)  # type: ignore[attr-defined]
    factory = getattr(cv2, f"Tracker{name}_create", None) or getattr(cv2.legacy, f"Tracker{name}_create")
    return factory()


def run_peer(seq: Sequence_, name: str, models_dir: Path | None) -> tuple[np.ndarray, list[float]]:
    """An OpenCV tracker from the first truth box: ``(boxes, update latency ms a frame)``; its init frame
    holds the truth box, frames before it and frames it lost NaN."""
    out = np.full((len(seq.frames), 4), np.nan)
    lat: list[float] = []
    first = first_box(seq)
    tr = make_opencv_tracker(name, models_dir)
    x, y, w, h = (int(round(v)) for v in seq.gt[first])
    tr.init(np.ascontiguousarray(seq.frames[first].color[..., ::-1]), (x, y, max(w, 2), max(h, 2)))
    out[first] = seq.gt[first]
    for i in range(first + 1, len(seq.frames)):
        bgr = np.ascontiguousarray(seq.frames[i].color[..., ::-1])
        t0 = time.perf_counter()
        ok, box = tr.update(bgr)
        lat.append((time.perf_counter() - t0) * 1e3)
        if ok:
            out[i] = box
    return out, lat
