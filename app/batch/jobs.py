"""The recordings of a batch, one job each, and one job run in a worker.

A job is the single command (``handover-studio track REC --out D OPTIONS``, likewise ``pose`` and
``eval tracking|pose``) run in the worker's own process through :func:`app.cli.main`, so a recording's
folder holds exactly what the command alone writes there. The command writes into
``OUT/.STEM.partial-<pid>``; that folder is renamed to ``OUT/STEM`` once the command has succeeded, so an
``OUT/STEM`` folder is always complete and a ``.partial-`` one is always a run that did not finish. What
the command prints goes to ``OUT/logs/STEM.log``; a failure's one line is kept in the result.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipelines.common.errors import HandoverStudioError

KINDS = ("track", "pose", "eval")
EVAL_WHATS = ("tracking", "pose")
RECORDING_SUFFIXES = {
    "track": (".mcap", ".mp4", ".avi", ".mov", ".mkv"),
    "pose": (".mcap", ".mp4", ".avi", ".mov", ".mkv"),
    "eval": (".mcap",),
}
PARTIAL = ".partial-"
LOGS = "logs"


class BatchError(HandoverStudioError):
    """A batch that cannot start: no recordings, two with one name, a bad option."""


@dataclass(frozen=True)
class Job:
    kind: str  # track, pose or eval
    recording: Path
    out_root: Path
    options: tuple[str, ...] = ()

    @property
    def stem(self) -> str:
        return self.recording.stem

    @property
    def out(self) -> Path:
        """The recording's folder once it completed."""
        return self.out_root / self.stem

    def partial(self, tag: str) -> Path:
        return self.out_root / f".{self.stem}{PARTIAL}{tag}"

    @property
    def log(self) -> Path:
        return self.out_root / LOGS / f"{self.stem}.log"

    def argv(self, out: Path) -> list[str]:
        """The single command's arguments, writing into ``out``."""
        if self.kind == "eval":
            what, rest = eval_what(self.options)
            return ["eval", what, str(self.recording), "--out", str(out), *rest]
        return [self.kind, str(self.recording), "--out", str(out), *self.options]


@dataclass
class JobResult:
    stem: str
    recording: str
    status: str  # ok, failed, skipped (complete from an earlier run), interrupted
    seconds: float = 0.0
    error: str = ""
    host: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)


def eval_what(options: tuple[str, ...]) -> tuple[str, tuple[str, ...]]:
    """``batch eval``'s first option may name what to evaluate (``tracking`` or ``pose``; default tracking)."""
    if options and options[0] in EVAL_WHATS:
        return options[0], options[1:]
    return "tracking", options


def find_recordings(inputs: list[str], kind: str) -> list[Path]:
    """The recordings named or found in the folders named (recursively, sorted), each once; a folder
    with none, a missing path or two recordings with one file stem (their folders would collide) is
    refused with what to do."""
    suffixes = RECORDING_SUFFIXES[kind]
    found: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            inside = sorted(
                q
                for q in p.rglob("*")
                if q.suffix.lower() in suffixes and q.is_file() and PARTIAL not in q.name
            )
            if not inside:
                raise BatchError(f"{p}: folder holds no {' or '.join(suffixes)} recordings")
            found += inside
        elif p.is_file():
            found.append(p)
        else:
            raise BatchError(f"{p}: no such recording or folder")
    unique = list(dict.fromkeys(q.resolve() for q in found))
    stems: dict[str, Path] = {}
    for q in unique:
        if q.stem in stems:
            raise BatchError(
                f"{stems[q.stem]} and {q} have one name ({q.stem}): their output folders would be one; "
                "run them in two batches"
            )
        stems[q.stem] = q
    return unique


def run_job(job: Job) -> JobResult:
    """Run ``job``'s command here (a worker process) and move its folder into place on success."""
    import socket

    from app.cli import main

    tag = f"{socket.gethostname()}-{os.getpid()}{_ray_node()}"
    tmp = job.partial(tag)
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    job.log.parent.mkdir(parents=True, exist_ok=True)
    err = io.StringIO()
    start = time.perf_counter()
    with open(job.log, "w", encoding="utf-8") as log:
        tee = _Tee(log, err)
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(tee):
            try:
                rc = main(job.argv(tmp))
            except KeyboardInterrupt:
                rc = 130
            except SystemExit as e:  # argparse on a bad option after --
                rc = e.code if isinstance(e.code, int) else 2
    seconds = time.perf_counter() - start
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    if rc != 0:
        shutil.rmtree(tmp, ignore_errors=True)
        status = "interrupted" if rc == 130 else "failed"
        why = lines[-1] if lines else f"exit status {rc}"
        return JobResult(job.stem, str(job.recording), status, seconds, why, tag)
    if job.out.exists():  # --resume re-running a recording: the new folder replaces the old
        shutil.rmtree(job.out)
    os.replace(tmp, job.out)
    return JobResult(job.stem, str(job.recording), "ok", seconds, "", tag)


def _ray_node() -> str:
    """``-<node id>`` in a Ray task (two nodes may share a host name), else ''."""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return ""
    try:
        return "-" + str(ray.get_runtime_context().get_node_id())[:8]
    except Exception:  # noqa: BLE001 - the tag is only a label
        return ""


class _Tee(io.TextIOBase):
    """stderr into the log and into memory (the last line is a failure's one-line error)."""

    def __init__(self, *streams: Any) -> None:
        self.streams = streams

    def write(self, s: str) -> int:
        for st in self.streams:
            st.write(s)
        return len(s)

    def flush(self) -> None:
        for st in self.streams:
            st.flush()

    def isatty(self) -> bool:  # progress bars stay off in a worker
        return False


def partial_folders(out_root: Path) -> list[Path]:
    """Folders of runs that did not finish (a crash, Ctrl-C, a killed worker)."""
    if not out_root.is_dir():
        return []
    return sorted(
        p for p in out_root.iterdir() if p.is_dir() and p.name.startswith(".") and PARTIAL in p.name
    )


def remove_partials(out_root: Path) -> int:
    gone = partial_folders(out_root)
    for p in gone:
        shutil.rmtree(p, ignore_errors=True)
    return len(gone)
