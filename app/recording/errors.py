"""The one error the recordings layer raises on purpose: it names the file, the topic and the problem."""

from __future__ import annotations

from pathlib import Path

from pipelines.common.errors import HandoverStudioError


class RecordingError(HandoverStudioError):
    """A recording (or one message in it) cannot be read.

    ``path`` is the file, ``topic`` the topic (``None`` for whole-file problems) and ``problem`` a short
    sentence saying what is wrong. ``str(error)`` joins the three into one line.
    """

    def __init__(self, path: str | Path | None, problem: str, *, topic: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.topic = topic
        self.problem = problem
        where = str(self.path) if self.path is not None else "<recording>"
        if topic:
            where += f" [topic {topic}]"
        super().__init__(f"{where}: {problem}")


class DecodeError(ValueError):
    """Raised by a decoder for a message it cannot turn into data; the reader wraps it in RecordingError."""
