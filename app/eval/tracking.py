"""Tracker results against ground truth: the fast-perception paper's Tables 1 and 2.

Per run (a recording tracked by one method): IoU (mean), P (share of frames with IoU > 0.5) and nCLE
from :func:`pipelines.metrics.tracking_metrics`. Per scenario and method the table reports the mean
of the runs' IoU, P and nCLE, and min IoU = the lowest of the runs' IoU (the paper: "the minimum value of
the IoU among all the experiments in the specific scenario"); IoU, min IoU and P in %.

Beside that table, each run is scored by the named protocols of :func:`pipelines.metrics.protocol_blocks`
(``paper``, ``got10k``, ``otb``): :func:`protocol_rows` gives per scenario and method the GOT-10k figures
over the runs' pooled frames and the OTB figures averaged over the runs, as the official toolkits pool
their sequences.

Ground truth comes from the label store when the recording has labels there, else from the
generator's ``NAME.gt/groundtruth.txt`` (+ ``absence.label``), else from the recording's gt_box topic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.constants import META_SCENARIO, ROLE_GT_BOX
from app.labels.boxes import LabelError
from pipelines.metrics import (
    GOT10K_COUNTS,
    OTB_COUNTS,
    PAPER_COUNTS,
    got10k_ious,
    got10k_pooled,
    iou,
    otb_curves,
    otb_pooled,
    paper_block,
    scenario_min_iou,
    tracking_metrics,
)

TABLE_COLUMNS = ("scenario", "method", "runs", "IoU", "min IoU", "P", "nCLE")
GOT10K_COLUMNS = ("scenario", "method", "runs", "frames", "AO", "SR50", "SR75")
OTB_COLUMNS = ("scenario", "method", "runs", "frames", "AUC", "Prec20")
PROTOCOL_COUNTS = {"paper": PAPER_COUNTS, "got10k": GOT10K_COUNTS, "otb": OTB_COUNTS}


@dataclass(frozen=True)
class GroundTruth:
    boxes: np.ndarray  # (N, 4) xywh, NaN where unlabelled
    absent: np.ndarray  # (N,) bool
    source: str
    cover: np.ndarray | None = None  # (N,) visible eighths 0..8, None when the source has none


@dataclass(frozen=True)
class Run:
    recording: str
    scenario: str
    method: str
    metrics: dict[str, float]
    ious: np.ndarray  # per counted frame
    got10k_ious: np.ndarray | None = None  # per frame GOT-10k's evaluation counts
    otb_success: np.ndarray | None = None  # OTB success curve (21 IoU thresholds)
    otb_precision: np.ndarray | None = None  # OTB precision curve (0..50 px)
    otb_frames: int = 0

    @property
    def otb(self) -> tuple[np.ndarray, np.ndarray, int] | None:
        """``(success curve, precision curve, frames)`` as :func:`pipelines.metrics.otb_pooled` takes them."""
        if self.otb_success is None or self.otb_precision is None:
            return None
        return self.otb_success, self.otb_precision, self.otb_frames

    def blocks(self) -> dict[str, dict[str, Any]]:
        """This run's ``paper``, ``got10k`` and ``otb`` blocks (as ``metrics.json`` writes them)."""
        out: dict[str, dict[str, Any]] = {"paper": paper_block(self.metrics)}
        if self.got10k_ious is not None:
            out["got10k"] = got10k_pooled([self.got10k_ious])
        if self.otb is not None:
            out["otb"] = otb_pooled([self.otb])
        return out


def gt_from_labels(rec_path: Path, n_frames: int, track_id: int | None = None) -> GroundTruth | None:
    from app.labels.store import db_path_for, open_store_for, parse_db

    named = parse_db(None)[1] is not None  # --labels-db / $HANDOVER_STUDIO_LABELS_DB
    if not named and not any(db_path_for(p).is_file() for p in list(rec_path.resolve().parents)[:4]):
        return None
    store, key = open_store_for(rec_path)
    tracks = store.tracks(key)
    if not tracks:
        return None
    tid = track_id if track_id is not None else tracks[0].track_id
    labels = store.resolve(key, tid, n_frames)
    boxes = np.array([lab.box_xywh if lab is not None and lab.box_xywh else (np.nan,) * 4 for lab in labels])
    absent = np.array([lab is None or lab.absent for lab in labels])
    cover = np.array([0 if lab is None or lab.absent else lab.cover for lab in labels], dtype=np.int64)
    return GroundTruth(boxes.reshape(-1, 4), absent, f"labels {store.db_path.name} track {tid}", cover)


def gt_from_got10k(folder: Path, n_frames: int) -> GroundTruth | None:
    gt = folder / "groundtruth.txt"
    if not gt.is_file():
        return None
    from app.labels.formats.got10k import read_box_rows, read_cover, read_flags

    boxes = read_box_rows(gt, "GOT-10k groundtruth.txt")
    if len(boxes) != n_frames:
        raise LabelError(f"{gt} has {len(boxes)} boxes, the recording has {n_frames} frames")
    absent = read_flags(folder / "absence.label", len(boxes))
    return GroundTruth(boxes, absent, str(gt), read_cover(folder / "cover.label", len(boxes)))


def gt_from_topic(rec: Any) -> GroundTruth | None:
    if ROLE_GT_BOX not in rec.roles:
        return None
    n = len(rec)
    boxes = np.full((n, 4), np.nan)
    absent = np.ones(n, bool)
    cover = np.full(n, -1, dtype=np.int64)  # -1: the message gives none
    times = np.asarray(rec.timeline_ns)
    for t_ns, payload in rec.messages(ROLE_GT_BOX):
        i = int(np.searchsorted(times, t_ns, side="right")) - 1
        j = i if i >= 0 and times[i] == t_ns else int(np.searchsorted(times, t_ns))
        box = payload.get("box_xywh") if isinstance(payload, dict) else None
        if 0 <= j < n and box is not None:
            try:
                boxes[j] = np.asarray(box, dtype=np.float64).reshape(4)
            except (TypeError, ValueError):
                raise LabelError(
                    f"{getattr(rec, 'path', '')} [topic {rec.roles[ROLE_GT_BOX]}] t={t_ns} ns: box_xywh "
                    f"{str(box)[:40]!r} is not 4 numbers"
                ) from None
            absent[j] = bool(payload.get("absent", False))
            c = payload.get("cover")
            if isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= 8:
                cover[j] = c
    known = cover >= 0
    return GroundTruth(
        boxes,
        absent,
        f"topic {rec.roles[ROLE_GT_BOX]}",
        np.where(known, cover, np.where(absent, 0, 8)) if known.any() else None,
    )


def ground_truth(rec_path: Path, rec: Any) -> GroundTruth:
    n = len(rec)
    for gt in (
        gt_from_labels(rec_path, n),
        gt_from_got10k(rec_path.with_suffix(".gt"), n),
        gt_from_topic(rec),
    ):
        if gt is not None:
            return gt
    raise LabelError(
        f"{rec_path}: no ground truth (no labels, no {rec_path.with_suffix('.gt')}/groundtruth.txt, no gt_box topic)"
    )


def predictions_from_file(path: Path, n_frames: int) -> np.ndarray:
    """A GOT-10k-style result file: one ``x,y,w,h`` line per frame (NaN or 0-size = lost)."""
    if not path.is_file():
        raise LabelError(f"tracker results {path} not found")
    from app.labels.formats.got10k import read_box_rows

    rows = read_box_rows(path, "tracker results file", extra_columns=True)
    lost = ~((rows[:, 2] > 0) & (rows[:, 3] > 0))  # NaN compares False: lost too
    rows[lost] = np.nan
    arr = np.asarray(rows, dtype=float).reshape(-1, 4)
    if len(arr) != n_frames:
        raise LabelError(f"{path} has {len(arr)} boxes, the recording has {n_frames} frames")
    return arr


def run_fast_tracker(
    rec: Any, gt: GroundTruth, *, ablation: str = "full", models_dir: Path | None = None
) -> np.ndarray:
    """Track a recording with the fast tracker (``TrackerConfig(ablation=...)``), initialised on the first GT box.

    The Siamese worker runs in ``lockstep`` (every ``siamese_period`` frames, delivered that many frames
    late), so an evaluation gives the same numbers on any machine; the dashboard uses the real thread.
    """
    from pipelines.fast_tracking.config import TrackerConfig
    from pipelines.fast_tracking.runner import FastTracker

    first = next(
        (i for i in range(len(gt.boxes)) if not gt.absent[i] and np.all(np.isfinite(gt.boxes[i]))), None
    )
    if first is None:
        raise LabelError(f"{rec.path}: no ground-truth box to initialise the tracker on")
    tracker = FastTracker(TrackerConfig(ablation=ablation, siamese_mode="lockstep"), models_dir=models_dir)
    out = np.full((len(rec), 4), np.nan)
    try:
        x, y, w, h = (float(v) for v in gt.boxes[first])
        tracker.reset((x, y, w, h))
        for i in range(first, len(rec)):
            res = tracker.step(rec.frame(i))
            if res.box_xywh is not None:
                out[i] = res.box_xywh
    finally:
        tracker.close()
    return out


def evaluate_run(
    recording: str,
    scenario: str,
    method: str,
    pred: np.ndarray,
    gt: GroundTruth,
    image_size: tuple[int, int] | None = None,
) -> Run:
    """Score one run by every protocol; ``image_size`` (width, height) is GOT-10k's clip bound."""
    from pipelines.metrics import valid_gt_mask

    m = tracking_metrics(pred, gt.boxes, gt.absent)
    keep = valid_gt_mask(gt.boxes, gt.absent)
    return Run(
        recording,
        scenario,
        method,
        m,
        iou(pred[keep], gt.boxes[keep]),
        got10k_ious(pred, gt.boxes, gt.absent, gt.cover, image_size),
        *otb_curves(pred, gt.boxes, gt.absent),
    )


def scenario_of(rec: Any) -> str:
    return str(rec.metadata.get(META_SCENARIO, {}).get("scenario", "")) or "all"


def object_of(rec: Any) -> str:
    """The generator's object of a recording ("" when its metadata does not name one)."""
    return str(rec.metadata.get(META_SCENARIO, {}).get("object", ""))


def table_rows(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """Rows of Table 1 / 2: per scenario and method, IoU, min IoU, P in % and nCLE."""
    rows = []
    keys = sorted({(r.scenario, r.method) for r in runs}, key=lambda k: (k[0], k[1]))
    for scenario, method in keys:
        rs = [r for r in runs if r.scenario == scenario and r.method == method]

        def mean(name: str, rs: list[Run] = rs) -> float:
            vals = [r.metrics[name] for r in rs if not math.isnan(r.metrics[name])]
            return float(np.mean(vals)) if vals else float("nan")

        rows.append(
            {
                "scenario": scenario,
                "method": method,
                "runs": len(rs),
                "IoU": 100 * mean("iou_mean"),
                "min IoU": 100 * scenario_min_iou([r.metrics["iou_mean"] for r in rs]),
                "P": 100 * mean("precision"),
                "nCLE": mean("ncle"),
            }
        )
    return rows


def protocol_rows(runs: Sequence[Run]) -> dict[str, list[dict[str, Any]]]:
    """Per scenario and method, ``{"got10k": rows, "otb": rows}``: GOT-10k's AO, SR50, SR75 over the runs'
    pooled frames; OTB's success AUC and 20 px precision of the runs' averaged curves (AO, SR, AUC and
    precision in %)."""
    out: dict[str, list[dict[str, Any]]] = {"got10k": [], "otb": []}
    keys = sorted({(r.scenario, r.method) for r in runs})
    for scenario, method in keys:
        rs = [r for r in runs if r.scenario == scenario and r.method == method]
        g = got10k_pooled([r.got10k_ious for r in rs if r.got10k_ious is not None])
        o = otb_pooled([r.otb for r in rs if r.otb is not None])
        head = {"scenario": scenario, "method": method, "runs": len(rs)}
        out["got10k"].append(
            {
                **head,
                "frames": g["n_frames"],
                "AO": 100 * g["ao"],
                "SR50": 100 * g["sr50"],
                "SR75": 100 * g["sr75"],
            }
        )
        out["otb"].append(
            {
                **head,
                "frames": o["n_frames"],
                "AUC": 100 * o["success_auc"],
                "Prec20": 100 * o["precision_20px"],
            }
        )
    return out


def protocol_report(runs: Sequence[Run]) -> dict[str, Any]:
    """``protocols.json``: per scenario and method the three blocks (``paper`` = the table's row), each
    with what it counts, and each run's blocks."""
    report: dict[str, Any] = {"counts": dict(PROTOCOL_COUNTS), "groups": [], "runs": []}
    paper = {(r["scenario"], r["method"]): r for r in table_rows(runs)}
    for scenario, method in sorted({(r.scenario, r.method) for r in runs}):
        rs = [r for r in runs if r.scenario == scenario and r.method == method]
        row = paper[(scenario, method)]
        report["groups"].append(
            {
                "scenario": scenario,
                "method": method,
                "runs": len(rs),
                "paper": {
                    "counts": PAPER_COUNTS,
                    "iou_mean": row["IoU"] / 100,
                    "min_iou": row["min IoU"] / 100,
                    "precision": row["P"] / 100,
                    "ncle": row["nCLE"],
                },
                "got10k": got10k_pooled([r.got10k_ious for r in rs if r.got10k_ious is not None]),
                "otb": otb_pooled([r.otb for r in rs if r.otb is not None]),
            }
        )
    for r in runs:
        report["runs"].append(
            {"recording": r.recording, "scenario": r.scenario, "method": r.method, **r.blocks()}
        )
    return report


def plot_rows(rows: Sequence[dict[str, Any]], out_dir: Path, stem: str = "tracking") -> list[Path]:
    from app.eval.tables import bar_plot

    scenarios = sorted({r["scenario"] for r in rows})
    methods = sorted({r["method"] for r in rows})
    paths = []
    for metric, ylim in (("IoU", (0, 100)), ("P", (0, 100)), ("min IoU", (0, 100)), ("nCLE", None)):
        series = {
            m: [
                next((r[metric] for r in rows if r["scenario"] == s and r["method"] == m), float("nan"))
                for s in scenarios
            ]
            for m in methods
        }
        name = metric.replace(" ", "_").lower()
        paths.append(
            bar_plot(
                scenarios, series, out_dir / f"{stem}_{name}.png", title=metric, ylabel=metric, ylim=ylim
            )
        )
    return paths
