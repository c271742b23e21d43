"""Recordings I/O: :class:`Recording` (index, ``frame(i)``, ``at(t_ns)``) and :class:`RecordingWriter`."""

from __future__ import annotations

from app.recording.errors import RecordingError
from app.recording.reader import Recording, TopicInfo
from app.recording.writer import RecordingWriter

__all__ = ["Recording", "RecordingError", "RecordingWriter", "TopicInfo"]
