"""The Labels panel: draw, edit, propagate and export ground-truth boxes in the 2D view.

- Shift-drag on the image draws a box on the current frame (a live rubber band while dragging; press
  N first and a plain drag draws a new track). Corner handles resize, the centre handle moves.
- Every edit is saved at once in the recordings folder's label database (one transaction each) and
  shows in every other tab on the same recording.
- Keyframes interpolate linearly; K keys the current frame, O toggles absent, the cover slider sets
  the visible eighths, copy forward, propagate with the fast tracker (or NanoTrack/CSRT) with a
  progress bar, accept machine-made boxes, undo/redo (Ctrl+Z / Ctrl+Shift+Z), export as a download.

This module builds the widgets and binds them to a :class:`~app.server.panels.label_tab.LabelTab`
(the tab's labelling state and edits); the boxes are drawn by :mod:`app.server.scene.labels`.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import viser

from app.labels.boxes import LabelError
from app.server import limits as L
from app.server.extensions import register_frame_listener, register_panel
from app.server.panels.label_tab import LabelTab
from app.server.scene.drawers import DrawContext, register_overlay
from app.server.scene.labels import LABELS_OVERLAY, draw_label_boxes
from app.server.state import AppState
from app.server.tabs import ClientState

log = logging.getLogger("handover_studio.labels")

PROPAGATORS = L.PROPAGATOR.options
EXPORT_FORMATS = L.EXPORT_FORMAT.options

SHORTCUTS = """
| key | action |
|---|---|
| Shift + drag | draw a box on this frame |
| N | new track (then drag to draw it) |
| K | make this frame a keyframe |
| O | absent (outside the view) on / off |
| Delete | delete this frame's key |
| D / F | previous / next frame |
| C / V | back / forward 10 frames |
| P | propagate over the span |
| A | accept machine-made boxes of this track |
| Ctrl+Z / Ctrl+Shift+Z | undo / redo |
"""


def build_labels_panel(client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
    tab = LabelTab(client, app, cs)
    cs.extras["labels"] = tab
    if tab.store.read_only:  # said once; each refused edit says so again
        cs.notify(
            "Labels",
            f"labels database {tab.store.db_path} is read-only ({tab.store.read_only_reason}): labels "
            "and scores can be viewed and exported, edits are refused",
            color="yellow",
            seconds=None,
        )
    subscribe_status = getattr(tab.store, "subscribe_status", None)  # a shared (PostgreSQL) database
    if subscribe_status is not None:

        def on_status(ok: bool, line: str) -> None:
            if cs.closed:
                unsubscribe()
                return
            cs.notify("Labels", line, color="green" if ok else "red", seconds=6.0 if ok else None)

        unsubscribe = subscribe_status(on_status)
    gui = client.gui
    guard = L.guard_of(cs)
    tab.gui["status"] = gui.add_markdown("_Open a recording to label it._")
    track = guard.watch(L.TRACK.add_dropdown(gui, ("1",)), L.TRACK)
    tab.gui["track"] = track

    @track.on_update
    def _(_: viser.GuiEvent) -> None:
        if not cs.updating_gui:
            picked = L.checked(cs, track)
            if picked is None:
                return
            try:
                tab.track_id = int(picked)
            except ValueError:
                cs.notify("Refused", f"Track: {picked!r} is not a track number", color="yellow")
                return
            tab.refresh(force=True)

    edit = guard.watch(L.EDIT.add_buttons(gui), L.EDIT)

    @edit.on_click
    def _(e: viser.GuiEvent) -> None:
        picked = L.checked(cs, edit)
        if picked is not None:
            {"New (N)": tab.new_track, "Key (K)": tab.keyframe, "Delete": tab.delete_key}[picked]()

    absent = guard.watch(L.ABSENT.add(gui), L.ABSENT)
    tab.gui["absent"] = absent

    @absent.on_update
    def _(_: viser.GuiEvent) -> None:
        if not cs.updating_gui:
            lab = tab.label()
            if bool(absent.value) != bool(lab is not None and lab.absent):
                tab.toggle_absent()

    cover = guard.watch(L.COVER.add_slider(gui), L.COVER)
    tab.gui["cover"] = cover

    @cover.on_update
    def _(_: viser.GuiEvent) -> None:
        if not cs.updating_gui:
            value = L.checked(cs, cover)
            if value is not None:
                tab.set_cover(value)

    n_copy = guard.watch(L.COPY_FORWARD.add(gui), L.COPY_FORWARD)
    tab.gui["copy_forward"] = n_copy
    history = guard.watch(L.HISTORY.add_buttons(gui), L.HISTORY)

    @history.on_click
    def _(_: viser.GuiEvent) -> None:
        v = L.checked(cs, history)
        if v == "Undo":
            tab.undo()
        elif v == "Redo":
            tab.redo()
        elif v == "Copy fwd":
            n = L.checked(cs, n_copy)
            if n is not None:
                tab.copy_forward(n)
        elif v == "Accept (A)":
            tab.accept()

    with gui.add_folder("Propagate", expand_by_default=True):
        tab.gui["backend"] = guard.watch(L.PROPAGATOR.add_dropdown(gui), L.PROPAGATOR)
        tab.gui["direction"] = guard.watch(L.DIRECTION.add_dropdown(gui), L.DIRECTION)
        tab.gui["span"] = guard.watch(L.SPAN.add(gui), L.SPAN)
        run = guard.watch(gui.add_button("Propagate (P)"), L.Button("Propagate (P)"))
        tab.gui["progress"] = guard.watch(
            gui.add_progress_bar(0.0, visible=False, animated=True), L.ServerOnly("Progress")
        )
        run.on_click(lambda _e: tab.propagate())

    with gui.add_folder("Export", expand_by_default=False):
        fmt = guard.watch(L.EXPORT_FORMAT.add_dropdown(gui), L.EXPORT_FORMAT)
        dl = guard.watch(gui.add_button("Download", icon=viser.Icon.DOWNLOAD), L.Button("Download"))

        @dl.on_click
        def _(_: viser.GuiEvent) -> None:
            picked = L.checked(cs, fmt)
            if picked is None:
                return
            try:
                name, data = tab.export_bytes(picked)
            except LabelError as e:
                cs.notify("Export", str(e), color="yellow")
                return
            client.send_file_download(name, data)

        delete_track = guard.watch(
            gui.add_button("Delete this track", color="red"), L.Button("Delete this track")
        )
        delete_track.on_click(lambda _e: tab.delete_track())

    with gui.add_folder("Shortcuts", expand_by_default=False):
        gui.add_markdown(SHORTCUTS)

    commands = [
        ("New box", "N", None, tab.new_track),
        ("Keyframe", "K", None, tab.keyframe),
        ("Absent on/off", "O", None, tab.toggle_absent),
        ("Delete key", "delete", None, tab.delete_key),
        ("Propagate", "P", None, tab.propagate),
        ("Accept machine boxes", "A", None, tab.accept),
        ("Undo", "Z", "cmd/ctrl", tab.undo),
        ("Redo", "Z", "cmd/ctrl+shift", tab.redo),
    ]
    for label, key, mod, fn in commands:
        try:
            cmd = gui.add_command(f"Labels: {label}", hotkey=key, modifier=mod)  # type: ignore[arg-type]
        except Exception as e:  # noqa: BLE001 - a hotkey taken by another panel: keep the rest
            log.warning("hotkey %s for %s not added: %s", key, label, e)
            continue
        _bind_command(cmd, fn)

    view2d = cs.extras.get("view2d")
    if view2d is not None:
        view2d.on_plane_created.append(tab.bind_plane)
        if view2d.plane is not None:
            tab.bind_plane(view2d.plane)


def _bind_command(cmd: Any, fn: Any) -> None:
    def trigger(_event: Any) -> None:
        fn()

    cmd.on_trigger(trigger)


def _on_frame(cs: ClientState, frame: Any) -> None:
    tab: LabelTab | None = cs.extras.get("labels")
    if tab is not None:
        tab.refresh(from_render=True)


def draw_labels(canvas: np.ndarray, ctx: DrawContext) -> None:
    """The ``labels`` overlay: this tab's boxes on the frame being drawn, and the rubber band."""
    tab: LabelTab | None = ctx.extras.get("labels")
    if tab is None:
        return
    boxes, rubber = tab.overlay_boxes(ctx.frame.index)
    draw_label_boxes(canvas, ctx, boxes, rubber)


register_overlay(LABELS_OVERLAY, draw_labels)
register_panel("Labels", build_labels_panel, icon=viser.Icon.TAG, order=40)
register_frame_listener(_on_frame)
