"""Siamese tracking with THOR memory (fast-perception paper, section 3.2.3), run in a slower worker.

- Matchers (``MATCHERS`` registry) turn a template into a box in a new image:
  ``nanotrack`` (``cv2.TrackerNano`` with the NanoTrack v2 ONNX files; one tracker per template) and
  ``ncc`` (weight-free normalised cross-correlation of the colour template around the hint box, at
  three scales).
- ``ThorMemory``: a short-term memory (STM, FIFO) updated with the tracked box every k-th call and a
  long-term memory (LTM) of the M most diverse templates, diversity being the volume (Gram
  determinant) of their normalised appearance vectors; the first template is kept in the LTM. A new
  template enters the LTM only when the STM is consistent (its diversity gamma is low) and it is
  similar enough to the first template. The STM's and the LTM's best candidates are compared by IoU:
  above the threshold the STM box is used, otherwise the LTM box, and the STM is re-initialised.
- ``SiameseWorker`` runs the memory off the caller's thread (``mode="thread"``), or deterministically
  in lockstep (``mode="lockstep"``: every ``period``-th frame, its result delivered ``period`` frames
  later), so its measurement reaches the filter late, as on the robot.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from pipelines.common.boxes import crop, iou
from pipelines.common.detectors import find_model
from pipelines.common.errors import HandoverStudioError, MissingDependencyError
from pipelines.common.registry import Registry

FEATURE_SIDE = 24


def appearance_vector(rgb: np.ndarray, box_xywh: np.ndarray) -> np.ndarray:
    """Zero-mean, unit-norm ``FEATURE_SIDE^2 * 3`` vector of the box's pixels (THOR's Gram-matrix features)."""
    patch = crop(rgb, box_xywh)
    v = (
        cv2.resize(patch, (FEATURE_SIDE, FEATURE_SIDE), interpolation=cv2.INTER_AREA)
        .astype(np.float32)
        .ravel()
    )
    v -= v.mean()
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-6 else v


@dataclass(eq=False)
class Template:
    """One memory slot: the matcher's handle, the box it was cut from and its appearance vector."""

    handle: Any
    box_xywh: np.ndarray
    feature: np.ndarray
    step: int


class Matcher(Protocol):
    """``init`` makes a template handle; ``match`` finds it in ``rgb`` near ``hint_xywh``: (box | None, score).

    ``stateful``: a handle carries its own search state (cv2.TrackerNano), so one handle cannot sit in
    both memories and the hint is ignored."""

    name: str
    stateful: bool

    def init(self, rgb: np.ndarray, box_xywh: np.ndarray) -> Any: ...

    def match(
        self, handle: Any, rgb: np.ndarray, hint_xywh: np.ndarray
    ) -> tuple[np.ndarray | None, float]: ...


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


def gram_diversity(features: list[np.ndarray]) -> float:
    """THOR's diversity gamma of a buffer: 1 minus the mean pairwise similarity (0 = all alike)."""
    n = len(features)
    if n < 2:
        return 0.0
    F = np.stack(features)
    G = F @ F.T
    off = G[~np.eye(n, dtype=bool)]
    return float(1.0 - off.mean())


def gram_volume(features: list[np.ndarray]) -> float:
    """det of the Gram matrix: the volume the templates span (larger = more diverse)."""
    F = np.stack(features)
    return float(np.linalg.det(F @ F.T))


@dataclass(frozen=True)
class SiameseResult:
    """A Siamese measurement of frame ``step``: box (None = lost), score, which memory won, compute time."""

    step: int
    box_xywh: np.ndarray | None
    score: float
    memory: str
    compute_ms: float
    hint_xywh: np.ndarray | None = None  # the caller's box for frame ``step`` (the search centre)


class ThorMemory:
    """THOR short- and long-term template memories over one matcher."""

    def __init__(
        self,
        matcher: Matcher,
        *,
        stm_size: int = 3,
        ltm_size: int = 3,
        update_every: int = 2,
        iou_threshold: float = 0.5,
        stm_consistent_gamma: float = 0.5,
        ltm_lower_bound: float = 0.3,
        min_score: float = 0.3,
        update_score: float = 0.85,
    ) -> None:
        self.matcher = matcher
        self.update_score = update_score
        self.stm_size = stm_size
        self.ltm_size = ltm_size
        self.update_every = update_every
        self.iou_threshold = iou_threshold
        self.stm_consistent_gamma = stm_consistent_gamma
        self.ltm_lower_bound = ltm_lower_bound
        self.min_score = min_score
        self.stm: deque[Template] = deque(maxlen=stm_size)
        self.ltm: list[Template] = []
        self.calls = 0
        self.last_box: np.ndarray | None = None

    def _template(self, rgb: np.ndarray, box: np.ndarray, step: int) -> Template:
        return Template(
            self.matcher.init(rgb, box), np.asarray(box, float).copy(), appearance_vector(rgb, box), step
        )

    def reset(self, rgb: np.ndarray, box_xywh: np.ndarray, step: int = 0) -> None:
        base = self._template(rgb, box_xywh, step)
        self.ltm = [base]
        self.stm.clear()
        self.stm.append(self._template(rgb, box_xywh, step) if self.matcher.stateful else base)
        self.calls = 0
        self.last_box = np.asarray(box_xywh, float).copy()

    def consider_for_ltm(self, t: Template) -> bool:
        """Add ``t`` to the LTM if it keeps it most diverse (largest Gram volume); the base stays."""
        base = self.ltm[0].feature
        if float(base @ t.feature) < self.ltm_lower_bound:  # not the same object any more
            return False
        if len(self.ltm) < self.ltm_size:
            self.ltm.append(t)
            return True
        feats = [m.feature for m in self.ltm]
        best_vol, best_i = gram_volume(feats), -1
        for i in range(1, len(self.ltm)):
            trial = feats.copy()
            trial[i] = t.feature
            v = gram_volume(trial)
            if v > best_vol:
                best_vol, best_i = v, i
        if best_i < 0:
            return False
        self.ltm[best_i] = t
        return True

    def update(self, rgb: np.ndarray, box_xywh: np.ndarray, step: int) -> None:
        """Every ``update_every``-th call: push a template of ``box_xywh`` into the STM (FIFO) and offer
        it to the LTM when the STM is consistent."""
        self.calls += 1
        if self.calls % self.update_every:
            return
        t = self._template(rgb, box_xywh, step)
        self.stm.append(t)
        if len(self.stm) >= 2 and gram_diversity([m.feature for m in self.stm]) < self.stm_consistent_gamma:
            if self.matcher.stateful:  # its handle is a live tracker: the LTM gets its own
                t = self._template(rgb, box_xywh, step)
            self.consider_for_ltm(t)

    @staticmethod
    def _best(cands: list[tuple[np.ndarray | None, float]]) -> tuple[np.ndarray | None, float]:
        good = [c for c in cands if c[0] is not None]
        return max(good, key=lambda c: c[1]) if good else (None, 0.0)

    def choose(
        self, stm_best: tuple[np.ndarray | None, float], ltm_best: tuple[np.ndarray | None, float]
    ) -> tuple[np.ndarray | None, float, str]:
        """STM if its box agrees with the LTM's (IoU above threshold), else LTM (and the STM restarts)."""
        sb, ss = stm_best
        lb, ls = ltm_best
        if sb is None:
            return lb, ls, "ltm"
        if lb is None or float(iou(sb, lb)) > self.iou_threshold:
            return sb, ss, "stm"
        return lb, ls, "ltm"

    def track(
        self, rgb: np.ndarray, hint_xywh: np.ndarray | None, step: int
    ) -> tuple[np.ndarray | None, float, str]:
        hint = self.last_box if hint_xywh is None else np.asarray(hint_xywh, float)
        if hint is None:
            raise HandoverStudioError("THOR memory used before reset()")
        done: dict[int, tuple[np.ndarray | None, float]] = {}
        for t in self.stm:
            done[id(t)] = self.matcher.match(t.handle, rgb, hint)
        stm_c = [done[id(t)] for t in self.stm]
        # with ncc an STM template shared with the LTM (the base, at first) is matched once
        ltm_c = [done[id(t)] if id(t) in done else self.matcher.match(t.handle, rgb, hint) for t in self.ltm]
        box, score, which = self.choose(self._best(stm_c), self._best(ltm_c))
        if which == "ltm" and box is not None:
            self.stm.clear()
            self.stm.append(self._template(rgb, box, step))
        if box is not None and score >= self.min_score:
            self.last_box = box
            if which == "stm" and score >= self.update_score:  # only confident boxes become templates
                self.update(rgb, box, step)
        return box, score, which


WORKER_MODES: tuple[str, ...] = ("thread", "lockstep")


class SiameseWorker:
    """Runs ``ThorMemory.track`` on a worker thread (``"thread"``) or in lockstep (``"lockstep"``).

    ``submit(step, rgb, hint)`` hands a frame over when the worker is idle (returns False when busy);
    ``poll(step)`` returns a finished result, or None. Lockstep computes at submit time, accepts one
    frame every ``period`` steps and releases the result ``period`` steps later; its compute time is
    reported but is not part of the caller's latency budget.
    """

    def __init__(self, memory: ThorMemory, *, mode: str = "thread", period: int = 3) -> None:
        if mode not in WORKER_MODES:
            raise HandoverStudioError(
                f"unknown Siamese worker mode {mode!r}; valid: {', '.join(WORKER_MODES)}"
            )
        self.memory = memory
        self.mode = mode
        self.period = max(1, int(period))
        self._lock = threading.Lock()
        self._busy = False
        self._result: SiameseResult | None = None
        self._ready_at = 0
        self._thread: threading.Thread | None = None
        self._last_submit = -(10**9)

    def _run(self, step: int, rgb: np.ndarray, hint: np.ndarray | None) -> SiameseResult:
        t0 = time.perf_counter()
        box, score, which = self.memory.track(rgb, hint, step)
        return SiameseResult(
            step,
            box,
            score,
            which,
            (time.perf_counter() - t0) * 1e3,
            None if hint is None else np.asarray(hint),
        )

    def busy(self) -> bool:
        with self._lock:
            return self._busy

    def submit(self, step: int, rgb: np.ndarray, hint_xywh: np.ndarray | None) -> bool:
        with self._lock:
            if self._busy or self._result is not None:
                return False
            if self.mode == "lockstep" and step - self._last_submit < self.period:
                return False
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
        self.memory.reset(rgb, box_xywh, step)
