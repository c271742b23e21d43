"""Tracking and joint-angle metrics: pure, vectorised functions.

Box convention everywhere: ``box_xywh`` = top-left ``x, y``, width ``w``, height ``h`` in pixels
(GOT-10k; the box geometry, ``iou`` included, is :mod:`pipelines.common.boxes`). Arrays of boxes are
``(N, 4)``; a lost prediction is a row of NaN (or ``None`` in a list), which scores IoU 0 and an infinite
centre error.

Definitions (FACTS.md):
- ``iou_mean`` (the fast-perception paper's IoU, the GOT-10k ``ao``): mean per-frame IoU.
- ``iou_min`` of one run: its lowest per-frame IoU (a per-run diagnostic). The paper's *min IoU* of a
  scenario is different: "the minimum value of the IoU among all the experiments in the specific
  scenario", the lowest of the runs' mean IoU (:func:`scenario_min_iou`); the tables use that.
- ``precision`` (P) and ``sr50``: share of frames with IoU > 0.5.
- ``ncle``: RMSE of the centre location error normalised per axis by the ground-truth box size,
  ``sqrt(mean((dx / w_gt)^2 + (dy / h_gt)^2))`` over the frames with a prediction (lost frames are
  already scored by IoU and P, and would make it infinite).
- ``auc``: area under the success curve, mean over the 21 IoU thresholds ``0, 0.05, ..., 1`` of the
  share of frames with IoU > threshold (got10k-toolkit).
- ``prec20px``: share of frames with centre error <= 20 px.
Frames where the object is absent (``absent[i]`` true, or a ground-truth row of NaN / zero size) are
skipped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipelines.common.boxes import centre, iou

SUCCESS_THRESHOLDS = np.linspace(0.0, 1.0, 21)


def as_boxes(boxes: np.ndarray | Sequence[Sequence[float] | np.ndarray | None]) -> np.ndarray:
    """``(N, 4)`` float64 array from an array or a list of boxes where ``None`` means "no box" (NaN row)."""
    if isinstance(boxes, np.ndarray):
        arr = np.asarray(boxes, dtype=np.float64)
        return arr.reshape(1, 4) if arr.ndim == 1 else arr.reshape(-1, 4)
    rows = [np.full(4, np.nan) if b is None else np.asarray(b, dtype=np.float64).reshape(4) for b in boxes]
    return np.stack(rows) if rows else np.zeros((0, 4))


def center_error(a_xywh: np.ndarray, b_xywh: np.ndarray) -> np.ndarray:
    """Euclidean distance in pixels between box centres (broadcast); ``inf`` where a box is NaN."""
    d = centre(a_xywh) - centre(b_xywh)
    e = np.sqrt(np.sum(d * d, axis=-1))
    return np.where(np.isfinite(e), e, np.inf)


def normalized_center_error(pred_xywh: np.ndarray, gt_xywh: np.ndarray) -> np.ndarray:
    """Centre error normalised per axis by the ground-truth size: ``hypot(dx / w_gt, dy / h_gt)``; ``inf`` if lost."""
    g = np.asarray(gt_xywh, dtype=np.float64)
    d = centre(pred_xywh) - centre(g)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.sqrt((d[..., 0] / g[..., 2]) ** 2 + (d[..., 1] / g[..., 3]) ** 2)
    return np.where(np.isfinite(n), n, np.inf)


def valid_gt_mask(gt_xywh: np.ndarray, absent: np.ndarray | Sequence[bool] | None = None) -> np.ndarray:
    """Frames that count: the object is present and its ground-truth box is finite with positive size."""
    g = as_boxes(gt_xywh)
    ok = np.all(np.isfinite(g), axis=1) & (g[:, 2] > 0) & (g[:, 3] > 0)
    if absent is not None:
        ok &= ~np.asarray(absent, dtype=bool).reshape(-1)
    return ok


def scenario_min_iou(run_iou_means: Sequence[float] | np.ndarray) -> float:
    """The paper's min IoU of a scenario: the lowest mean IoU over its runs (NaN runs are skipped)."""
    v = np.asarray(run_iou_means, float)
    v = v[np.isfinite(v)]
    return float(v.min()) if v.size else float("nan")


@dataclass(frozen=True)
class PairedDifference:
    """``b - a`` over paired runs: mean, a bootstrap confidence interval of the mean, runs b won and tied."""

    mean: float
    lo: float
    hi: float
    wins: int
    n: int
    ties: int = 0

    @property
    def resolved(self) -> bool:
        """The interval excludes zero, over at least ``MIN_RUNS_TO_RESOLVE`` runs: the runs tell the two
        apart."""
        return self.n >= MIN_RUNS_TO_RESOLVE and (self.lo > 0 or self.hi < 0)


MIN_RUNS_TO_RESOLVE = 5
"""Below this the percentile bootstrap's resampled means take few distinct values and its interval is
too narrow (two runs of the same sign always exclude zero), so no difference is called resolved."""


def paired_difference(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    *,
    confidence: float = 0.95,
    n_boot: int = 4000,
    seed: int = 0,
) -> PairedDifference:
    """How much ``b`` beats ``a`` on the same runs (e.g. two trackers' mean IoU per recording).

    Percentile bootstrap over runs of the mean paired difference (pairs with a NaN are dropped);
    deterministic for a given ``seed``. With one pair the interval is that difference.
    """
    d = np.asarray(b, float) - np.asarray(a, float)
    d = d[np.isfinite(d)]
    if d.size == 0:
        nan = float("nan")
        return PairedDifference(nan, nan, nan, 0, 0)
    wins = int((d > 1e-9).sum())
    ties = int((np.abs(d) <= 1e-9).sum())  # the same boxes (e.g. an ablation whose source never fired)
    if d.size == 1:
        return PairedDifference(float(d[0]), float(d[0]), float(d[0]), wins, 1, ties)
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, d.size, size=(n_boot, d.size))].mean(axis=1)
    tail = 100 * (1 - confidence) / 2
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return PairedDifference(float(d.mean()), float(lo), float(hi), wins, int(d.size), ties)


def tracking_metrics(
    pred: np.ndarray | Sequence[Sequence[float] | np.ndarray | None],
    gt: np.ndarray | Sequence[Sequence[float] | np.ndarray | None],
    absent: np.ndarray | Sequence[bool] | None = None,
) -> dict[str, float]:
    """All tracking metrics of one run (see the module docstring); ``pred`` and ``gt`` are ``(N, 4)`` xywh.

    Returns ``iou_mean, iou_min, precision, ncle, ao, sr50, auc, prec20px, n_frames, n_lost``
    (``n_lost``: counted frames with no prediction). With no frame to count, every metric is NaN.
    """
    p = as_boxes(pred)
    g = as_boxes(gt)
    if p.shape != g.shape:
        raise ValueError(f"pred has {len(p)} boxes, gt has {len(g)}; they must match frame for frame")
    keep = valid_gt_mask(g, absent)
    p, g = p[keep], g[keep]
    n = len(g)
    if n == 0:
        nan = float("nan")
        return dict(
            iou_mean=nan,
            iou_min=nan,
            precision=nan,
            ncle=nan,
            ao=nan,
            sr50=nan,
            auc=nan,
            prec20px=nan,
            n_frames=0.0,
            n_lost=0.0,
        )
    ious = iou(p, g)
    ce = center_error(p, g)
    nce = normalized_center_error(p, g)
    lost = ~np.all(np.isfinite(p), axis=1)
    success = (ious[:, None] > SUCCESS_THRESHOLDS[None, :]).mean(axis=0)
    sr50 = float(np.mean(ious > 0.5))
    return dict(
        iou_mean=float(ious.mean()),
        iou_min=float(ious.min()),
        precision=sr50,
        ncle=float(np.sqrt(np.mean(nce[~lost] ** 2))) if (~lost).any() else float("nan"),
        ao=float(ious.mean()),
        sr50=sr50,
        auc=float(success.mean()),
        prec20px=float(np.mean(ce <= 20.0)),
        n_frames=float(n),
        n_lost=float(lost.sum()),
    )


def joint_errors_deg(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """MAE and RMSE in degrees of joint angles: ``pred``, ``gt`` ``(N, J)`` (or ``(J,)``) in degrees.

    Angle differences are wrapped to [-180, 180) so 179 vs -179 is 2 degrees. NaN entries are skipped.
    """
    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if p.shape != g.shape:
        raise ValueError(f"pred shape {p.shape} != gt shape {g.shape}")
    d = (p - g + 180.0) % 360.0 - 180.0
    d = d[np.isfinite(d)]
    if d.size == 0:
        return dict(mae_deg=float("nan"), rmse_deg=float("nan"))
    return dict(mae_deg=float(np.mean(np.abs(d))), rmse_deg=float(np.sqrt(np.mean(d * d))))
