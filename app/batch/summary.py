"""A batch's summary (``summary.csv`` and ``summary.json``, a row a recording) and the tables ``eval``
writes, over the whole set.

A row: the recording's stem and path, its status (``ok``, ``failed``, ``skipped``: complete from an
earlier run, ``interrupted``, ``not run``), seconds, the failure's one line, and the command's key metrics:
``metrics.json``'s numbers (a nested block's as ``block.key``) for ``track`` and ``pose``, and the
``tracking.csv`` / ``pose.csv`` figures of ``eval``.

The whole-set tables are those of ``eval tracking`` / ``eval pose`` over every recording that completed:
``track``'s from each recording's ``boxes.txt`` and its ground truth (method ``ours``), ``pose``'s from each
``predictions.csv`` and the recorded joints, ``eval``'s from each recording's ``runs.json``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from app import atomic
from app.batch.jobs import Job, JobResult, eval_what

FIXED = ("recording", "path", "status", "seconds", "error", "host")
SKIPPED_BLOCKS = ("config",)  # metrics.json's settings: the same on every row


def is_timing(key: str) -> bool:
    """A measured duration (differs run to run), not a computed result."""
    return key.startswith(("rt_", "ms_")) or "latency" in key or key.endswith("_ms")


def key_metrics(job: Job) -> dict[str, Any]:
    """The command's key figures from its completed folder."""
    out: dict[str, Any] = {}
    metrics = job.out / "metrics.json"
    if metrics.is_file():
        try:
            data = json.loads(metrics.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        for k, v in data.items() if isinstance(data, dict) else ():
            if k in SKIPPED_BLOCKS:
                continue
            if isinstance(v, dict):
                for k2, v2 in v.items():
                    if _number(v2):
                        out[f"{k}.{k2}"] = v2
            elif _number(v):
                out[k] = v
    for table in ("tracking.csv", "pose.csv"):
        path = job.out / table
        if path.is_file():
            with open(path, newline="", encoding="utf-8") as f:
                for row in csv.DictReader(f):
                    name = (
                        "/".join(row.get(c, "") for c in ("method", "group", "value") if row.get(c)) or "all"
                    )
                    for col in ("IoU", "P", "MAE", "RMSE"):
                        if row.get(col):
                            out[f"{name}.{col}"] = float(row[col])
    return out


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def rows_of(results: Sequence[JobResult]) -> list[dict[str, Any]]:
    rows = []
    for r in results:
        row: dict[str, Any] = {
            "recording": r.stem,
            "path": r.recording,
            "status": r.status,
            "seconds": round(r.seconds, 3),
            "error": r.error,
            "host": r.host,
        }
        row.update(r.metrics)
        rows.append(row)
    return rows


def write_summary(
    out_root: Path, kind: str, results: Sequence[JobResult], extra: dict[str, Any]
) -> list[Path]:
    """``summary.csv`` and ``summary.json``, each written whole under a temporary name."""
    rows = rows_of(results)
    metric_cols = sorted({k for row in rows for k in row} - set(FIXED))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=[*FIXED, *metric_cols], lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: _cell(v) for k, v in row.items()})
    counts = {
        s: sum(r.status == s for r in results) for s in ("ok", "failed", "skipped", "interrupted", "not run")
    }
    doc = {"command": kind, **extra, "counts": counts, "recordings": rows}
    return [
        atomic.write_text(out_root / "summary.csv", buf.getvalue()),
        atomic.write_text(out_root / "summary.json", json.dumps(doc, indent=2, default=_json) + "\n"),
    ]


def _cell(v: Any) -> Any:
    return "" if isinstance(v, float) and math.isnan(v) else v


def _json(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


def previous_rows(out_root: Path) -> dict[str, dict[str, Any]]:
    """The rows of an earlier ``summary.json`` by recording stem (``--resume`` keeps a complete
    recording's seconds and host); {} when there is none or it does not read."""
    try:
        doc = json.loads((out_root / "summary.json").read_text(encoding="utf-8"))
        return {str(r["recording"]): r for r in doc.get("recordings", []) if isinstance(r, dict)}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def whole_set_tables(
    kind: str, jobs: Sequence[Job], results: Sequence[JobResult], out_root: Path
) -> list[Path]:
    """The tables ``eval`` writes, over the recordings that completed (none: nothing written)."""
    done = {r.stem for r in results if r.status in ("ok", "skipped")}
    complete = [j for j in jobs if j.stem in done]
    if not complete:
        return []
    if kind == "track":
        return _tracking_tables(_track_runs(complete), out_root)
    if kind == "pose":
        runs = [r for r in (_pose_run(j) for j in complete) if r is not None]
        return _pose_tables(runs, out_root) if runs else []
    what, _ = eval_what(complete[0].options)
    loaded = [_eval_runs(j, what) for j in complete]
    runs_all = [r for rs in loaded for r in rs]
    if not runs_all:
        return []
    return _tracking_tables(runs_all, out_root) if what == "tracking" else _pose_tables(runs_all, out_root)


def _track_runs(jobs: Sequence[Job]) -> list[Any]:
    from app.eval import tracking as ev
    from app.labels.io import recording_info
    from app.recording.reader import Recording

    runs = []
    for j in jobs:
        if j.recording.suffix.lower() != ".mcap" or not (j.out / "boxes.txt").is_file():
            continue
        with Recording.open(j.recording) as rec:
            try:
                gt = ev.ground_truth(j.recording, rec)
            except Exception:  # noqa: BLE001 - a recording without ground truth is left out of the table
                continue
            pred = ev.predictions_from_file(j.out / "boxes.txt", len(rec))
            info = recording_info(j.recording, rec)
            size = (info.width, info.height)  # GOT-10k's clip bound, as eval tracking's
            runs.append(ev.evaluate_run(j.recording.name, ev.scenario_of(rec), "ours", pred, gt, size))
    return runs


def _tracking_tables(runs: list[Any], out_root: Path) -> list[Path]:
    from app.eval import tracking as ev
    from app.eval.tables import csv_text

    if not runs:
        return []
    rows = ev.table_rows(runs)
    paths = [atomic.write_text(out_root / "tracking.csv", csv_text(rows, ev.TABLE_COLUMNS))]
    return paths + ev.plot_rows(rows, out_root)


def _pose_run(job: Job) -> Any:
    """A PoseRun from a recording's ``predictions.csv`` and its recorded joints (None without them)."""
    from app.constants import META_SCENARIO, ROLE_GT_JOINTS
    from app.eval.pose import GROUPS, PoseRun
    from app.eval.pose_features import gt_degrees
    from app.recording.reader import Recording

    pred_path, stages_path = job.out / "predictions.csv", job.out / "stages.csv"
    if job.recording.suffix.lower() != ".mcap" or not pred_path.is_file():
        return None
    with open(pred_path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader)
        names = tuple(header[2:])
        rows = [(int(r[0]), r[2:]) for r in reader]
    total_ms: dict[int, float] = {}
    if stages_path.is_file():
        with open(stages_path, newline="", encoding="utf-8") as f:
            for r in csv.DictReader(f):
                if r.get("total_ms"):
                    total_ms[int(r["frame"])] = float(r["total_ms"])
    preds, gts, rts = [], [], []
    with Recording.open(job.recording) as rec:
        if ROLE_GT_JOINTS not in rec.roles:
            return None
        for index, vals in rows:
            if any(v == "" for v in vals):
                continue
            gt = gt_degrees(rec.frame(index), names)
            if not np.all(np.isfinite(gt)):
                continue
            preds.append([float(v) for v in vals])
            gts.append(gt)
            rts.append(total_ms.get(index, math.nan) / 1000.0)
        attrs = {g: str(rec.metadata.get(META_SCENARIO, {}).get(g, "")) for g in GROUPS}
    n = len(names)
    return PoseRun(
        str(job.recording),
        attrs,
        np.asarray(preds, float).reshape(-1, n),
        np.asarray(gts, float).reshape(-1, n),
        np.asarray(rts),
    )


def _pose_tables(runs: list[Any], out_root: Path) -> list[Path]:
    from app.eval import pose as ev
    from app.eval.tables import csv_text

    rows = ev.table_rows(runs)
    return [atomic.write_text(out_root / "pose.csv", csv_text(rows, ev.TABLE_COLUMNS))]


def _eval_runs(job: Job, what: str) -> list[Any]:
    """The runs an ``eval`` of one recording saved in its ``runs.json``."""
    path = job.out / "runs.json"
    if not path.is_file():
        return []
    data = json.loads(path.read_text(encoding="utf-8"))
    if what == "tracking":
        from app.eval.tracking import Run as cls
    else:
        from app.eval.pose import PoseRun as cls  # type: ignore[assignment]
    return [cls(**{k: _from_plain(v) for k, v in d.items()}) for d in data]


def runs_json(runs: Sequence[Any]) -> str:
    """``eval``'s runs (dataclasses of numbers, strings and arrays) as JSON that :func:`_eval_runs` reads
    back to the same values: an array as ``{"array": [...], "shape": [...]}``, NaN as null."""
    return json.dumps([{k: _plain(v) for k, v in asdict(r).items()} for r in runs], allow_nan=False) + "\n"


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return {"array": [_plain(x) for x in v.astype(float).ravel().tolist()], "shape": list(v.shape)}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _from_plain(v: Any) -> Any:
    if isinstance(v, dict) and set(v) == {"array", "shape"}:
        values = [math.nan if x is None else x for x in v["array"]]
        return np.asarray(values, float).reshape(v["shape"])
    if isinstance(v, dict):
        return {k: _from_plain(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_from_plain(x) for x in v]
    return math.nan if v is None else v
