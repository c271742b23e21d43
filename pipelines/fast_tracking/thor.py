"""THOR's template memories (fast-perception paper, section 3.2.3), over any Siamese matcher.

- a short-term memory (STM, FIFO) updated with the tracked box every k-th call, and a long-term memory
  (LTM) of the M most diverse templates, diversity being the volume (Gram determinant) of their
  normalised appearance vectors (:func:`appearance_vector`, :func:`gram_volume`); the first template is
  kept in the LTM;
- a new template enters the LTM only when the STM is consistent (its diversity gamma,
  :func:`gram_diversity`, is low) and it is similar enough to the first template;
- the STM's and the LTM's best candidates are compared by IoU: above the threshold the STM box is used,
  otherwise the LTM box, and the STM is re-initialised;
- ours: each result is verified against the LTM (:meth:`ThorMemory.verify`, :func:`verification_margins`):
  does the Siamese box look more like the object's templates than the box it was searched from?

The matchers (``MATCHERS``) and the worker that runs the memory late are in
:mod:`pipelines.fast_tracking.siamese`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol

import cv2
import numpy as np

from pipelines.common.boxes import crop, iou
from pipelines.common.errors import HandoverStudioError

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


def verification_vector(rgb: np.ndarray, box_xywh: np.ndarray, matcher: Any = None) -> np.ndarray:
    """Unit vector of the box's own pixels, for telling which of two boxes is the object: the matcher's
    ``verify_feature`` (NanoTrack's backbone features of the tight crop) when it has one, else the
    box's :func:`appearance_vector`."""
    fn = getattr(matcher, "verify_feature", None)
    v = appearance_vector(rgb, box_xywh) if fn is None else np.asarray(fn(rgb, box_xywh), np.float64).ravel()
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else v


def centred_like(box_xywh: np.ndarray, size_of_xywh: np.ndarray) -> np.ndarray:
    """``box_xywh``'s centre with ``size_of_xywh``'s width and height."""
    b, s = np.asarray(box_xywh, np.float64), np.asarray(size_of_xywh, np.float64)
    return np.array([b[0] + b[2] / 2 - s[2] / 2, b[1] + b[3] / 2 - s[3] / 2, s[2], s[3]])


def verification_margins(v_box: float, v_moved: float, v_hint: float) -> tuple[float, float]:
    """``(position margin, size margin)`` of a Siamese box from three similarities to the object's
    templates: of the box, of the hint's size moved to the box's centre (``centred_like``), and of the
    hint (the box it was searched from, the filter's). Positive: the Siamese's centre (size) looks more
    like the object than the hint's; the two sum to the whole box's margin."""
    return v_moved - v_hint, v_box - v_moved


@dataclass(eq=False)
class Template:
    """One memory slot: the matcher's handle, the box it was cut from, its appearance vector and (when
    the memory verifies) its verification vector."""

    handle: Any
    box_xywh: np.ndarray
    feature: np.ndarray
    step: int
    verify: np.ndarray | None = None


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
        verify: bool = False,
        verify_recent: int = 0,
        verify_agree_iou: float = 0.5,
    ) -> None:
        self.matcher = matcher
        self.verifies = verify
        self.verify_agree_iou = verify_agree_iou
        # the object's later appearance: verification vectors of the last results the filter agreed with
        self.recent: deque[np.ndarray] = deque(maxlen=max(0, int(verify_recent)))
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
            self.matcher.init(rgb, box),
            np.asarray(box, float).copy(),
            appearance_vector(rgb, box),
            step,
            verification_vector(rgb, box, self.matcher) if self.verifies else None,
        )

    def verify(
        self, rgb: np.ndarray, box_xywh: np.ndarray, hint_xywh: np.ndarray
    ) -> tuple[float, float] | None:
        """:func:`verification_margins` of ``box_xywh`` against ``hint_xywh`` in ``rgb``, each box's
        similarity being its best cosine with the LTM's templates (the first one and the long-term
        store) and the recent appearances (``verify_recent``). NanoTrack's own score is about 1.0
        wherever its box lands on real clips; this asks which box looks more like the object. None when
        the memory does not verify.

        The recent appearances: a verified box, one that overlaps its hint by more than
        ``verify_agree_iou`` (the Siamese search and the filter, flow-driven between Siamese results,
        agree on the object) and looks at least as much like the object as the hint (the margins' sum
        is not negative), is kept as a reference (FIFO, ``verify_recent`` of them). The verification
        then follows an object whose look changes (a clear cup lifted off the table) instead of the
        first frame's alone, and a box that jumps off the object's recent look loses. A box judged
        worse than the hint is not kept: kept, the Siamese's own bias (a box widened onto the fingers)
        would be what its next boxes are compared with."""
        refs = [t.verify for t in self.ltm if t.verify is not None]
        if not self.verifies or not refs:
            return None
        R = np.stack(refs + list(self.recent))

        def sim(v: np.ndarray) -> float:
            return float(np.max(R @ v))

        box, hint = np.asarray(box_xywh, np.float64), np.asarray(hint_xywh, np.float64)
        v_box = verification_vector(rgb, box, self.matcher)
        v_hint = verification_vector(rgb, hint, self.matcher)
        margins = verification_margins(
            sim(v_box),
            sim(verification_vector(rgb, centred_like(box, hint), self.matcher)),
            sim(v_hint),
        )
        if (
            self.recent.maxlen
            and float(iou(box, hint)) > self.verify_agree_iou
            and margins[0] + margins[1] >= 0
        ):
            self.recent.append(v_box)
        return margins

    def reset(self, rgb: np.ndarray, box_xywh: np.ndarray, step: int = 0) -> None:
        base = self._template(rgb, box_xywh, step)
        self.ltm = [base]
        self.recent.clear()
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
