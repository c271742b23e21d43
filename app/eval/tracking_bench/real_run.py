"""The real benchmark's runs: on each real clip, ours (the fast tracker with ``TrackerConfig()``'s
defaults, the Siamese in lockstep, plus ``--set``), CSRT, KCF and raw NanoTrack (``cv2.TrackerNano``
with the same ONNX weights ours uses) from the same first labelled box, and ours from its default start
(no box: the detector, then wrist keypoints, from frame 0).

Every method is scored on the same frames: from the frame after the first labelled box (the init
frame, where a box is given, does not count), skipping the frames the labels mark absent. Each box is
scored by its part inside the image, as the labels are the object's visible extent (``raw_boxes``:
as the trackers give them). Lockstep makes a run deterministic.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from app.eval.tracking_bench import methods as M
from app.eval.tracking_bench.real_registry import RealClip, load_clip

if TYPE_CHECKING:
    from app.eval.tracking_bench.data import Sequence_
    from pipelines.fast_tracking.config import TrackerConfig

REAL_OURS = "ours"
REAL_DEFAULT_START = "ours default start"
REAL_PEERS = ("CSRT", "KCF", "NanoTrack")
REAL_METHODS = (REAL_OURS, *REAL_PEERS, REAL_DEFAULT_START)


def selected_real_methods(wanted: tuple[str, ...]) -> tuple[str, ...]:
    """The real benchmark's methods whose names contain one of ``wanted`` (case-insensitive; none: all).

    ``ours`` is also in ``ours default start``: ``--methods ours`` runs both, ``--methods "default start"``
    the default start alone."""
    if not wanted:
        return REAL_METHODS
    keys = [k.lower() for k in wanted]
    return tuple(m for m in REAL_METHODS if any(k in m.lower() for k in keys))


def real_config(overrides: dict[str, Any], box_in_image: bool = True) -> TrackerConfig:
    """``TrackerConfig()``'s defaults with the Siamese in lockstep, ``box_in_image`` and ``overrides``."""
    from pipelines.fast_tracking.config import TrackerConfig

    cfg = dataclasses.replace(TrackerConfig(), siamese_mode="lockstep", box_in_image=box_in_image)
    return dataclasses.replace(cfg, **overrides)  # checked against TrackerConfig when the bench was asked for


def scored_frames(seq: Sequence_) -> tuple[np.ndarray, int]:
    """``(frames that are not scored, first labelled frame)``: the init frame and every frame before it,
    and the frames the labels mark absent."""
    first = M.first_box(seq)
    skip = np.asarray(seq.absent, dtype=bool).copy()
    skip[: first + 1] = True
    return skip, first


def run_clip(
    clip: RealClip,
    seq: Sequence_,
    models_dir: Path | None,
    overrides: dict[str, Any],
    raw_boxes: bool = False,
    methods: tuple[str, ...] = REAL_METHODS,
    phases: tuple[int, ...] | None = None,
) -> dict[str, Any]:
    """The real methods (all, or ``methods``) on ``seq``: one dict with the clip's frame counts and each
    method's metrics. Ours (both starts) runs at each of ``phases`` (``TrackerConfig.siamese_phase``; None:
    at ``overrides``' phase, else 0); its metrics are their means, and ``phase_iou_means`` keeps each
    phase's mean IoU."""
    from pipelines.common.boxes import clip_to_image
    from pipelines.metrics import tracking_metrics

    h, w = seq.frames[0].color.shape[:2]
    skip, first = scored_frames(seq)
    if first < 0:
        from pipelines.common.errors import HandoverStudioError

        raise HandoverStudioError(f"{clip.name}: no frame of {clip.labels or clip.source} labels the object")
    absent_after = int(np.count_nonzero(np.asarray(seq.absent, bool)[first + 1 :]))
    print(
        f"{clip.name} ({clip.set}, {len(seq.frames)} frames, {w}x{h}; scored from frame {first + 1}, "
        f"{absent_after} marked absent skipped)",
        flush=True,
    )
    cfg = real_config(overrides, box_in_image=not raw_boxes)
    out: dict[str, Any] = {
        "clip": clip.name,
        "set": clip.set,
        "frames": len(seq.frames),
        "first": first,
        "scored": int(np.count_nonzero(~skip)),
        "absent": absent_after,
        "boxes": "raw" if raw_boxes else "in_image",
        "methods": {},
    }
    if overrides:
        out["config"] = {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()}
    if phases is not None and tuple(phases) != (0,):
        out["phases"] = list(phases)
    ours_phases = (cfg.siamese_phase,) if phases is None else tuple(phases)
    for m in methods:
        t0 = time.perf_counter()
        runs = []
        for k in ours_phases if m in (REAL_OURS, REAL_DEFAULT_START) else (0,):
            if m == REAL_OURS:
                boxes, ms = M.track(seq, dataclasses.replace(cfg, siamese_phase=k), models_dir)
            elif m == REAL_DEFAULT_START:
                boxes, ms = M.track(
                    seq, dataclasses.replace(cfg, siamese_phase=k), models_dir, given_box=False
                )
            else:
                boxes, ms = M.run_peer(seq, m, models_dir)
            if not raw_boxes:
                boxes = clip_to_image(boxes, w, h)
            run = tracking_metrics(boxes, seq.gt, skip)
            run["latency_ms_median"] = float(np.median(ms)) if ms else float("nan")
            runs.append(run)
        met: dict[str, Any] = dict(runs[0])
        each = ""
        if len(runs) > 1:
            met = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
            met["phase_iou_means"] = per_phase = [float(r["iou_mean"]) for r in runs]
            each = " (phases " + ", ".join(f"{v:.3f}" for v in per_phase) + ")"
        out["methods"][m] = met
        print(
            f"  {clip.name:<23} {m:<18} IoU {met['iou_mean']:.3f}{each} worst frame {met['iou_min']:.3f} P {met['precision']:.3f} "
            f"lost {met['n_lost']:.0f}  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    return out


def run_real(
    clips: list[RealClip],
    cache: Path,
    models_dir: Path | None,
    overrides: dict[str, Any],
    *,
    max_frames: int | None = None,
    raw_boxes: bool = False,
    engine: Any = None,
    methods: tuple[str, ...] = REAL_METHODS,
    phases: tuple[int, ...] | None = None,
) -> list[dict[str, Any]]:
    """:func:`run_clip` on each clip, in order: one clip decoded at a time, or, with an ``engine`` of more
    than one worker (``app.batch.engines``), each worker decoding its own."""
    jobs = [(clip, cache, models_dir, overrides, max_frames, raw_boxes, methods, phases) for clip in clips]
    if engine is not None and getattr(engine, "workers", 1) > 1 and len(jobs) > 1:
        for clip in clips:  # imports into the cache first, once each, not by two workers at once
            if clip.kind != "videos":
                load_clip(clip, cache, 1)
        return list(engine.map(_clip_job, jobs))
    return [_clip_job(job) for job in jobs]


def _clip_job(
    job: tuple[
        RealClip,
        Path,
        Path | None,
        dict[str, Any],
        int | None,
        bool,
        tuple[str, ...],
        tuple[int, ...] | None,
    ],
) -> dict[str, Any]:
    clip, cache, models_dir, overrides, max_frames, raw_boxes, methods, phases = job
    seq = load_clip(clip, cache, max_frames)
    return run_clip(clip, seq, models_dir, overrides, raw_boxes, methods, phases)
