"""The playback panel: play/pause, step ±1/±10, scrubber, speed, jump to time, loop; and the hotkeys.

The actions (:func:`toggle_play`, :func:`step`, :func:`seek`, :func:`seek_time`) are plain
functions of a :class:`ClientState`, used by the buttons, the hotkeys, tests and other panels.
"""

from __future__ import annotations

from collections.abc import Callable

import viser

from app.server import limits as L
from app.server.playback import Playback
from app.server.state import AppState
from app.server.tabs import ClientState

STEP_OPTIONS = ("−10", "−1", "Play", "+1", "+10")
STEP_OPTIONS_PLAYING = ("−10", "−1", "Pause", "+1", "+10")
_DELTAS = {"−10": -10, "−1": -1, "+1": 1, "+10": 10}


def _on_clock(cs: ClientState, act: Callable[[Playback], object]) -> bool | None:
    """``act`` on the tab's clock under its lock; whether it plays afterwards, ``None`` without a recording."""
    with cs.lock:
        if cs.playback is None:
            return None
        act(cs.playback)
        return cs.playback.playing


def toggle_play(cs: ClientState) -> None:
    playing = _on_clock(cs, lambda pb: pb.toggle())
    if playing is not None:
        _sync_play_button(cs, playing)
        cs.request_render()


def step(cs: ClientState, delta: int) -> None:
    if _on_clock(cs, lambda pb: pb.step(delta)) is not None:
        _sync_play_button(cs, False)
        cs.request_render()


def seek(cs: ClientState, index: int) -> None:
    if _on_clock(cs, lambda pb: pb.seek(index)) is not None:
        cs.request_render()


def seek_time(cs: ClientState, t_s: float) -> None:
    if _on_clock(cs, lambda pb: pb.seek_time(t_s)) is not None:
        cs.request_render()


def _sync_play_button(cs: ClientState, playing: bool) -> None:
    group = cs.handles.get("transport")
    if group is not None:
        group.options = STEP_OPTIONS_PLAYING if playing else STEP_OPTIONS


def status_markdown(cs: ClientState) -> str:
    pb = cs.playback
    if pb is None or cs.recording is None:
        return "**No recording open.** Pick one in the *Recording* tab."
    state = "▶ playing" if pb.playing else "❚❚ paused"
    speed = f" · {pb.speed:g}×" if abs(pb.speed - 1.0) > 1e-9 else ""
    return (
        f"**Frame {cs.shown_index if cs.shown_index >= 0 else pb.index} / {pb.n_frames - 1}**"
        f" &nbsp;·&nbsp; **{_t_of(cs):.3f} s** / {pb.duration_s:.3f} s"
        f" &nbsp;·&nbsp; {state}{speed}"
    )


def _t_of(cs: ClientState) -> float:
    pb = cs.playback
    assert pb is not None
    i = cs.shown_index if 0 <= cs.shown_index < pb.n_frames else pb.index
    return (int(pb.timeline_ns[i]) - pb.start_ns) / 1e9


def _last_frame(cs: ClientState) -> int:
    pb = cs.playback
    return max(pb.n_frames - 1, 0) if pb is not None else 0


def _duration(cs: ClientState) -> float:
    pb = cs.playback
    return max(pb.duration_s, 0.0) if pb is not None else 0.0


def build_playback_panel(client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
    """Transport controls; the status line and scrubber are updated by the player on each frame."""
    gui = client.gui
    guard = L.guard_of(cs)
    cs.handles["status"] = gui.add_markdown(status_markdown(cs))
    transport = guard.watch(L.TRANSPORT.add_buttons(gui, STEP_OPTIONS), L.TRANSPORT)
    cs.handles["transport"] = transport

    @transport.on_click
    def _(event: viser.GuiEvent) -> None:
        value = event.target.value
        if value in ("Play", "Pause"):
            toggle_play(cs)
        elif value in _DELTAS:
            step(cs, _DELTAS[value])

    scrub = guard.watch(L.FRAME.add_slider(gui, max=1), L.FRAME, hi=lambda: _last_frame(cs))
    cs.handles["scrubber"] = scrub

    @scrub.on_update
    def _(event: viser.GuiEvent) -> None:
        if cs.updating_gui:
            return
        index = L.checked(cs, scrub)
        if index is not None:
            seek(cs, index)

    with gui.add_folder("Speed · jump · loop", expand_by_default=False):
        speed = guard.watch(
            L.SPEED.add_slider(gui, marks=((0.1, "0.1"), (1.0, "1"), (2.0, "2"), (5.0, "5"))), L.SPEED
        )
        cs.handles["speed"] = speed

        @speed.on_update
        def _(event: viser.GuiEvent) -> None:
            value = L.checked(cs, speed)
            if value is None:
                return
            _on_clock(cs, lambda pb: pb.set_speed(value))
            cs.request_render()

        jump = guard.watch(L.JUMP_TIME.add(gui), L.JUMP_TIME, hi=lambda: _duration(cs))
        cs.handles["jump_time"] = jump

        @jump.on_update
        def _(event: viser.GuiEvent) -> None:
            if cs.updating_gui:
                return
            t_s = L.checked(cs, jump)
            if t_s is not None:
                seek_time(cs, t_s)

        jump_frame = guard.watch(L.JUMP_FRAME.add(gui), L.JUMP_FRAME, hi=lambda: _last_frame(cs))
        cs.handles["jump_frame"] = jump_frame

        @jump_frame.on_update
        def _(event: viser.GuiEvent) -> None:
            if cs.updating_gui:
                return
            index = L.checked(cs, jump_frame)
            if index is not None:
                seek(cs, index)

        loop = guard.watch(L.LOOP.add(gui), L.LOOP)
        cs.handles["loop"] = loop

        @loop.on_update
        def _(event: viser.GuiEvent) -> None:
            with cs.lock:
                if cs.playback is not None:
                    cs.playback.loop = bool(loop.value)

    add_hotkeys(client, cs)


def add_hotkeys(client: viser.ClientHandle, cs: ClientState) -> None:
    """Keyboard: Space play/pause, D/F and ←/→ previous/next frame, C/V ±10 frames."""
    gui = client.gui
    bindings: list[tuple[str, str, str, int | None]] = [
        ("Play / pause", "Toggle playback", "space", None),
        ("Previous frame", "Step back one frame", "D", -1),
        ("Next frame", "Step forward one frame", "F", 1),
        ("Previous frame (arrow)", "Step back one frame", "arrowleft", -1),
        ("Next frame (arrow)", "Step forward one frame", "arrowright", 1),
        ("Back 10 frames", "Step back ten frames", "C", -10),
        ("Forward 10 frames", "Step forward ten frames", "V", 10),
    ]
    commands = {}
    for label, desc, key, delta in bindings:
        cmd = gui.add_command(label, description=desc, hotkey=key)  # type: ignore[arg-type]
        commands[label] = cmd
        cmd.on_trigger(_command_action(cs, delta))
    cs.handles["commands"] = commands


def _command_action(cs: ClientState, delta: int | None) -> Callable[[viser.CommandEvent], None]:
    def run(_event: viser.CommandEvent) -> None:
        if delta is None:
            toggle_play(cs)
        else:
            step(cs, delta)

    return run


def refresh_ranges(cs: ClientState) -> None:
    """After a recording is opened: scrubber range and jump limits."""
    pb = cs.playback
    with cs.gui_writes():
        scrub = cs.handles.get("scrubber")
        if scrub is not None and pb is not None:
            scrub.max = max(pb.n_frames - 1, 1)
            scrub.value = pb.index
            scrub.disabled = pb.n_frames <= 1
        jf = cs.handles.get("jump_frame")
        if jf is not None and pb is not None:
            jf.max = max(pb.n_frames - 1, 0)
        jt = cs.handles.get("jump_time")
        if jt is not None and pb is not None:
            jt.max = max(pb.duration_s, 0.0)
        loop = cs.handles.get("loop")
        if loop is not None and pb is not None:
            pb.loop = bool(loop.value)
        speed = cs.handles.get("speed")
        if speed is not None and pb is not None:
            pb.speed = float(speed.value)
    _sync_play_button(cs, bool(pb and pb.playing))


def update_status(cs: ClientState) -> None:
    """Called by the player for every frame shown (inside the frame's atomic block)."""
    with cs.gui_writes():
        st = cs.handles.get("status")
        if st is not None:
            st.content = status_markdown(cs)
        scrub = cs.handles.get("scrubber")
        if scrub is not None and cs.shown_index >= 0:
            scrub.value = cs.shown_index
