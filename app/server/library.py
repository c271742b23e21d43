"""Recordings: the folder the dashboard may open, and recordings shared by every tab that has them open.

Threading: viser runs plain callbacks in a thread pool, each tab has a player thread and each
pipeline a worker thread, so everything shared here takes a lock.
"""

from __future__ import annotations

import builtins
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from app.cache_dir import is_cache_dir
from app.lru import ByteLRU
from app.server.errors import DashboardError
from pipelines.common.errors import HandoverStudioError
from pipelines.common.types import Frame

log = logging.getLogger("handover_studio.server")

RECORDING_SUFFIXES: tuple[str, ...] = (".mcap", ".bag", ".db3")


class RecordingLike(Protocol):
    """What the dashboard needs from ``app.recording.Recording``."""

    path: Path
    topics: list[Any]
    roles: dict[str, str]
    metadata: dict[str, dict[str, str]]
    timeline_ns: np.ndarray
    timeline_topic: str | None
    duration_s: float

    def __len__(self) -> int: ...
    def frame(self, i: int) -> Frame: ...
    def encoded_image(self, topic: str, i: int) -> tuple[int, str, bytes] | None: ...
    def close(self) -> None: ...


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF marker, without decoding it."""
    i = 2
    n = len(data)
    while i + 9 < n:
        if data[i] != 0xFF:
            i += 1
            continue
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        seg = int.from_bytes(data[i + 2 : i + 4], "big")
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
            h = int.from_bytes(data[i + 5 : i + 7], "big")
            w = int.from_bytes(data[i + 7 : i + 9], "big")
            return (w, h) if w and h else None
        i += 2 + seg
    return None


@dataclass(frozen=True)
class RecordingKey:
    """Identifies an open recording together with its role overrides (results depend on both)."""

    path: str
    roles: tuple[tuple[str, str], ...] = ()

    @property
    def name(self) -> str:
        return Path(self.path).name


class SharedRecording:
    """One open recording, shared by every tab and pipeline worker that uses it.

    The MCAP reader is not thread-safe, so reads take a lock; decoded frames are kept in a small
    byte-bounded LRU, because the tab showing frame ``i`` and the workers computing it want the same
    decoded images at about the same time.
    """

    def __init__(self, key: RecordingKey, recording: RecordingLike, frame_cache_bytes: int) -> None:
        self.key = key
        self.recording = recording
        self.timeline_ns = np.asarray(recording.timeline_ns, dtype=np.int64)
        self.n_frames = len(recording)
        self.duration_s = float(recording.duration_s)
        self.frame_cache_bytes = int(frame_cache_bytes)
        # the newest frame stays whatever its size: the tab and the workers want the one just decoded
        self._frames = ByteLRU(self.frame_cache_bytes, min_entries=1)
        self._read_lock = threading.Lock()
        self.refcount = 0
        self.decode_ms: float = 0.0
        self._passthrough: bool | None = None
        self._jpeg_size: tuple[int, int] | None = None

    @property
    def path(self) -> Path:
        return Path(self.recording.path)

    @property
    def name(self) -> str:
        return self.path.name

    def frame(self, index: int) -> Frame:
        if not 0 <= index < self.n_frames:
            raise DashboardError(f"{self.path}: frame {index} out of range 0..{self.n_frames - 1}")
        fr = self._frames.get(index)
        if fr is not None:
            return fr
        with self._read_lock:
            t0 = time.perf_counter()
            fr = self.recording.frame(index)
            self.decode_ms = (time.perf_counter() - t0) * 1e3
        self._frames.put(index, fr)
        return fr

    def encoded_color(self, index: int) -> tuple[bytes, tuple[int, int]] | None:
        """The colour frame's JPEG exactly as recorded, and its (width, height), when it can be sent
        to the browser as is (a ``CompressedImage`` JPEG colour stream); else ``None``.

        Sending the recorded JPEG skips a decode and a re-encode per frame (about 15 ms at 640x480 on
        a loaded core), which is what lets bare playback keep up with 30 fps.
        """
        if self._passthrough is False:
            return None
        try:
            rec = self.recording
            topic = rec.roles.get("color")
            if self._passthrough is None:
                self._passthrough = topic is not None and rec.timeline_topic == topic
                if not self._passthrough:
                    return None
            assert topic is not None
            with self._read_lock:
                encoded = rec.encoded_image(topic, index)
            if encoded is None or "jpeg" not in encoded[1].lower() and "jpg" not in encoded[1].lower():
                self._passthrough = False
                return None
            data = encoded[2]
            size = self._jpeg_size or _jpeg_size(data)
            if size is None:
                return None
            self._jpeg_size = size
            return data, size
        except Exception:
            log.debug("JPEG passthrough unavailable for %s", self.path, exc_info=True)
            self._passthrough = False
            return None

    def close(self) -> None:
        with self._read_lock:
            self.recording.close()
        self._frames.clear()


def _open_recording(path: Path, roles: dict[str, str] | None, cache_bytes: int) -> RecordingLike:
    from app.recording import Recording  # lazy: the reader pulls in mcap and decoders

    return Recording.open(path, roles=roles or None, cache_bytes=cache_bytes)  # type: ignore[return-value]


@dataclass(frozen=True)
class RecordingEntry:
    """One row of the recording picker."""

    name: str  # path relative to the recordings folder
    path: Path
    size_bytes: int
    mtime: float


class RecordingLibrary:
    """The recordings folder: lists recordings, resolves GUI paths safely and shares open recordings."""

    def __init__(
        self,
        root: Path,
        *,
        frame_cache_bytes: int,
        recording_cache_bytes: int,
        opener: Callable[[Path, dict[str, str] | None, int], RecordingLike] = _open_recording,
    ) -> None:
        self.root = Path(root).expanduser().resolve()
        self.frame_cache_bytes = frame_cache_bytes
        self.recording_cache_bytes = recording_cache_bytes
        self._opener = opener
        self._open: dict[RecordingKey, SharedRecording] = {}
        self._lock = threading.Lock()
        self._summaries: dict[tuple[str, float], str] = {}

    def list(self) -> builtins.list[RecordingEntry]:
        """Recordings under the folder (recursively), in name order, leaving out cache folders (those
        holding a ``CACHEDIR.TAG``, as the bench's generated recordings do): they open by path."""
        return self.scan()[0]

    def scan(self) -> tuple[builtins.list[RecordingEntry], builtins.list[tuple[str, int]]]:
        """One walk of the folder: :meth:`list`'s recordings, and the cache folders it leaves out as
        ``(path relative to the folder, recordings in it)``."""
        if not self.root.is_dir():
            return [], []
        out: list[RecordingEntry] = []
        caches: list[tuple[str, int]] = []
        for d, dirs, files in os.walk(self.root):
            here = Path(d)
            if here != self.root and is_cache_dir(here):
                n = sum(1 for p in here.rglob("*") if p.suffix.lower() in RECORDING_SUFFIXES)
                caches.append((str(here.relative_to(self.root)), n))
                dirs[:] = []
                continue
            for f in files:
                p = here / f
                if p.suffix.lower() in RECORDING_SUFFIXES and p.is_file():
                    st = p.stat()
                    out.append(RecordingEntry(str(p.relative_to(self.root)), p, st.st_size, st.st_mtime))
        out.sort(key=lambda e: e.path)
        caches.sort()
        return out, caches

    def resolve(self, name: str | Path) -> Path:
        """A GUI-typed path (relative to the folder, or absolute) -> a path inside the folder.

        Raises :class:`DashboardError` for paths outside the folder (``..``, absolute paths elsewhere,
        symlinks leading out) and for files that do not exist.
        """
        text = str(name).strip()
        if not text:
            raise DashboardError("no recording path given")
        p = Path(text).expanduser()
        if not p.is_absolute():
            p = self.root / p
        resolved = p.resolve()
        if not resolved.exists() and not resolved.suffix:  # "sample_approach" for sample_approach.mcap
            found = [resolved.with_suffix(x) for x in RECORDING_SUFFIXES if resolved.with_suffix(x).is_file()]
            if len(found) == 1:
                resolved = found[0].resolve()  # a link found by its stem is followed too
        if resolved != self.root and self.root not in resolved.parents:
            raise DashboardError(f"{text}: refused, outside the recordings folder {self.root}")
        if not resolved.exists():
            raise DashboardError(f"{text}: no such recording in {self.root}")
        if resolved.is_dir() and not any(resolved.glob("*.db3")) and not any(resolved.glob("*.mcap")):
            raise DashboardError(f"{text}: is a folder, not a recording")
        return resolved

    def acquire(self, name: str | Path, roles: dict[str, str] | None = None) -> SharedRecording:
        """Open (or share) a recording; pair every call with :meth:`release`."""
        path = self.resolve(name)
        key = RecordingKey(str(path), tuple(sorted((roles or {}).items())))
        with self._lock:
            shared = self._open.get(key)
            if shared is None:
                try:
                    rec = self._opener(path, roles, self.recording_cache_bytes)
                except HandoverStudioError:
                    raise
                except Exception as e:  # a corrupt file can fail anywhere inside the MCAP library
                    raise DashboardError(f"{path}: cannot open recording: {type(e).__name__}: {e}") from e
                if len(rec) == 0:
                    rec.close()
                    raise DashboardError(
                        f"{path}: no colour image stream found (topics: "
                        f"{', '.join(getattr(t, 'name', '?') for t in rec.topics) or 'none'}); "
                        "pick the image topic under 'Stream roles' if it was not detected"
                    )
                shared = SharedRecording(key, rec, self.frame_cache_bytes)
                self._open[key] = shared
            shared.refcount += 1
            return shared

    def release(self, shared: SharedRecording | None) -> None:
        if shared is None:
            return
        with self._lock:
            shared.refcount -= 1
            if shared.refcount <= 0 and self._open.get(shared.key) is shared:
                del self._open[shared.key]
                shared.close()

    def open_recordings(self) -> builtins.list[SharedRecording]:
        with self._lock:
            return list(self._open.values())

    def close_all(self) -> None:
        with self._lock:
            items = list(self._open.values())
            self._open.clear()
        for s in items:
            s.close()
