"""A batch's progress on stderr: recordings done, failed and running, and the time left.

On a terminal one line redrawn in place; otherwise (a log, CI) one line a finished recording. The ETA is
the mean time a finished recording took, times those left, over the workers.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from app.batch.jobs import JobResult


def eta_text(seconds: float | None) -> str:
    if seconds is None:
        return "--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    def __init__(
        self, total: int, workers: int, *, label: str = "batch", stream: TextIO | None = None
    ) -> None:
        self.total = total
        self.workers = max(1, workers)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done = self.failed = self.skipped = 0
        self.running = 0
        self.start = time.monotonic()
        self._times: list[float] = []

    @property
    def finished(self) -> int:
        return self.done + self.failed + self.skipped

    def eta(self) -> float | None:
        left = self.total - self.finished
        if left <= 0:
            return 0.0
        if not self._times:
            return None
        return sum(self._times) / len(self._times) * left / self.workers

    def line(self) -> str:
        skipped = f", {self.skipped} complete already" if self.skipped else ""
        return (
            f"{self.label}: {self.finished}/{self.total} ({self.done} done, {self.failed} failed{skipped}), "
            f"{self.running} running, {eta_text(time.monotonic() - self.start)} elapsed, ETA {eta_text(self.eta())}"
        )

    def update(self, result: JobResult | None = None, running: int | None = None) -> None:
        if result is not None:
            if result.status == "ok":
                self.done += 1
                self._times.append(result.seconds)
            elif result.status == "skipped":
                self.skipped += 1
            else:
                self.failed += 1
        if running is not None:
            self.running = running
        if self.tty:
            self.stream.write("\r\x1b[2K" + self.line())
        elif result is not None:
            what = result.status if not result.error else f"{result.status}: {result.error}"
            self.stream.write(f"{self.line()} | {result.stem} {what}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
