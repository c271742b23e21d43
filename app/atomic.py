"""Outputs that appear whole or not at all: write under a temporary name in the same folder, then rename.

``os.replace`` within one folder is atomic, so a reader sees the old file or the finished new one, never
a half-written one; a run that fails (an exception, Ctrl-C) removes its temporary files and leaves the
outputs as they were. :class:`Outputs` commits several files together at the end of a run.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

PARTIAL = ".partial"


def temporary_path(path: str | Path) -> Path:
    """The temporary name ``path`` is written under: hidden, beside it, unique to this process."""
    p = Path(path)
    return p.with_name(f".{p.name}.{os.getpid()}{PARTIAL}")


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write ``path`` through (for writers that take a path: cv2, torch, mcap);
    renamed to ``path`` when the block ends without an exception, removed when it raises."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(final)
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
    """``open(path, mode)`` through a temporary file renamed on success (``mode`` ``"w"`` or ``"wb"``)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes whole files: mode 'w' or 'wb', not {mode!r}")
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as f:
        yield f


def write_text(path: str | Path, text: str) -> Path:
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


class Outputs:
    """Several output files of one run, committed together.

    ``path(final)`` gives the temporary path to write ``final`` through; :meth:`commit` renames them all;
    leaving the ``with`` block through an exception (or without committing) removes them::

        with Outputs() as outs:
            with open(outs.path(out / "stages.csv"), "w") as f: ...
            outs.write_text(out / "boxes.txt", text)
            outs.commit()
    """

    def __init__(self) -> None:
        self._pending: dict[Path, Path] = {}

    def path(self, final: str | Path, *, beside: str | Path | None = None) -> Path:
        """The temporary path of ``final``. With ``beside`` (a file whose folder exists) the temporary is
        written next to it, so ``final``'s own folder is made by :meth:`commit` only."""
        p = Path(final)
        if beside is None:
            p.parent.mkdir(parents=True, exist_ok=True)
            tmp = temporary_path(p)
        else:
            tmp = temporary_path(Path(beside).with_name(f"{p.parent.name}.{p.name}"))
        return self._pending.setdefault(p, tmp)

    def write_text(self, final: str | Path, text: str) -> None:
        self.path(final).write_text(text, encoding="utf-8")

    def commit(self, *, last: str | Path | None = None) -> list[Path]:
        """Rename every temporary to its final name, in the order given, ``last`` after all the others."""
        done = []
        last = None if last is None else Path(last)
        for final, tmp in sorted(self._pending.items(), key=lambda item: item[0] == last):
            final.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp, final)
            del self._pending[final]
            done.append(final)
        return done

    def discard(self) -> None:
        for tmp in self._pending.values():
            tmp.unlink(missing_ok=True)
        self._pending.clear()

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()
