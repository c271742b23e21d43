"""Dashboard state: per-tab playback, shared recordings and a shared, bounded result cache.

Layering (as in viser's own examples): this module holds plain state and knows nothing about GUI
widgets; ``panels/`` build the widgets of one panel each and write into a :class:`ClientState`;
``scene/`` turns a frame plus pipeline results into what a browser tab shows; ``main.py`` wires them.

Threading: viser runs plain callbacks in a thread pool, each tab has a player thread and each
pipeline a worker thread, so everything shared here takes a lock.
"""

from __future__ import annotations

import builtins
import dataclasses
import logging
import math
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from app.cache_dir import is_cache_dir
from app.server.text import plain
from pipelines.common.errors import HandoverStudioError
from pipelines.common.types import Frame

if TYPE_CHECKING:
    import viser

log = logging.getLogger("handover_studio.server")

RECORDING_SUFFIXES: tuple[str, ...] = (".mcap", ".bag", ".db3")


class DashboardError(HandoverStudioError):
    """A request from the GUI that cannot be served (a path outside the folder, a recording without images)."""


@dataclass(frozen=True)
class ServerConfig:
    """How ``handover-studio serve`` runs.

    ``recordings_dir`` is the only folder the GUI may open recordings from. ``host`` defaults to the
    loopback interface: exposing the dashboard on a network is an explicit choice, and needs a token.
    """

    recordings_dir: Path = Path("recordings")
    host: str = "127.0.0.1"
    port: int = 8080
    initial_recording: str | None = None  # file name (or path) under recordings_dir opened for new tabs
    result_cache_bytes: int = 192 << 20  # all pipelines' per-frame results together
    frame_cache_bytes: int = 48 << 20  # decoded frames shared by the tabs and workers
    recording_cache_bytes: int = 64 << 20  # the reader's own chunk cache, per open recording
    jpeg_quality: int = 80
    max_fps: float = 60.0  # upper bound of a tab's render rate
    models_dir: Path | None = None
    overlays_on: bool = True  # the "All overlays" switch of new tabs
    verbose: bool = False
    # Access (see app.server.access): off loopback a token is generated when none is given.
    token: str | None = None  # needed by every page and websocket (?token=, then a cookie)
    allowed_origins: tuple[str, ...] = ()  # websocket origins admitted besides the server's own


# --------------------------------------------------------------------------------------------------
# Playback clock (pure; one per browser tab)
# --------------------------------------------------------------------------------------------------

SPEED_MIN = 0.1
SPEED_MAX = 5.0


@dataclass
class Playback:
    """Where a tab is on a recording's timeline, and how it moves when playing.

    The shown frame follows a clock: while playing, the shown time is
    ``anchor_t_ns + (now - anchor_wall_s) * speed``, and the frame is the latest one at or before that
    time. A tab that renders slowly therefore skips frames rather than falling behind (frames are
    dropped, not queued). ``timeline_ns`` is the recording's colour timeline (sorted int64 ns).
    """

    timeline_ns: np.ndarray
    index: int = 0
    playing: bool = False
    speed: float = 1.0
    loop: bool = True
    anchor_wall_s: float = 0.0
    anchor_t_ns: int = 0

    def __post_init__(self) -> None:
        self.timeline_ns = np.asarray(self.timeline_ns, dtype=np.int64)
        self.index = self.clamp(self.index)

    @property
    def n_frames(self) -> int:
        return int(len(self.timeline_ns))

    @property
    def start_ns(self) -> int:
        return int(self.timeline_ns[0]) if self.n_frames else 0

    @property
    def end_ns(self) -> int:
        return int(self.timeline_ns[-1]) if self.n_frames else 0

    @property
    def t_ns(self) -> int:
        """Log time of the shown frame."""
        return int(self.timeline_ns[self.index]) if self.n_frames else 0

    @property
    def t_s(self) -> float:
        """Seconds from the first frame to the shown frame."""
        return (self.t_ns - self.start_ns) / 1e9

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def clamp(self, index: int) -> int:
        return int(min(max(int(index), 0), max(self.n_frames - 1, 0)))

    def index_at(self, t_ns: int) -> int:
        """The latest frame at or before ``t_ns`` (the first frame if ``t_ns`` is before it)."""
        i = int(np.searchsorted(self.timeline_ns, t_ns, side="right")) - 1
        return self.clamp(i)

    def _reanchor(self, now_s: float) -> None:
        self.anchor_wall_s = now_s
        self.anchor_t_ns = self.t_ns

    def play(self, now_s: float | None = None) -> None:
        now_s = time.monotonic() if now_s is None else now_s
        if self.index >= self.n_frames - 1 and self.loop:
            self.index = 0
        self.playing = True
        self._reanchor(now_s)

    def pause(self) -> None:
        self.playing = False

    def toggle(self, now_s: float | None = None) -> None:
        if self.playing:
            self.pause()
        else:
            self.play(now_s)

    def set_speed(self, speed: float, now_s: float | None = None) -> None:
        if not math.isfinite(speed):
            raise DashboardError(f"playback speed {speed!r} is not a finite number")
        self.speed = float(min(max(speed, SPEED_MIN), SPEED_MAX))
        self._reanchor(time.monotonic() if now_s is None else now_s)

    def seek(self, index: int, now_s: float | None = None) -> int:
        self.index = self.clamp(index)
        self._reanchor(time.monotonic() if now_s is None else now_s)
        return self.index

    def step(self, delta: int, now_s: float | None = None) -> int:
        """Move ``delta`` frames (pauses playback, like every video tool's frame step)."""
        self.pause()
        target = self.index + int(delta)
        if self.loop and self.n_frames and (target < 0 or target >= self.n_frames):
            target %= self.n_frames
        return self.seek(target, now_s)

    def seek_time(self, t_s: float, now_s: float | None = None) -> int:
        """Jump to ``t_s`` seconds after the first frame (the latest frame at or before it)."""
        if not math.isfinite(t_s):
            raise DashboardError(f"time {t_s!r} s is not a finite number")
        return self.seek(self.index_at(self.start_ns + int(round(t_s * 1e9))), now_s)

    def tick(self, now_s: float | None = None) -> int:
        """Advance the clock to ``now_s``; returns the frame to show."""
        if not self.playing or self.n_frames == 0:
            return self.index
        now_s = time.monotonic() if now_s is None else now_s
        t = self.anchor_t_ns + int((now_s - self.anchor_wall_s) * self.speed * 1e9)
        if t > self.end_ns:
            if self.loop and self.n_frames > 1:
                period = self.end_ns - self.start_ns + self._frame_period_ns()
                t = self.start_ns + (t - self.start_ns) % max(period, 1)
                self.index = self.index_at(t)
                self.anchor_wall_s = now_s
                self.anchor_t_ns = t
                return self.index
            self.index = self.n_frames - 1
            self.playing = False
            return self.index
        self.index = self.index_at(t)
        return self.index

    def next_due_s(self, now_s: float | None = None) -> float:
        """Seconds until the next frame is due while playing (for the player thread's sleep)."""
        now_s = time.monotonic() if now_s is None else now_s
        if not self.playing or self.index + 1 >= self.n_frames:
            return 1.0 / 30.0
        t_next = int(self.timeline_ns[self.index + 1])
        wall_next = self.anchor_wall_s + (t_next - self.anchor_t_ns) / 1e9 / self.speed
        return max(wall_next - now_s, 0.0)

    def _frame_period_ns(self) -> int:
        if self.n_frames < 2:
            return 0
        return int(np.median(np.diff(self.timeline_ns)))


# --------------------------------------------------------------------------------------------------
# Shared, bounded result cache
# --------------------------------------------------------------------------------------------------


def estimate_nbytes(obj: Any, _depth: int = 0) -> int:
    """A rough size of a pipeline result: its arrays' bytes plus a small constant per object."""
    if _depth > 4 or obj is None:
        return 16
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes) + 96
    if isinstance(obj, bytes | bytearray | str):
        return len(obj) + 48
    if isinstance(obj, dict):
        return 64 + sum(estimate_nbytes(v, _depth + 1) for v in obj.values())
    if isinstance(obj, list | tuple):
        return 56 + sum(estimate_nbytes(v, _depth + 1) for v in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return 64 + sum(estimate_nbytes(getattr(obj, f.name), _depth + 1) for f in dataclasses.fields(obj))
    return 32


class ResultCache:
    """Thread-safe LRU of per-frame pipeline results, bounded by an estimate of their bytes.

    Keys are ``(recording_key, pipeline_key, frame_index)``; every tab reads the same cache, so a
    frame computed for one tab shows at once in another, and scrubbing back shows results without
    recomputing them.
    """

    def __init__(self, max_bytes: int, max_entries: int = 20_000) -> None:
        self.max_bytes = int(max_bytes)
        self.max_entries = int(max_entries)
        self._items: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0
        self.evictions = 0

    def get(self, key: Hashable) -> Any | None:
        with self._lock:
            item = self._items.get(key)
            if item is None:
                self.misses += 1
                return None
            self._items.move_to_end(key)
            self.hits += 1
            return item[0]

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._items

    def put(self, key: Hashable, value: Any, nbytes: int | None = None) -> None:
        size = estimate_nbytes(value) if nbytes is None else int(nbytes)
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._bytes -= old[1]
            self._items[key] = (value, size)
            self._bytes += size
            while self._items and (self._bytes > self.max_bytes or len(self._items) > self.max_entries):
                _, (_, s) = self._items.popitem(last=False)
                self._bytes -= s
                self.evictions += 1

    def discard(self, key: Hashable) -> None:
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._bytes -= old[1]

    def discard_where(self, predicate: Callable[[Hashable], bool]) -> int:
        with self._lock:
            keys = [k for k in self._items if predicate(k)]
            for k in keys:
                self._bytes -= self._items.pop(k)[1]
            return len(keys)

    @property
    def nbytes(self) -> int:
        with self._lock:
            return self._bytes

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


# --------------------------------------------------------------------------------------------------
# Recordings: the folder, and recordings shared by every tab that has them open
# --------------------------------------------------------------------------------------------------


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


def _frame_nbytes(frame: Frame) -> int:
    n = 512
    for arr in (frame.color, frame.depth_m):
        if arr is not None:
            n += int(arr.nbytes)
    return n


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
        self._frames: OrderedDict[int, Frame] = OrderedDict()
        self._frames_bytes = 0
        self._read_lock = threading.Lock()
        self._cache_lock = threading.Lock()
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
        with self._cache_lock:
            fr = self._frames.get(index)
            if fr is not None:
                self._frames.move_to_end(index)
                return fr
        with self._read_lock:
            t0 = time.perf_counter()
            fr = self.recording.frame(index)
            self.decode_ms = (time.perf_counter() - t0) * 1e3
        size = _frame_nbytes(fr)
        with self._cache_lock:
            if index not in self._frames:
                self._frames[index] = fr
                self._frames_bytes += size
            while self._frames and self._frames_bytes > self.frame_cache_bytes and len(self._frames) > 1:
                _, old = self._frames.popitem(last=False)
                self._frames_bytes -= _frame_nbytes(old)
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
        with self._cache_lock:
            self._frames.clear()
            self._frames_bytes = 0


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
                resolved = found[0]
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


# --------------------------------------------------------------------------------------------------
# Per-tab state and the app-wide state
# --------------------------------------------------------------------------------------------------

VIEW_2D = "2D image"
VIEW_3D = "3D scene"
VIEWS: tuple[str, ...] = (VIEW_2D, VIEW_3D)


@dataclass
class ClientState:
    """Everything one browser tab has chosen: its recording, position, view and pipeline settings.

    ``handles`` holds GUI handles by name for the panels that need to reach each other (and for
    tests); ``extras`` is free space for panels added by other slices (labels, scores).
    """

    client_id: int
    client: viser.ClientHandle
    recording: SharedRecording | None = None
    playback: Playback | None = None
    view: str = VIEW_2D
    undistort: bool = False
    overlays: dict[str, bool] = field(default_factory=dict)
    pipelines_on: dict[str, bool] = field(default_factory=dict)
    pipeline_params: dict[str, dict[str, Any]] = field(default_factory=dict)
    handles: dict[str, Any] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)
    lock: threading.RLock = field(default_factory=threading.RLock)
    dirty: threading.Event = field(default_factory=threading.Event)
    closed: bool = False
    shown_index: int = -1  # the frame last sent to the browser
    rendered_frames: int = 0
    last_render_ms: dict[str, float] = field(default_factory=dict)
    _gui_guard: threading.local = field(default_factory=threading.local)

    def request_render(self) -> None:
        """Ask the player thread to redraw the current frame (after a seek, a toggle, a new result)."""
        self.dirty.set()

    @property
    def updating_gui(self) -> bool:
        """True while the server itself writes GUI values (callbacks then ignore the echo)."""
        return bool(getattr(self._gui_guard, "active", False))

    def gui_writes(self) -> _GuiWriteGuard:
        return _GuiWriteGuard(self._gui_guard)

    def notify(self, title: str, body: str, *, color: str = "red", seconds: float | None = 8.0) -> None:
        """A notification in this tab (and a log line): the way GUI-side errors are reported.

        Title and body are shown as text; :func:`app.server.text.plain` keeps each one line and bounded."""
        title, body = plain(title, 120), plain(body, 600)
        (log.warning if color in ("red", "orange", "yellow") else log.info)("%s: %s", title, body)
        try:
            self.client.add_notification(title, body, color=color, auto_close_seconds=seconds)  # type: ignore[call-overload]
        except Exception:  # the tab may have gone away in the meantime
            log.debug("notification to a closed client dropped", exc_info=True)


class _GuiWriteGuard:
    def __init__(self, local: threading.local) -> None:
        self._local = local
        self._prev = False

    def __enter__(self) -> None:
        self._prev = bool(getattr(self._local, "active", False))
        self._local.active = True

    def __exit__(self, *exc: object) -> None:
        self._local.active = self._prev


# A panel builder adds one panel's widgets for one tab. Other slices (labels, scores) append theirs
# to AppState.panel_builders (see main.register_panel).
PanelBuilder = Callable[["viser.ClientHandle", "AppState", ClientState], None]
# A frame listener is told each time a tab shows a new frame (after the image is sent): panels that
# show per-frame data (labels) update from it.
FrameListener = Callable[[ClientState, Frame], None]


@dataclass
class AppState:
    """State shared by every tab: config, the recordings folder, the result cache, the workers."""

    config: ServerConfig
    library: RecordingLibrary
    cache: ResultCache
    server: viser.ViserServer | None = None
    clients: dict[int, ClientState] = field(default_factory=dict)
    panel_builders: list[tuple[str, PanelBuilder]] = field(default_factory=list)
    frame_listeners: list[FrameListener] = field(default_factory=list)
    workers: Any = None  # app.server.workers.WorkerPool, set by main
    lock: threading.RLock = field(default_factory=threading.RLock)
    started_s: float = field(default_factory=time.monotonic)
    errors: list[str] = field(default_factory=list)  # every reported error, newest last (tests read it)
    _last_reported: dict[tuple[Any, ...], float] = field(default_factory=dict)

    def client_states(self) -> Iterator[ClientState]:
        with self.lock:
            items = list(self.clients.values())
        yield from items

    def report_error(self, where: str, error: BaseException, cs: ClientState | None = None) -> None:
        """A non-fatal error: a log line, a notification in ``cs`` (or every tab), kept in ``errors``."""
        msg = str(error) or type(error).__name__
        self.errors.append(f"{where}: {msg}")
        del self.errors[:-200]
        # the same error again within 10 s (a listener failing on every frame): a log line only
        now = time.monotonic()
        key = (where, msg, cs.client_id if cs is not None else None)
        if now - self._last_reported.get(key, -1e9) < 10.0:
            log.debug("%s: %s (repeated)", where, msg)
            return
        self._last_reported[key] = now
        targets = [cs] if cs is not None else list(self.client_states())
        if not targets:
            log.warning("%s: %s", where, msg)
        for t in targets:
            t.notify(where, msg)
