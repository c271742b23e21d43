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

Named protocols (:func:`protocol_blocks`; ``metrics.json`` and ``eval tracking`` report all three, each
block saying in ``counts`` which frames it counted):

- ``paper``: the fast-perception paper's IoU, min IoU, P and nCLE as above (every present frame,
  frame 0 included, cover ignored). Quote it beside that paper's tables.
- ``got10k``: the official GOT-10k toolkit's ``ExperimentGOT10k.report`` (got10k 0.1.3): frame 0
  excluded (the tracker was given it), frames with cover 0 excluded (and absent ones: GOT-10k marks them
  cover 0), both boxes clipped to the image as the toolkit does (``rect_iou(..., bound=resolution)``, its
  clip included: a box starting left of the image keeps its width), IoU with the toolkit's ``eps``; AO =
  mean IoU, SR50 / SR75 = share of frames with IoU > 0.5 / 0.75, the success curve at 101 thresholds
  ``linspace(0, 1, 101)``. Over several recordings the frames are pooled (:func:`got10k_pooled`), as
  the toolkit pools sequences. A lost prediction (NaN) scores IoU 0, as the toolkit scores ``0,0,0,0``.
- ``otb``: the OTB toolkit's definition (got10k's ``ExperimentOTB``): every frame, frame 0's prediction
  replaced by the ground truth, no clipping; success AUC = mean of the success curve at 21 thresholds
  ``linspace(0, 1, 21)``; precision = share of frames with centre error <= 20 px (and the curve at
  0..50 px). Over several recordings the curves are averaged per sequence (:func:`otb_pooled`). Absent
  frames (OTB has none) are skipped; a lost prediction has an infinite centre error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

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


GOT10K_THRESHOLDS = np.linspace(0.0, 1.0, 101)  # ExperimentGOT10k.nbins_iou
OTB_IOU_THRESHOLDS = np.linspace(0.0, 1.0, 21)  # ExperimentOTB.nbins_iou
OTB_CE_THRESHOLDS = np.arange(0, 51)  # ExperimentOTB.nbins_ce: 0..50 px
_EPS = np.finfo(float).eps  # got10k.utils.metrics.rect_iou's

PAPER_COUNTS = "every frame with a ground-truth box, frame 0 included; absent frames skipped; cover ignored"
GOT10K_COUNTS = (
    "GOT-10k toolkit (ExperimentGOT10k): frame 0 excluded; absent and cover-0 frames excluded; boxes clipped "
    "to the image; frames pooled over recordings"
)
OTB_COUNTS = (
    "OTB toolkit (ExperimentOTB): every frame, frame 0 set to the ground truth; absent frames skipped; "
    "curves averaged over recordings"
)


def _toolkit_iou(a: np.ndarray, b: np.ndarray, bound: tuple[int, int] | None) -> np.ndarray:
    """``got10k.utils.metrics.rect_iou`` (clip to ``bound`` = (width, height) when given), NaN rows as
    ``0,0,0,0``."""
    a = np.nan_to_num(np.array(a, dtype=np.float64).reshape(-1, 4), nan=0.0)
    b = np.nan_to_num(np.array(b, dtype=np.float64).reshape(-1, 4), nan=0.0)
    if bound is not None:
        for r in (a, b):  # the toolkit's clip, in its order (w is clipped against the clipped x)
            r[:, 0] = np.clip(r[:, 0], 0, bound[0])
            r[:, 1] = np.clip(r[:, 1], 0, bound[1])
            r[:, 2] = np.clip(r[:, 2], 0, bound[0] - r[:, 0])
            r[:, 3] = np.clip(r[:, 3], 0, bound[1] - r[:, 1])
    x1 = np.maximum(a[:, 0], b[:, 0])
    y1 = np.maximum(a[:, 1], b[:, 1])
    x2 = np.minimum(a[:, 0] + a[:, 2], b[:, 0] + b[:, 2])
    y2 = np.minimum(a[:, 1] + a[:, 3], b[:, 1] + b[:, 3])
    inter = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
    union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter
    return np.clip(inter / (union + _EPS), 0.0, 1.0)


def got10k_ious(
    pred: np.ndarray | Sequence[Sequence[float] | np.ndarray | None],
    gt: np.ndarray | Sequence[Sequence[float] | np.ndarray | None],
    absent: np.ndarray | Sequence[bool] | None = None,
    cover: np.ndarray | Sequence[int] | None = None,
    image_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Per-frame IoU of the frames GOT-10k's evaluation counts (frame 0, absent and cover-0 frames
    excluded; see the module docstring). ``cover``: visible eighths per frame (``None``: unknown, every
    present frame counts); ``image_size``: ``(width, height)``, the toolkit's clip bound (``None``: no clip)."""
    p, g = as_boxes(pred), as_boxes(gt)
    if p.shape != g.shape:
        raise ValueError(f"pred has {len(p)} boxes, gt has {len(g)}; they must match frame for frame")
    keep = valid_gt_mask(g, absent)
    if cover is not None:
        keep &= np.asarray(cover).reshape(-1) > 0
    keep[:1] = False
    return _toolkit_iou(p[keep], g[keep], image_size)


def got10k_pooled(ious: Sequence[np.ndarray] | np.ndarray) -> dict[str, Any]:
    """The ``got10k`` block from the counted frames' IoUs of one or more runs (pooled, as the toolkit's
    overall figures are): ``ao``, ``sr50``, ``sr75``, ``success_curve`` (101 values), ``n_frames``."""
    arrs = [np.asarray(ious, np.float64).reshape(-1)] if isinstance(ious, np.ndarray) else list(ious)
    v = np.concatenate([np.asarray(a, np.float64).reshape(-1) for a in arrs]) if arrs else np.zeros(0)
    nan = float("nan")
    if v.size == 0:
        return dict(counts=GOT10K_COUNTS, ao=nan, sr50=nan, sr75=nan, success_curve=[], n_frames=0)
    curve = np.mean(v[:, None] > GOT10K_THRESHOLDS[None, :], axis=0)
    return dict(
        counts=GOT10K_COUNTS,
        ao=float(np.mean(v)),
        sr50=float(np.mean(v > 0.5)),
        sr75=float(np.mean(v > 0.75)),
        success_curve=[float(c) for c in curve],
        n_frames=int(v.size),
    )


def otb_curves(
    pred: np.ndarray | Sequence[Sequence[float] | np.ndarray | None],
    gt: np.ndarray | Sequence[Sequence[float] | np.ndarray | None],
    absent: np.ndarray | Sequence[bool] | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """One run's OTB success curve (21 IoU thresholds), precision curve (0..50 px) and frame count."""
    p, g = as_boxes(pred).copy(), as_boxes(gt)
    if p.shape != g.shape:
        raise ValueError(f"pred has {len(p)} boxes, gt has {len(g)}; they must match frame for frame")
    if len(p):
        p[0] = g[0]  # ExperimentOTB.report: boxes[0] = anno[0]
    keep = valid_gt_mask(g, absent)
    p, g = p[keep], g[keep]
    if not len(g):
        return np.full(len(OTB_IOU_THRESHOLDS), np.nan), np.full(len(OTB_CE_THRESHOLDS), np.nan), 0
    ious = _toolkit_iou(p, g, None)
    ce = center_error(p, g)
    succ = np.mean(ious[:, None] > OTB_IOU_THRESHOLDS[None, :], axis=0)
    prec = np.mean(ce[:, None] <= OTB_CE_THRESHOLDS[None, :], axis=0)
    return succ, prec, int(len(g))


def otb_pooled(curves: Sequence[tuple[np.ndarray, np.ndarray, int]]) -> dict[str, Any]:
    """The ``otb`` block from runs' :func:`otb_curves` (averaged per run, as ExperimentOTB averages its
    sequences): ``success_auc``, ``precision_20px``, ``success_rate_50``, both curves, ``n_frames``."""
    runs = [c for c in curves if c[2] > 0]
    nan = float("nan")
    if not runs:
        return dict(
            counts=OTB_COUNTS, success_auc=nan, precision_20px=nan, success_rate_50=nan,
            success_curve=[], precision_curve=[], n_frames=0,
        )  # fmt: skip
    succ = np.mean([c[0] for c in runs], axis=0)
    prec = np.mean([c[1] for c in runs], axis=0)
    return dict(
        counts=OTB_COUNTS,
        success_auc=float(np.mean(succ)),
        precision_20px=float(prec[20]),
        success_rate_50=float(succ[len(OTB_IOU_THRESHOLDS) // 2]),
        success_curve=[float(c) for c in succ],
        precision_curve=[float(c) for c in prec],
        n_frames=int(sum(c[2] for c in runs)),
    )


def paper_block(m: dict[str, float]) -> dict[str, Any]:
    """The ``paper`` block from :func:`tracking_metrics`' dict: IoU, min IoU (of this run's frames), P, nCLE."""
    return dict(
        counts=PAPER_COUNTS,
        iou_mean=m["iou_mean"],
        iou_min=m["iou_min"],
        precision=m["precision"],
        ncle=m["ncle"],
        n_frames=int(m["n_frames"]),
        n_lost=int(m["n_lost"]),
    )


def protocol_blocks(
    pred: np.ndarray | Sequence[Sequence[float] | np.ndarray | None],
    gt: np.ndarray | Sequence[Sequence[float] | np.ndarray | None],
    absent: np.ndarray | Sequence[bool] | None = None,
    cover: np.ndarray | Sequence[int] | None = None,
    image_size: tuple[int, int] | None = None,
) -> dict[str, dict[str, Any]]:
    """``{"paper": ..., "got10k": ..., "otb": ...}`` of one run (see the module docstring)."""
    return {
        "paper": paper_block(tracking_metrics(pred, gt, absent)),
        "got10k": got10k_pooled([got10k_ious(pred, gt, absent, cover, image_size)]),
        "otb": otb_pooled([otb_curves(pred, gt, absent)]),
    }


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
