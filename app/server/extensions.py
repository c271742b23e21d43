"""The dashboard's extension points: panels and frame listeners, registered when their module is imported.

::

    from app.server.extensions import register_frame_listener, register_panel
    register_panel("Labels", build_labels_panel, icon=viser.Icon.TAG, order=40)
    # build_labels_panel(client, app_state, client_state) adds widgets; it runs inside its own tab.
    register_frame_listener(lambda cs, frame: ...)   # after each frame a tab shows

:mod:`app.server.main` builds every registered panel in each new tab, in ``order``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.server.state import FrameListener, PanelBuilder


@dataclass(frozen=True)
class PanelRegistration:
    title: str
    builder: PanelBuilder
    icon: Any = None
    order: float = 100.0


_PANELS: list[PanelRegistration] = []
_FRAME_LISTENERS: list[FrameListener] = []
_REG_LOCK = threading.Lock()


def register_panel(title: str, builder: PanelBuilder, *, icon: Any = None, order: float = 100.0) -> None:
    """Add a tab to every browser tab's control panel (built per client with ``(client, app, cs)``).

    Built-in tabs have orders 10 (Recording), 20 (View), 30 (Pipelines), 40 (Labels), 45 (Scores)
    and 90 (Help). Registering a title again replaces it.
    """
    with _REG_LOCK:
        _PANELS[:] = [p for p in _PANELS if p.title != title]
        _PANELS.append(PanelRegistration(title, builder, icon, order))


def register_frame_listener(fn: Callable[..., None]) -> None:
    """Call ``fn(client_state, frame)`` after each frame a tab shows."""
    with _REG_LOCK:
        if fn not in _FRAME_LISTENERS:
            _FRAME_LISTENERS.append(fn)


def registered_panels() -> list[PanelRegistration]:
    """The registered panels in their order."""
    with _REG_LOCK:
        return sorted(_PANELS, key=lambda p: p.order)


def frame_listeners() -> list[FrameListener]:
    with _REG_LOCK:
        return list(_FRAME_LISTENERS)
