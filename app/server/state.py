"""Dashboard state shared by every tab: the server's config, the recordings folder, the result cache,
the tabs and the workers.

Layering (as in viser's own examples): the state modules hold plain state and know nothing about GUI
widgets: :mod:`app.server.playback` (a tab's clock), :mod:`app.server.library` (recordings shared by
the tabs), :mod:`app.server.cache` (pipeline results), :mod:`app.server.tabs` (a tab's choices) and
this module (what every tab shares). ``panels/`` build the widgets of one panel each and write into a
:class:`~app.server.tabs.ClientState`; ``scene/`` turns a frame plus pipeline results into what a
browser tab shows; ``main.py`` wires them.

Threading: viser runs plain callbacks in a thread pool, each tab has a player thread and each
pipeline a worker thread, so everything shared here takes a lock.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.server.cache import ResultCache
from app.server.library import RecordingLibrary
from app.server.tabs import ClientState
from pipelines.common.types import Frame

if TYPE_CHECKING:
    import viser

log = logging.getLogger("handover_studio.server")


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


# A panel builder adds one panel's widgets for one tab (registered with
# app.server.extensions.register_panel).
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
