"""The Scores panel: score a trial the way Experiment 2 of the occlusion paper does, and see the summary.

Height, depth, object and pose each get 1 (right), 0.25 less per minor deviation, or 0 (wrong); a
note; the rater's name; the trial's attributes (pose type, object, height, depth), prefilled from the
recording's scenario metadata and editable. Saved on every change. The summary (Table II and the
Fig. 5 breakdowns) shows as a table and a plot, and downloads as CSV / PNG.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from typing import Any

import cv2
import numpy as np
import viser

from app.labels.boxes import LabelError
from app.labels.scores import (
    ATTRIBUTES,
    GROUPS,
    WHOLE,
    TrialScore,
    load_scores,
    plot_summary,
    save_score,
    scores_csv,
    summarize,
    summary_csv,
    summary_rows,
    trial_attributes_from_metadata,
)
from app.server import limits as L
from app.server.extensions import register_frame_listener, register_panel
from app.server.panels.label_tab import recording_key, store_for
from app.server.state import AppState
from app.server.tabs import ClientState
from app.server.text import inert

log = logging.getLogger("handover_studio.scores")

CHOICES = L.SCORE.options
_VALUE = {c: (None if c == "not scored" else float(c.split()[0])) for c in CHOICES}


def choice_for(value: float | None) -> str:
    for c, v in _VALUE.items():
        if v == value:
            return c
    return CHOICES[0]


def summary_markdown(scores: list[TrialScore]) -> str:
    """Table II and the breakdowns as a markdown table (success rates in %)."""
    if not scores:
        return "_No scores yet._"
    head = (
        "| group | value | n | height | depth | object | pose | average |\n|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in summary_rows(summarize(scores)):
        vals = " | ".join("-" if r[a] != r[a] else f"{r[a]:.1f}" for a in (*ATTRIBUTES, "average"))
        lines.append(f"| {inert(r['group'], 60)} | {inert(r['value'], 120)} | {r['n']} | {vals} |")
    return "\n".join(lines)


class ScoresTab:
    def __init__(self, client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
        self.client = client
        self.app = app
        self.cs = cs
        self.store = store_for(app, cs)
        self.gui: dict[str, Any] = {}
        self.rec: str | None = None
        self.loading = False
        self.loads = 0  # how many times the fields were (re)loaded: tests wait on it
        self._lock = threading.RLock()  # GUI callbacks run in a thread pool: one load/save at a time

    def metadata(self) -> dict[str, dict[str, str]]:
        shared = self.cs.recording
        rec = getattr(shared, "recording", None)
        return dict(getattr(rec, "metadata", {}) or {})

    def last_frame(self) -> int:
        shared = self.cs.recording
        return max(shared.n_frames - 1, 0) if shared is not None else 0

    def span(self) -> tuple[int, int] | None:
        """The scored frames (``None``, and a notification, when a span value is out of range)."""
        if self.gui["whole"].value:
            return 0, WHOLE
        start, end = L.checked(self.cs, self.gui["start"]), L.checked(self.cs, self.gui["end"])
        return None if start is None or end is None else (start, end)

    def on_recording(self) -> None:
        """A new recording in this tab: prefill the attributes and load an existing score."""
        rec = recording_key(self.app, self.cs)
        if rec == self.rec:
            return
        self.rec = rec
        self.load()

    def load(self) -> None:
        with self._lock:
            try:
                self._load()
            except LabelError as e:  # the database could not be read: say so, keep the fields
                self.cs.notify("Scores", str(e), color="yellow")
            self.loads += 1

    def _load(self) -> None:
        rec = self.rec
        span = self.span()
        if rec is None or span is None:
            return
        start, end = span
        rater = str(self.gui["rater"].value)
        existing = [
            s
            for s in load_scores(self.store, rec)
            if s.rater == rater and (s.span_start, s.span_end) == (start, end)
        ]
        attrs = trial_attributes_from_metadata(self.metadata())
        self.loading = True
        try:
            with self.cs.gui_writes():
                s = existing[0] if existing else None
                for a in ATTRIBUTES:
                    self.gui[f"score_{a}"].value = choice_for(s.score(a) if s else None)
                self.gui["note"].value = s.note if s else ""
                for g in GROUPS:
                    value = (s.attributes.get(g) if s else "") or attrs.get(g, "")
                    self.gui[f"attr_{g}"].value = value
        finally:
            self.loading = False
        self.gui["trial"].content = f"Trial **{inert(rec)}**" + (
            "" if end == WHOLE else f" frames {start}..{end}"
        )

    def save(self) -> None:
        with self._lock:
            self._save()

    def _save(self) -> None:
        if self.loading or self.cs.updating_gui:
            return
        rec = self.rec
        if rec is None:
            self.cs.notify("Scores", "open a recording first", color="yellow")
            return
        span = self.span()
        if span is None:
            return
        start, end = span
        values = [_VALUE[str(self.gui[f"score_{a}"].value)] for a in ATTRIBUTES]
        if all(v is None for v in values) and not str(self.gui["note"].value).strip():
            return  # nothing scored yet: no row (it would count as a trial in the summary)
        try:
            save_score(
                self.store,
                TrialScore(
                    rec,
                    str(self.gui["rater"].value),
                    start,
                    end,
                    height=values[0],
                    depth=values[1],
                    object=values[2],
                    pose=values[3],
                    note=str(self.gui["note"].value),
                    attributes={g: str(self.gui[f"attr_{g}"].value) for g in GROUPS},
                ),
            )
        except LabelError as e:
            self.cs.notify("Scores", str(e), color="yellow")
            return
        self.refresh_summary()

    def refresh_summary(self) -> None:
        try:
            scores = load_scores(self.store)
        except LabelError as e:
            self.cs.notify("Scores", str(e), color="yellow")
            return
        self.gui["summary"].content = summary_markdown(scores)
        if scores:
            png = plot_summary(summarize(scores))
            img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
            if img is not None:
                self.gui["plot"].image = img[:, :, ::-1]
                self.gui["plot"].visible = True


def build_scores_panel(client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
    tab = ScoresTab(client, app, cs)
    cs.extras["scores"] = tab
    gui = client.gui
    guard = L.guard_of(cs)
    tab.gui["trial"] = gui.add_markdown("_Open a recording to score it._")
    tab.gui["rater"] = guard.watch(L.RATER.add(gui, tab.store.author.split("@")[0]), L.RATER)
    tab.gui["whole"] = guard.watch(L.WHOLE.add(gui), L.WHOLE)
    tab.gui["start"] = guard.watch(L.SPAN_START.add(gui, visible=False), L.SPAN_START, hi=tab.last_frame)
    tab.gui["end"] = guard.watch(L.SPAN_END.add(gui, visible=False), L.SPAN_END, hi=tab.last_frame)
    here = guard.watch(L.SPAN_FROM.add_buttons(gui, visible=False), L.SPAN_FROM)
    tab.gui["here"] = here

    @tab.gui["whole"].on_update
    def _(_: viser.GuiEvent) -> None:
        whole = bool(tab.gui["whole"].value)
        for k in ("start", "end", "here"):
            tab.gui[k].visible = not whole
        tab.load()

    @here.on_click
    def _(_: viser.GuiEvent) -> None:
        frame = max(cs.shown_index, 0)
        tab.gui["start" if here.value.startswith("start") else "end"].value = frame
        tab.load()

    for k in ("rater", "start", "end"):
        tab.gui[k].on_update(lambda _e: tab.load())

    with gui.add_folder("Scores", expand_by_default=True):
        for a in ATTRIBUTES:
            score = dataclasses.replace(L.SCORE, label=f"{a.capitalize()} score")
            h = guard.watch(score.add_dropdown(gui), score)
            tab.gui[f"score_{a}"] = h
            h.on_update(lambda _e: tab.save())
        note = guard.watch(L.NOTE.add(gui), L.NOTE)
        tab.gui["note"] = note
        note.on_update(lambda _e: tab.save())
    with gui.add_folder("Trial attributes", expand_by_default=False):
        for g in GROUPS:
            attr = dataclasses.replace(L.TRIAL_ATTRIBUTE, label=f"Trial {g}")
            t = guard.watch(attr.add(gui), attr)
            tab.gui[f"attr_{g}"] = t
            t.on_update(lambda _e: tab.save())
    with gui.add_folder("Summary (Table II, Fig. 5)", expand_by_default=True):
        tab.gui["summary"] = gui.add_markdown("_No scores yet._")
        tab.gui["plot"] = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="success rates", visible=False)
        downloads = guard.watch(L.SCORE_DOWNLOAD.add_buttons(gui), L.SCORE_DOWNLOAD)

        @downloads.on_click
        def _(_: viser.GuiEvent) -> None:
            picked = L.checked(cs, downloads)
            if picked is None:
                return
            try:
                scores = load_scores(tab.store)
            except LabelError as e:
                cs.notify("Scores: download", str(e), color="yellow")
                return
            if picked == "scores.csv":
                client.send_file_download("scores.csv", scores_csv(scores).encode())
            elif picked == "summary.csv":
                client.send_file_download("scores_summary.csv", summary_csv(summarize(scores)).encode())
            else:
                client.send_file_download("scores_fig5.png", plot_summary(summarize(scores)))

    tab.refresh_summary()


def _on_frame(cs: ClientState, frame: Any) -> None:
    tab: ScoresTab | None = cs.extras.get("scores")
    if tab is not None:
        tab.on_recording()


register_panel("Scores", build_scores_panel, icon=viser.Icon.CHECKLIST, order=45)
register_frame_listener(_on_frame)
