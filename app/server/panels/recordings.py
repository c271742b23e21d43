"""The recordings panel: pick a recording of the folder, open a path under it, override stream roles.

Opening happens in :func:`open_recording` (also used by ``main`` for a tab's first recording and by
tests). Anything wrong with what the GUI asked for (a corrupt file, a path outside the folder, a
recording without images) becomes a notification in that tab; other tabs are not affected.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser

from app.constants import ROLES
from app.server import limits as L
from app.server.errors import DashboardError
from app.server.library import RecordingEntry
from app.server.playback import Playback
from app.server.state import AppState
from app.server.tabs import ClientState
from app.server.text import inert, inert_code, plain

log = logging.getLogger("handover_studio.server")

AUTO = "(auto)"
DROP = "(none)"  # the role is not used, even if a topic would be detected for it
NONE_PICKED = "—"

# Called after a tab switched recordings (main wires the scene and the pipelines to it).
OnOpened = Callable[[ClientState], None]
_on_opened: list[OnOpened] = []
_summary_cache: dict[tuple[str, float], str] = {}
_summary_lock = threading.Lock()


def on_recording_opened(fn: OnOpened) -> OnOpened:
    _on_opened.append(fn)
    return fn


def entry_summary(app: AppState, entry: RecordingEntry) -> str:
    """``name — 12.3 s · 640x480 · 7 streams`` (read from the recording's index, cached by mtime).

    A picker option, shown as text: the name goes through :func:`plain`."""
    key = (str(entry.path), entry.mtime)
    with _summary_lock:
        if key in _summary_cache:
            return _summary_cache[key]
    try:
        shared = app.library.acquire(entry.name)
        try:
            rec = shared.recording
            n_streams = sum(1 for t in rec.topics if getattr(t, "role", None))
            text = f"{plain(entry.name)} — {shared.duration_s:.1f} s · {shared.n_frames} frames · {n_streams} streams"
        finally:
            app.library.release(shared)
    except Exception as e:
        text = f"{plain(entry.name)} — unreadable ({type(e).__name__})"
    with _summary_lock:
        _summary_cache[key] = text
    return text


def streams_markdown(cs: ClientState) -> str:
    """The open recording: its name, each topic (name, role, schema, count, rate) and its metadata.

    Everything here comes from the file, so every string goes through :func:`inert` / :func:`inert_code`.
    """
    if cs.recording is None:
        return "_No recording open._"
    rec = cs.recording.recording
    size_mb = cs.recording.path.stat().st_size / 1e6 if cs.recording.path.exists() else 0.0
    lines = [
        f"**{inert(cs.recording.name)}** · {cs.recording.duration_s:.2f} s · {cs.recording.n_frames} frames · {size_mb:.1f} MB",
        "",
    ]
    for t in rec.topics:
        role = getattr(t, "role", None)
        role_s = (
            f"**{inert(role)}**" if role else ("_skipped_" if getattr(t, "skip_reason", None) else "**—**")
        )
        schema = getattr(t, "schema", "")
        schema_s = f" · {inert(schema, 120)}" if schema else ""
        count = getattr(t, "message_count", "")
        count_s = f"{count} msgs" if isinstance(count, int) else ""
        rate = getattr(t, "rate_hz", None)
        rate_s = f" · {rate:.0f} Hz" if isinstance(rate, int | float) and rate and rate == rate else ""
        lines.append(f"- {inert_code(t.name, 200)} {role_s}{schema_s} · {count_s}{rate_s}")
    meta = getattr(rec, "metadata", {}) or {}
    for name, attrs in list(meta.items())[:12]:
        if attrs:
            pairs = ", ".join(f"{inert(k, 200)}={inert(v, 200)}" for k, v in list(attrs.items())[:12])
            lines += ["", f"**{inert(name, 200)}**: {pairs}"]
    return "\n".join(lines)


def open_recording(
    app: AppState, cs: ClientState, name: str | Path, roles: dict[str, str] | None = None
) -> bool:
    """Open ``name`` (relative to the recordings folder) in this tab; ``False`` and a notification on error."""
    try:
        shared = app.library.acquire(name, roles)
    except DashboardError as e:
        cs.notify("Cannot open recording", str(e))
        app.errors.append(str(e))
        return False
    except Exception as e:
        cs.notify("Cannot open recording", f"{name}: {type(e).__name__}: {e}")
        app.errors.append(f"{name}: {e}")
        return False
    with cs.lock:
        old = cs.recording
        cs.recording = shared
        cs.playback = Playback(shared.timeline_ns)
        cs.shown_index = -1
        cs.extras["roles_override"] = dict(roles or {})
    app.library.release(old)
    problems = list(getattr(shared.recording, "problems", []) or [])
    if problems:
        cs.notify(
            "Recording opened with problems", f"{shared.name}: " + "; ".join(problems[:3]), color="yellow"
        )
    for fn in list(_on_opened):
        try:
            fn(cs)
        except Exception as e:
            app.report_error("Opening the recording", e, cs)
    _refresh_roles(cs)
    md = cs.handles.get("streams")
    if md is not None:
        md.content = streams_markdown(cs)
    show_in_picker(app, cs)
    cs.request_render()
    return True


def show_in_picker(app: AppState, cs: ClientState) -> None:
    """The picker shows the tab's open recording. One the list leaves out (opened by path from a cache
    folder) joins its options, marked as opened by path, so the picker never names another recording."""
    picker = cs.handles.get("picker")
    if picker is None or cs.recording is None:
        return
    path = cs.recording.path.resolve()
    label_of: dict[str, str] = cs.extras.setdefault("label_of", {})
    label = label_of.get(str(path))
    if label is None:
        try:
            name = str(path.relative_to(app.library.root))
        except ValueError:
            name = str(path)
        st = path.stat()
        label = f"{entry_summary(app, RecordingEntry(name, path, st.st_size, st.st_mtime))} (opened by path)"
        label_of[str(path)] = label
        cs.extras.setdefault("name_of", {})[label] = name
    with cs.gui_writes():
        if label not in picker.options:
            picker.options = (*(o for o in picker.options if o != NONE_PICKED), label)
        picker.value = label  # type: ignore[misc]


def topic_options(topics: list[str] | tuple[str, ...]) -> dict[str, str]:
    """Dropdown option -> topic: each topic name as :func:`plain` shows it (unique, in order)."""
    out: dict[str, str] = {}
    for t in topics:
        label = plain(t, 200)
        while label in out or label in (AUTO, DROP):
            label += " ·"
        out[label] = t
    return out


def _refresh_roles(cs: ClientState) -> None:
    dropdowns: dict[str, Any] = cs.handles.get("roles", {})
    if cs.recording is None:
        return
    rec = cs.recording.recording
    topic_of = topic_options([t.name for t in rec.topics])
    label_of = {t: lab for lab, t in topic_of.items()}
    cs.extras["topic_of"] = topic_of
    override = cs.extras.get("roles_override", {})
    with cs.gui_writes():
        for role, dd in dropdowns.items():
            dd.options = (AUTO, DROP, *topic_of)
            picked = override.get(role)
            dd.value = AUTO if picked is None else (DROP if picked == "" else label_of.get(picked, AUTO))
            detected = rec.roles.get(role)
            dd.hint = f"detected: {plain(detected, 200)}" if detected else "not detected"


def picker_hint(app: AppState, caches: list[tuple[str, int]]) -> str:
    """The folder, and the cache folders the list leaves out (their recordings open by path)."""
    hidden = [f"{plain(name, 200)}/ ({n} recordings)" for name, n in caches]
    if not hidden:
        return plain(app.library.root)
    return plain(f"{app.library.root}; not listed, caches (open by path): {', '.join(hidden)}", 1000)


def build_recordings_panel(client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
    gui = client.gui
    guard = L.guard_of(cs)
    entries, caches = app.library.scan()
    labels = [entry_summary(app, e) for e in entries]
    label_of = {str(e.path.resolve()): lab for e, lab in zip(entries, labels, strict=True)}
    name_of = {lab: e.name for e, lab in zip(entries, labels, strict=True)}
    cs.extras["label_of"] = label_of
    cs.extras["name_of"] = name_of
    options = tuple(labels) or (NONE_PICKED,)
    picker = guard.watch(L.RECORDING.add_dropdown(gui, options, hint=picker_hint(app, caches)), L.RECORDING)
    cs.handles["picker"] = picker

    @picker.on_update
    def _(event: viser.GuiEvent) -> None:
        if cs.updating_gui:
            return
        name = cs.extras.get("name_of", {}).get(picker.value)
        if name is not None:
            open_recording(app, cs, name)

    path_text = guard.watch(
        L.OPEN_PATH.add(gui, hint=plain(f"a file under {app.library.root}", 1000)), L.OPEN_PATH
    )
    cs.handles["open_path"] = path_text
    open_btn = guard.watch(gui.add_button("Open", icon=viser.Icon.FOLDER_OPEN), L.Button("Open"))
    cs.handles["open_button"] = open_btn

    @open_btn.on_click
    def _(event: viser.GuiEvent) -> None:
        path = L.checked(cs, path_text)
        if path is not None:
            open_recording(app, cs, path)

    refresh = guard.watch(
        gui.add_button("Rescan folder", icon=viser.Icon.REFRESH, color="gray"), L.Button("Rescan folder")
    )

    @refresh.on_click
    def _(event: viser.GuiEvent) -> None:
        ents, caches_now = app.library.scan()
        labs = [entry_summary(app, e) for e in ents]
        cs.extras["label_of"] = {str(e.path.resolve()): lab for e, lab in zip(ents, labs, strict=True)}
        cs.extras["name_of"] = {lab: e.name for e, lab in zip(ents, labs, strict=True)}
        with cs.gui_writes():
            picker.options = tuple(labs) or (NONE_PICKED,)
            picker.hint = picker_hint(app, caches_now)
        show_in_picker(app, cs)

    cs.handles["streams"] = gui.add_markdown(streams_markdown(cs))
    with gui.add_folder("Stream roles", expand_by_default=False):
        dropdowns = {}
        for role in ROLES:
            spec = dataclasses.replace(L.ROLE_TOPIC, label=role)
            dropdowns[role] = guard.watch(spec.add_dropdown(gui, (AUTO,)), spec)
        cs.handles["roles"] = dropdowns
        apply = guard.watch(gui.add_button("Apply roles", icon=viser.Icon.CHECK), L.Button("Apply roles"))
        cs.handles["apply_roles"] = apply

        @apply.on_click
        def _(event: viser.GuiEvent) -> None:
            if cs.recording is None:
                return
            topic_of: dict[str, str] = cs.extras.get("topic_of", {})
            roles: dict[str, str] = {}
            for r, dd in dropdowns.items():
                picked = L.checked(cs, dd)
                if picked is None:
                    return
                if picked == DROP:
                    roles[r] = ""
                elif picked != AUTO:
                    if picked not in topic_of:
                        cs.notify("Refused", f"{r}: {plain(picked, 80)} is not a topic of this recording")
                        return
                    roles[r] = topic_of[picked]
            open_recording(app, cs, cs.recording.path, roles)
