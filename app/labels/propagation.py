"""Tracker-assisted propagation: from a labelled frame, track the box forward or backward over a span
and store every tracked frame as a machine-made key, in one edit (one undo step).

Backends are chosen by name from :data:`PROPAGATORS`:

- ``fast``: the project's fast tracker (``pipelines.fast_tracking.runner.FastTracker``), the Kalman box;
- ``nanotrack``: OpenCV's ``TrackerNano`` (NanoTrack v2 ONNX weights from the models folder);
- ``csrt``, ``kcf``: OpenCV's contrib trackers (no weights; CSRT is the accurate, slow peer).

A backend is ``init(frame, box_xywh)`` then ``update(frame) -> (box_xywh | None, score)``, nothing
else (the GOT-10k toolkit's tracker contract). Propagation stops where the tracker loses the object,
and before an operator's own (accepted) key, which is the truth it must not overwrite.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from app.constants import ENV_MODELS_DIR
from app.labels.boxes import BoxKey, BoxXYWH, LabelError
from app.labels.store import LabelStore
from pipelines.common.errors import MissingDependencyError
from pipelines.common.registry import Registry
from pipelines.common.types import Frame


class Propagator(Protocol):
    def init(self, frame: Frame, box_xywh: BoxXYWH) -> None: ...

    def update(self, frame: Frame) -> tuple[BoxXYWH | None, float]: ...


PROPAGATORS: Registry[Propagator] = Registry("propagation")

NANOTRACK_FILES = ("nanotrack_v2_backbone.onnx", "nanotrack_v2_head.onnx")


def _cv2() -> Any:
    import cv2

    return cv2  # typed Any: the contrib trackers have no stubs


def _bgr(frame: Frame) -> np.ndarray:
    import cv2

    if frame.color is None:
        raise LabelError(f"frame {frame.index} has no colour image to track on")
    return cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR)


def _as_box(box: Any) -> BoxXYWH | None:
    x, y, w, h = (float(v) for v in box)
    if not all(np.isfinite((x, y, w, h))) or w <= 1 or h <= 1:
        return None
    return (x, y, w, h)


class OpenCVPropagator:
    """Any ``cv2.Tracker`` (``init(image, rect)`` / ``update(image) -> (ok, rect)``) on BGR frames."""

    def __init__(self, make: Callable[[], Any], *, scored: bool = False) -> None:
        self._make = make
        self._scored = scored
        self._tracker: Any = None

    def init(self, frame: Frame, box_xywh: BoxXYWH) -> None:
        self._tracker = self._make()
        x, y, w, h = box_xywh
        self._tracker.init(
            _bgr(frame), (int(round(x)), int(round(y)), max(int(round(w)), 2), max(int(round(h)), 2))
        )
        self._offset = (x - round(x), y - round(y), w - max(round(w), 2), h - max(round(h), 2))

    def update(self, frame: Frame) -> tuple[BoxXYWH | None, float]:
        ok, rect = self._tracker.update(_bgr(frame))
        if not ok:
            return None, 0.0
        score = float(self._tracker.getTrackingScore()) if self._scored else 1.0
        # OpenCV trackers work in whole pixels; keep the operator's sub-pixel offset of the first box
        box = _as_box(tuple(float(r) + o for r, o in zip(rect, self._offset, strict=True)))
        return box, score


def models_dir(explicit: str | Path | None = None) -> Path | None:
    d = explicit or os.environ.get(ENV_MODELS_DIR)
    return Path(d) if d else None


@PROPAGATORS.register("nanotrack", "OpenCV TrackerNano (NanoTrack v2 ONNX weights from the models folder)")
def make_nanotrack(*, models_dir_path: str | Path | None = None, **_: Any) -> Propagator:

    d = models_dir(models_dir_path)
    files = [d / f for f in NANOTRACK_FILES] if d else []
    if not files or not all(f.is_file() for f in files):
        raise MissingDependencyError(
            f"the nanotrack propagator needs {' and '.join(NANOTRACK_FILES)}: pass --models-dir DIR or set "
            f"${ENV_MODELS_DIR} to a folder holding them (looked in {d or 'no folder'}); "
            "or choose --backend csrt, which needs no weights"
        )

    def make() -> Any:
        p = _cv2().TrackerNano_Params()
        p.backbone = str(files[0])
        p.neckhead = str(files[1])
        return _cv2().TrackerNano_create(p)

    return OpenCVPropagator(make, scored=True)


@PROPAGATORS.register("csrt", "OpenCV CSRT (contrib; no weights; accurate and slow)")
def make_csrt(**_: Any) -> Propagator:

    return OpenCVPropagator(_cv2().TrackerCSRT_create)


@PROPAGATORS.register("kcf", "OpenCV KCF (contrib; no weights; fast, fixed box size)")
def make_kcf(**_: Any) -> Propagator:

    return OpenCVPropagator(_cv2().TrackerKCF_create)


class FastTrackerPropagator:
    """The project's fast tracker: its Kalman box each frame (``TrackResult.box_xywh``)."""

    def __init__(self, *, models_dir_path: str | Path | None = None, **config: Any) -> None:
        try:
            from pipelines.fast_tracking.config import TrackerConfig
            from pipelines.fast_tracking.runner import FastTracker
        except ImportError as e:
            raise MissingDependencyError(
                f"the fast propagator needs pipelines.fast_tracking.runner ({e}); choose --backend nanotrack or csrt"
            ) from e
        self._tracker = FastTracker(TrackerConfig(**config), models_dir=models_dir(models_dir_path))

    def init(self, frame: Frame, box_xywh: BoxXYWH) -> None:
        x, y, w, h = (float(v) for v in box_xywh)
        self._tracker.reset((x, y, w, h))
        self._tracker.step(frame)

    def close(self) -> None:
        self._tracker.close()

    def update(self, frame: Frame) -> tuple[BoxXYWH | None, float]:
        res = self._tracker.step(frame)
        if res.box_xywh is None:
            return None, 0.0
        return _as_box(res.box_xywh), 1.0


@PROPAGATORS.register("fast", "the fast tracker of pipelines.fast_tracking (Kalman box of all sources)")
def make_fast(**kwargs: Any) -> Propagator:
    return FastTrackerPropagator(**kwargs)


@dataclass(frozen=True)
class PropagationResult:
    keys: list[BoxKey]  # the machine-made keys written, in tracking order
    start: int
    stop: int  # the last frame asked for
    reached: int  # the last frame tracked (== start when nothing was)
    reason: str  # "done", "lost", "manual key", "cancelled"
    seconds: float

    @property
    def fps(self) -> float:
        return len(self.keys) / self.seconds if self.seconds > 0 else float("inf")


def track_span(
    frame_at: Callable[[int], Frame],
    start: int,
    stop: int,
    box_xywh: BoxXYWH,
    propagator: Propagator,
    *,
    cover: int = 8,
    min_score: float = 0.0,
    stop_before: set[int] | None = None,
    progress: Callable[[int, int], bool | None] | None = None,
) -> tuple[list[BoxKey], str]:
    """Track ``box_xywh`` from frame ``start`` to ``stop`` (inclusive; backward if ``stop < start``).

    ``progress(done, total)`` is called after every frame; returning ``False`` cancels. Returns the
    machine-made keys and why it ended.
    """
    step = 1 if stop >= start else -1
    total = abs(stop - start)
    propagator.init(frame_at(start), box_xywh)
    keys: list[BoxKey] = []
    reason = "done"
    span = list(range(start + step, stop + step, step))
    if stop_before:
        cut = next((i for i, f in enumerate(span) if f in stop_before), None)
        if cut is not None:
            span, reason = span[:cut], "manual key"
    frames = _prefetch(frame_at, span)
    try:
        for i, (f, frame) in enumerate(zip(span, frames, strict=False)):
            box, score = propagator.update(frame)
            if box is None or score < min_score:
                reason = "lost"
                break
            keys.append(BoxKey(f, box, False, cover, True))
            if progress is not None and progress(i + 1, total) is False:
                reason = "cancelled"
                break
    finally:
        frames.close()
    return keys, reason


def _prefetch(frame_at: Callable[[int], Frame], span: list[int], depth: int = 4) -> Any:
    """Decode the frames of ``span`` in a background thread, ``depth`` ahead of the tracker.

    JPEG decoding releases the GIL, so on two cores it hides behind tracking. Only this thread calls
    ``frame_at`` while the generator runs; closing the generator stops it.
    """
    import queue
    import threading

    q: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for f in span:
                if stop.is_set():
                    return
                item = ("ok", frame_at(f))
                while not stop.is_set():
                    try:
                        q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
        except BaseException as e:  # noqa: BLE001 - handed to the consumer
            q.put(("error", e))

    thread = threading.Thread(target=work, name="propagation-prefetch", daemon=True)
    thread.start()

    def gen() -> Any:
        try:
            for _ in span:
                kind, value = q.get()
                if kind == "error":
                    raise value
                yield value
        finally:
            stop.set()
            thread.join(timeout=5)

    return gen()


def propagate(
    store: LabelStore,
    recording: str,
    track_id: int,
    frame_at: Callable[[int], Frame],
    start: int,
    stop: int,
    *,
    backend: str = "nanotrack",
    progress: Callable[[int, int], bool | None] | None = None,
    min_score: float = 0.0,
    **backend_kwargs: Any,
) -> PropagationResult:
    """Propagate the label of ``start`` over ``start..stop`` with ``backend``; one edit in the store."""
    label = store.label_at(recording, track_id, start)
    if label is None or label.absent or label.box_xywh is None:
        raise LabelError(
            f"frame {start} of {recording} track {track_id} has no box to propagate; draw one first"
        )
    propagator = PROPAGATORS.create(backend, **backend_kwargs)
    manual = {k.frame for k in store.keys(recording, track_id) if not k.machine and k.frame != start}
    t0 = time.perf_counter()
    try:
        keys, reason = track_span(
            frame_at,
            start,
            stop,
            label.box_xywh,
            propagator,
            cover=label.cover,
            min_score=min_score,
            stop_before=manual,
            progress=progress,
        )
    finally:
        close = getattr(propagator, "close", None)
        if close is not None:
            close()  # the fast tracker runs a worker thread
    if keys:
        store.set_keys(recording, track_id, keys, op=f"propagate {backend}")
    seconds = time.perf_counter() - t0
    reached = keys[-1].frame if keys else start
    return PropagationResult(keys, start, stop, reached, reason, seconds)
