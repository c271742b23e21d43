"""One batch, start to end.

The recordings are found (folders expanded), each becomes a job; with ``resume`` a recording whose folder
is complete is skipped and the folders of runs that did not finish are removed first (they run again).
The engine runs the jobs; each result is shown as it arrives and a failure is recorded with its one line
while the batch goes on. ``summary.csv`` / ``summary.json`` are rewritten after every recording, so a
batch stopped by Ctrl-C or a crash still says what it finished; the whole-set tables come last.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.batch.engines import make_engine
from app.batch.jobs import BatchError, Job, JobResult, find_recordings, remove_partials
from app.batch.progress import Progress
from app.batch.summary import key_metrics, previous_rows, whole_set_tables, write_summary


@dataclass
class BatchReport:
    results: list[JobResult]
    seconds: float
    tables: list[Path] = field(default_factory=list)
    interrupted: bool = False

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.results)


def plan(kind: str, inputs: Sequence[str], out_root: Path, options: Sequence[str]) -> list[Job]:
    out_root = out_root.resolve()
    if out_root.exists() and not out_root.is_dir():
        raise BatchError(f"--out {out_root}: a file is there; the output is a folder")
    recordings = find_recordings(list(inputs), kind)
    return [Job(kind, rec, out_root, tuple(options)) for rec in recordings]


def run_batch(
    kind: str,
    inputs: Sequence[str],
    out_root: Path,
    options: Sequence[str] = (),
    *,
    engine: str = "local",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    progress_stream: Any = None,
) -> BatchReport:
    jobs = plan(kind, inputs, out_root, options)
    out_root = jobs[0].out_root
    out_root.mkdir(parents=True, exist_ok=True)
    eng = make_engine(engine, workers, address)
    results: dict[str, JobResult] = {}
    todo: list[Job] = []
    if resume:
        remove_partials(out_root)
        before = previous_rows(out_root)
        for j in jobs:
            if j.out.is_dir():
                row = before.get(j.stem, {})
                seconds = float(row.get("seconds", 0.0) or 0.0)
                r = JobResult(j.stem, str(j.recording), "skipped", seconds, host=str(row.get("host", "")))
                r.metrics = key_metrics(j)
                results[j.stem] = r
            else:
                todo.append(j)
    else:
        for j in jobs:
            if j.out.exists():
                raise BatchError(
                    f"{j.out} exists: pass --resume to keep complete recordings and run the rest, or choose "
                    "another --out"
                )
        todo = list(jobs)
    extra = {"engine": engine, "workers": eng.workers, "options": list(options)}
    progress = Progress(len(jobs), eng.workers, label=f"batch {kind}", stream=progress_stream)
    for r in results.values():
        progress.update(r)

    def ordered() -> list[JobResult]:
        return [results.get(j.stem) or JobResult(j.stem, str(j.recording), "not run") for j in jobs]

    def on_done(r: JobResult) -> None:
        if r.status == "ok":
            r.metrics = key_metrics(next(j for j in jobs if j.stem == r.stem))
        results[r.stem] = r
        left = sum(1 for j in todo if j.stem not in results)
        progress.update(r, running=min(eng.workers, left))
        write_summary(out_root, kind, ordered(), extra)

    start = time.perf_counter()
    interrupted = False
    try:
        if todo:
            progress.update(running=min(eng.workers, len(todo)))
            eng.run(todo, on_done)
    except KeyboardInterrupt:
        interrupted = True
        remove_partials(out_root)
        for j in todo:
            if j.stem not in results:
                results[j.stem] = JobResult(j.stem, str(j.recording), "interrupted")
    finally:
        progress.close()
    seconds = time.perf_counter() - start
    final = ordered()
    write_summary(out_root, kind, final, {**extra, "seconds": round(seconds, 3)})
    tables = [] if interrupted else whole_set_tables(kind, jobs, final, out_root)
    return BatchReport(final, seconds, tables, interrupted)
