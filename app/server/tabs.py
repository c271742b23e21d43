"""Per-tab state: what one browser tab has chosen (recording, position, view, pipeline settings)."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from app.server.library import SharedRecording
from app.server.playback import Playback
from app.server.text import plain

if TYPE_CHECKING:
    import viser

log = logging.getLogger("handover_studio.server")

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
