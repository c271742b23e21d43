"""Siamese tracking for the fast tracker (fast-perception paper, section 3.2.3), run in a slower worker.

- Matchers (``MATCHERS`` registry) turn a template into a box in a new image: ``nanotrack-thor`` (the
  NanoTrack v2 networks run directly, :mod:`pipelines.fast_tracking.nanotrack`), ``nanotrack``
  (``cv2.TrackerNano`` with the NanoTrack v2 ONNX files; one tracker per template) and ``ncc``
  (weight-free normalised cross-correlation of the colour template around the hint box, at five scales).
- The THOR memory that keeps and chooses the templates is :mod:`pipelines.fast_tracking.thor`.
- ``SiameseWorker`` runs the memory off the caller's thread (``mode="thread"``), or deterministically
  in lockstep (``mode="lockstep"``: every ``period``-th frame, its result delivered ``period`` frames
  later), so its measurement reaches the filter late, as on the robot.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipelines.common.boxes import crop
from pipelines.common.detectors import find_model
from pipelines.common.errors import HandoverStudioError, MissingDependencyError
from pipelines.common.registry import Registry
from pipelines.fast_tracking.thor import Matcher, ThorMemory

MATCHERS: Registry[Matcher] = Registry("matcher")


class NCCMatcher:
    """Weight-free colour template matcher (``cv2.matchTemplate``, TM_CCOEFF_NORMED) at five scales."""

    name = "ncc"
    stateful = False

    def __init__(
        self,
        *,
        search_factor: float = 2.0,
        max_template_px: int = 40,
        scales: tuple[float, ...] = (0.89, 0.94, 1.0, 1.06, 1.12),
    ) -> None:
        self.search_factor = search_factor
        self.max_template_px = max_template_px
        self.scales = scales

    def init(self, rgb: np.ndarray, box_xywh: np.ndarray) -> Any:
        return crop(rgb, box_xywh).copy()

    def match(self, handle: Any, rgb: np.ndarray, hint_xywh: np.ndarray) -> tuple[np.ndarray | None, float]:
        tpl: np.ndarray = handle
        H, W = rgb.shape[:2]
        hx, hy, hw, hh = (float(v) for v in hint_xywh)
        hw, hh = max(hw, 4.0), max(hh, 4.0)
        f = min(1.0, self.max_template_px / max(hw, hh))  # work at a reduced scale
        cx, cy = hx + hw / 2, hy + hh / 2
        sw, sh = hw * (1 + self.search_factor), hh * (1 + self.search_factor)
        x0, y0 = int(max(0, cx - sw / 2)), int(max(0, cy - sh / 2))
        x1, y1 = int(min(W, cx + sw / 2)), int(min(H, cy + sh / 2))
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None, 0.0
        region = cv2.resize(rgb[y0:y1, x0:x1], None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
        best: tuple[float, np.ndarray | None] = (-1.0, None)
        for s in self.scales:
            tw, th = max(3, int(round(hw * s * f))), max(3, int(round(hh * s * f)))
            if tw >= region.shape[1] or th >= region.shape[0]:
                continue
            t = cv2.resize(tpl, (tw, th), interpolation=cv2.INTER_AREA)
            res = cv2.matchTemplate(region, t, cv2.TM_CCOEFF_NORMED)
            _, mx, _, loc = cv2.minMaxLoc(res)
            if mx > best[0]:
                px, py = float(loc[0]), float(loc[1])
                # sub-pixel peak by a parabola through the neighbours
                if 0 < loc[0] < res.shape[1] - 1:
                    a, b, c = res[loc[1], loc[0] - 1], res[loc[1], loc[0]], res[loc[1], loc[0] + 1]
                    px += 0.5 * (a - c) / (a - 2 * b + c + 1e-9)
                if 0 < loc[1] < res.shape[0] - 1:
                    a, b, c = res[loc[1] - 1, loc[0]], res[loc[1], loc[0]], res[loc[1] + 1, loc[0]]
                    py += 0.5 * (a - c) / (a - 2 * b + c + 1e-9)
                box = np.array([x0 + px / f, y0 + py / f, tw / f, th / f])
                best = (float(mx), box)
        return best[1], max(best[0], 0.0)


class NanoTrackMatcher:
    """``cv2.TrackerNano`` (NanoTrack v2): each template is its own tracker, initialised on its frame."""

    name = "nanotrack"
    stateful = True  # a handle is a live tracker with its own search state

    def __init__(
        self,
        *,
        models_dir: str | Path | None = None,
        backbone: str = "nanotrack_v2_backbone.onnx",
        head: str = "nanotrack_v2_head.onnx",
    ) -> None:
        self.backbone = find_model(backbone, models_dir, what="NanoTrack backbone")
        self.head = find_model(head, models_dir, what="NanoTrack head")
        if not hasattr(cv2, "TrackerNano_create"):
            raise MissingDependencyError("cv2.TrackerNano needs opencv-contrib-python-headless>=4.7")
        self._bgr_of: tuple[int, np.ndarray] | None = None

    def _bgr(self, rgb: np.ndarray) -> np.ndarray:
        # every template of one THOR step matches the same image: convert it once
        if self._bgr_of is None or self._bgr_of[0] != id(rgb):
            self._bgr_of = (id(rgb), np.ascontiguousarray(rgb[..., ::-1]))
        return self._bgr_of[1]

    def init(self, rgb: np.ndarray, box_xywh: np.ndarray) -> Any:
        p = getattr(cv2, "TrackerNano_Params")()  # noqa: B009 (missing from the type stubs)
        p.backbone = str(self.backbone)
        p.neckhead = str(self.head)
        tr = getattr(cv2, "TrackerNano_create")(p)  # noqa: B009
        x, y, w, h = (int(round(v)) for v in box_xywh)
        tr.init(self._bgr(rgb), (x, y, max(w, 2), max(h, 2)))
        return tr

    def match(self, handle: Any, rgb: np.ndarray, hint_xywh: np.ndarray) -> tuple[np.ndarray | None, float]:
        ok, box = handle.update(self._bgr(rgb))
        score = float(handle.getTrackingScore())
        if not ok:
            return None, score
        return np.asarray(box, np.float64), score


@MATCHERS.register("ncc", help="weight-free normalised cross-correlation template matcher")
def _make_ncc(**kwargs: Any) -> Matcher:
    kwargs.pop("models_dir", None)
    return NCCMatcher(**kwargs)


@MATCHERS.register("nanotrack", help="NanoTrack v2 Siamese tracker (cv2.TrackerNano, ONNX weights)")
def _make_nanotrack(**kwargs: Any) -> Matcher:
    return NanoTrackMatcher(**kwargs)


@MATCHERS.register(
    "nanotrack-thor",
    help="NanoTrack v2 networks run directly: feature templates, one shared search around the filter's box",
)
def _make_nanotrack_thor(**kwargs: Any) -> Matcher:
    from pipelines.fast_tracking.nanotrack import SharedSearchNanoTrack

    return SharedSearchNanoTrack(**kwargs)


@dataclass(frozen=True)
class SiameseResult:
    """A Siamese measurement of frame ``step``: box (None = lost), score, which memory won, compute time."""

    step: int
    box_xywh: np.ndarray | None
    score: float
    memory: str
    compute_ms: float
    hint_xywh: np.ndarray | None = None  # the caller's box for frame ``step`` (the search centre)
    verify: tuple[float, float] | None = None  # ThorMemory.verify: (position, size) margins over the hint


WORKER_MODES: tuple[str, ...] = ("thread", "lockstep")


class SiameseWorker:
    """Runs ``ThorMemory.track`` on a worker thread (``"thread"``) or in lockstep (``"lockstep"``).

    ``submit(step, rgb, hint)`` hands a frame over when the worker is idle (returns False when busy);
    ``poll(step)`` returns a finished result, or None. Lockstep computes at submit time, accepts one
    frame every ``period`` steps and releases the result ``period`` steps later; its compute time is
    reported but is not part of the caller's latency budget. ``phase`` delays the first frame after the
    start frame by that many steps, once per start: which frames the Siamese sees, as a real worker's
    timing shifts them (a replay's figures move with it, docs/experiments/real-clips.md).
    """

    def __init__(self, memory: ThorMemory, *, mode: str = "thread", period: int = 3, phase: int = 0) -> None:
        if mode not in WORKER_MODES:
            raise HandoverStudioError(
                f"unknown Siamese worker mode {mode!r}; valid: {', '.join(WORKER_MODES)}"
            )
        self.memory = memory
        self.mode = mode
        self.period = max(1, int(period))
        self.phase = max(0, int(phase))
        self._delay = self.phase  # steps still to add to the wait for the first frame after a start
        self._lock = threading.Lock()
        self._busy = False
        self._result: SiameseResult | None = None
        self._ready_at = 0
        self._thread: threading.Thread | None = None
        self._last_submit = -(10**9)

    def _run(self, step: int, rgb: np.ndarray, hint: np.ndarray | None) -> SiameseResult:
        t0 = time.perf_counter()
        box, score, which = self.memory.track(rgb, hint, step)
        margins = None if box is None or hint is None else self.memory.verify(rgb, box, np.asarray(hint))
        return SiameseResult(
            step,
            box,
            score,
            which,
            (time.perf_counter() - t0) * 1e3,
            None if hint is None else np.asarray(hint),
            margins,
        )

    def busy(self) -> bool:
        with self._lock:
            return self._busy

    def submit(self, step: int, rgb: np.ndarray, hint_xywh: np.ndarray | None) -> bool:
        with self._lock:
            if self._busy or self._result is not None:
                return False
            if self.mode == "lockstep" and step - self._last_submit < self.period + self._delay:
                return False
            if self._last_submit > -(10**9):
                self._delay = 0
            self._busy = True
            self._last_submit = step
        if self.mode == "lockstep":
            res = self._run(step, rgb, hint_xywh)
            with self._lock:
                self._result, self._ready_at, self._busy = res, step + self.period, False
            return True

        def job() -> None:
            try:
                res = self._run(step, rgb, hint_xywh)
            except Exception as e:  # the caller sees a lost measurement, not a dead thread
                res = SiameseResult(step, None, 0.0, f"error: {e}", 0.0)
            with self._lock:
                self._result, self._ready_at, self._busy = res, step, False

        self._thread = threading.Thread(target=job, name="siamese-worker", daemon=True)
        self._thread.start()
        return True

    def poll(self, step: int) -> SiameseResult | None:
        with self._lock:
            if self._result is None or step < self._ready_at:
                return None
            res, self._result = self._result, None
            return res

    def wait(self, timeout_s: float = 5.0) -> None:
        """Block until an in-flight thread job is done (reset and close use it)."""
        t = self._thread
        if t is not None and t.is_alive():
            t.join(timeout_s)

    def reset(self, rgb: np.ndarray, box_xywh: np.ndarray, step: int) -> None:
        self.wait()
        with self._lock:
            self._result = None
            self._busy = False
            self._last_submit = -(10**9)
            self._delay = self.phase
        self.memory.reset(rgb, box_xywh, step)
