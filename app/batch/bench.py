"""Serial against parallel batch runs on the same generated recordings, in one run.

Serial is the batch with one local worker (the recordings one after another in one process); each engine
then runs the same recordings with ``workers`` workers. Per engine: wall time, speed-up over serial, and the
overhead a task: ``(wall * workers - sum of the tasks' own seconds) / tasks``, the time a worker slot was
held beyond the command's run (process start, imports, Ray's scheduling). Every engine's result files are
compared byte for byte with the serial ones, timings excluded (``stages.csv``'s ``ms_`` / ``_ms`` columns,
``metrics.json``'s latency and ``rt_`` keys: measured, not computed).
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path
from typing import Any

from app.batch.engines import default_workers
from app.batch.run import run_batch
from app.batch.summary import is_timing

DEFAULT_OPTIONS = {"track": ["--init-box", "gt"], "pose": []}


def generate(scratch: Path, n: int, seconds: float) -> list[Path]:
    """``n`` generated approach recordings (seeds 0..n-1), made once and re-used."""
    from app.cli import main

    folder = scratch / f"recordings-{seconds:g}s"
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for seed in range(n):
        path = folder / f"approach_{seed:03d}.mcap"
        if not path.is_file():
            rc = main(["generate", "approach", "--scenario", "simple", "--seconds", f"{seconds:g}",
                       "--seed", str(seed), "--out", str(path)])  # fmt: skip
            if rc != 0:
                raise RuntimeError(f"generate approach --seed {seed} failed (exit {rc})")
        out.append(path)
    return out


def result_files(folder: Path) -> dict[str, bytes]:
    """A batch's per-recording files, timings taken out."""
    out: dict[str, bytes] = {}
    for p in sorted(folder.rglob("*")):
        if not p.is_file() or p.parent == folder or p.parent.name == "logs":
            continue
        rel = str(p.relative_to(folder))
        data = p.read_bytes()
        if p.name == "stages.csv":
            data = _without_timing_columns(data)
        elif p.name == "metrics.json":
            doc = json.loads(data)
            data = json.dumps({k: v for k, v in doc.items() if not is_timing(k)}, sort_keys=True).encode()
        out[rel] = data
    return out


def _without_timing_columns(data: bytes) -> bytes:
    rows = list(csv.reader(io.StringIO(data.decode())))
    if not rows:
        return data
    keep = [i for i, c in enumerate(rows[0]) if not is_timing(c)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for r in rows:
        w.writerow([r[i] for i in keep if i < len(r)])
    return buf.getvalue().encode()


def run(
    kind: str,
    *,
    n: int,
    seconds: float,
    workers: int | None,
    engines: list[str],
    scratch: Path,
    options: list[str],
) -> dict[str, Any]:
    workers = workers or default_workers()
    recordings = [str(p) for p in generate(scratch, n, seconds)]
    opts = options or DEFAULT_OPTIONS[kind]
    out: dict[str, Any] = {"kind": kind, "recordings": n, "seconds_each": seconds, "workers": workers,
                           "options": opts, "runs": {}}  # fmt: skip
    reference: dict[str, bytes] | None = None
    for name, engine, w in [("serial", "local", 1), *[(e, e, workers) for e in engines]]:
        folder = scratch / f"out-{name}"
        shutil.rmtree(folder, ignore_errors=True)
        report = run_batch(
            kind, recordings, folder, opts, engine=engine, workers=w, progress_stream=io.StringIO()
        )
        own = sum(r.seconds for r in report.results)
        files = result_files(folder)
        if reference is None:
            reference = files
        out["runs"][name] = {
            "engine": engine,
            "workers": w,
            "wall_s": report.seconds,
            "tasks_s": own,
            "overhead_per_task_s": (report.seconds * w - own) / n,
            "ok": report.count("ok"),
            "identical_to_serial": files == reference,
        }
    serial = out["runs"]["serial"]["wall_s"]
    for r in out["runs"].values():
        r["speedup"] = serial / r["wall_s"] if r["wall_s"] else float("nan")
    return out


def report(result: dict[str, Any]) -> str:
    lines = [
        f"bench-batch: {result['kind']} over {result['recordings']} generated recordings of "
        f"{result['seconds_each']:g} s ({' '.join(result['options']) or 'default options'}), "
        f"{result['workers']} workers",
        f"{'run':8s} {'workers':>7s} {'wall s':>8s} {'speed-up':>8s} {'overhead/task s':>15s} {'ok':>4s}  identical",
    ]
    for name, r in result["runs"].items():
        lines.append(
            f"{name:8s} {r['workers']:7d} {r['wall_s']:8.1f} {r['speedup']:7.2f}x {r['overhead_per_task_s']:15.2f} "
            f"{r['ok']:4d}  {'yes' if r['identical_to_serial'] else 'NO'}"
        )
    best = max((r["speedup"] for k, r in result["runs"].items() if k != "serial"), default=float("nan"))
    lines.append(f"target: >= 1.7x over serial on 2 cores for track; best {best:.2f}x")
    return "\n".join(lines)
