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


class ImageSizeError(DecodeError):
    """An image whose header declares more pixels than the limit: refused before anything is allocated.

    ``what`` names the image (``"png image"``, ``"rgb8 image"``, ...); the reader wraps it in
    :class:`ImageTooLargeError`.
    """

    def __init__(self, what: str, width: int, height: int, limit: int) -> None:
        self.what, self.width, self.height, self.limit = what, int(width), int(height), int(limit)
        super().__init__(
            f"{what} declares {self.width}x{self.height} pixels ({_mp(self.width * self.height)}), over the "
            f"{_mp(self.limit)} limit; not decoded (--max-image-pixels or $HANDOVER_STUDIO_MAX_IMAGE_PIXELS "
            "sets the limit)"
        )


class ImageTooLargeError(RecordingError):
    """A message of a recording refused because its image declares more pixels than the limit.

    Besides ``path``, ``topic`` and ``problem`` it carries ``index`` (the message's position on its topic),
    ``width``, ``height`` and ``limit``.
    """

    def __init__(
        self,
        path: str | Path | None,
        problem: str,
        *,
        topic: str | None,
        index: int,
        width: int,
        height: int,
        limit: int,
    ) -> None:
        super().__init__(path, problem, topic=topic)
        self.index, self.width, self.height, self.limit = index, width, height, limit


def _mp(pixels: int) -> str:
    return f"{pixels / 1e6:.1f} MP" if pixels >= 100_000 else f"{pixels} pixels"
