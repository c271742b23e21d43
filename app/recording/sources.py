"""Frame sources the command line accepts: an MCAP recording or a plain video file (colour only).

``open_source(path)`` returns a :class:`~app.recording.reader.Recording` for MCAP files and a
:class:`VideoSource` for ``.mp4 / .avi / .mov / .mkv / .webm``; both have ``len()``, ``frame(i)``,
``metadata``, ``close()`` and work as context managers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


class VideoSource:
    """A video file as a sequence of colour-only frames (30 fps timeline when the file says nothing)."""

    def __init__(self, path: Path) -> None:
        import cv2

        from pipelines.common.errors import HandoverStudioError

        if not path.is_file():
            raise HandoverStudioError(f"{path}: video file not found")
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise HandoverStudioError(f"{path}: cannot open the video")
        self.path = path
        self.fps = float(cap.get(cv2.CAP_PROP_FPS) or 30.0) or 30.0
        self._frames: list[np.ndarray] = []
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            self._frames.append(np.ascontiguousarray(bgr[..., ::-1]))
        cap.release()
        if not self._frames:
            raise HandoverStudioError(f"{path}: no frames could be decoded")

    def __len__(self) -> int:
        return len(self._frames)

    def frame(self, i: int) -> Any:
        from pipelines.common.types import Frame

        return Frame(index=i, t_ns=int(round(i * 1e9 / self.fps)), color=self._frames[i])

    @property
    def metadata(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        self._frames = []

    def __enter__(self) -> VideoSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_source(path: Path, roles: dict[str, str] | None = None) -> Any:
    if path.suffix.lower() in VIDEO_SUFFIXES:
        return VideoSource(path)
    from app.recording.reader import Recording

    return Recording.open(path, roles=roles or None)
