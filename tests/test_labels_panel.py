"""The Labels panel inside a running dashboard: two tabs on one recording see each other's edits.

Drags are fed to the panel as viser's drag events (world points on the image plane, made with the
view's own pixel -> world mapping); what each tab receives is read back over its websocket.
"""

from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

pytest.importorskip("websockets")

from tests.server_support import ViserTestClient, write_recording  # noqa: E402


@pytest.fixture()
def dashboard(tmp_path: Path) -> Any:
    from app.server.main import Dashboard
    from app.server.state import ServerConfig

    write_recording(tmp_path / "scene.mcap", frames=20, width=320, height=240)
    d = Dashboard(ServerConfig(recordings_dir=tmp_path, port=0, initial_recording="scene.mcap")).start()
    yield d
    d.stop()


def _tab(d: Any, client: ViserTestClient, n: int) -> Any:
    def ready() -> Any:
        states = list(d.app.client_states())
        if len(states) < n:
            return None
        cs = sorted(states, key=lambda c: c.client_id)[n - 1]
        tab = cs.extras.get("labels")
        return tab if tab is not None and tab.view2d is not None and tab.view2d.plane is not None else None

    return client.wait_for(ready, what=f"tab {n} with its labels panel and image")


def _drag(tab: Any, p0: tuple[float, float], p1: tuple[float, float]) -> None:
    w0 = tab.view2d.frame_pixel_to_world(np.array([p0]))[0]
    w1 = tab.view2d.frame_pixel_to_world(np.array([p1]))[0]
    for phase, end in (("start", w0), ("update", (w0 + w1) / 2), ("end", w1)):
        tab._draw_event(
            SimpleNamespace(phase=phase, start_position=tuple(w0), end_position=tuple(end)), new_track=False
        )


def _green_edge(client: ViserTestClient, y: int, x0: int, x1: int) -> bool:
    """The keyframe-green box edge is in the latest frame this tab was sent, along row ``y``."""
    img = client.latest_image()
    if img is None:
        return False
    band = img[max(y - 2, 0) : y + 3, x0:x1].astype(int)
    green = (np.abs(band - np.array([40, 230, 90])).sum(axis=2) < 120).any(axis=0)
    return bool(green.mean() > 0.8)


def test_draw_edit_and_live_sync_between_tabs(dashboard: Any) -> None:
    a = ViserTestClient(dashboard.port)
    tab_a = _tab(dashboard, a, 1)
    b = ViserTestClient(dashboard.port)
    tab_b = _tab(dashboard, b, 2)
    try:
        _drag(tab_a, (40.0, 30.0), (120.5, 90.25))
        rec = tab_a.rec
        assert rec == "scene.mcap"
        assert tab_a.store.keys(rec, 1)[0].box_xywh == pytest.approx((40.0, 30.0, 80.5, 60.25), abs=1e-3)

        # tab B (same frame 0) is sent a frame with the box drawn, without doing anything
        b.wait_for(lambda: _green_edge(b, 30, 45, 115), what="tab B to show tab A's box")
        assert not _green_edge(b, 120, 45, 115)  # and only there
        # B resizes it with a corner handle; A sees B's edit in the store and on its screen
        w_br = tab_b.view2d.frame_pixel_to_world(np.array([[120.5, 90.25]]))[0]
        w_to = tab_b.view2d.frame_pixel_to_world(np.array([[150.0, 100.0]]))[0]
        handler = tab_b.handles["br"]._impl.drag_cb[0].callback
        import asyncio

        for phase, end in (("start", w_br), ("update", w_to), ("end", w_to)):
            asyncio.run(
                handler(SimpleNamespace(phase=phase, start_position=tuple(w_br), end_position=tuple(end)))
            )
        assert tab_a.store.keys(rec, 1)[0].box_xywh == pytest.approx((40.0, 30.0, 110.0, 70.0), abs=1e-3)
        a.wait_for(
            lambda: tab_a.shown and tab_a.shown[1] == tab_a.store.revision(rec), what="tab A refreshed"
        )
        a.wait_for(lambda: _green_edge(a, 100, 45, 145), what="tab A to show B's resized box")
        # keyframe, absent, cover, undo from tab B only undo B's own edits
        tab_b.toggle_absent()
        assert tab_a.label().absent
        tab_b.undo()
        tab_b.undo()
        assert tab_a.store.keys(rec, 1)[0].box_xywh == pytest.approx((40.0, 30.0, 80.5, 60.25), abs=1e-3)
        assert tab_b.store.undo(rec) is None  # B has nothing left; A's draw is A's to undo
        tab_a.undo()
        assert tab_a.store.keys(rec, 1) == []
        tab_a.redo()
        tab_a.set_cover(5)
        assert tab_b.label().cover == 5 and tab_b.label().occluded
        # export as a download
        name, data = tab_a.export_bytes("cvat")
        assert name == "scene.cvat.xml" and b'occluded="1"' in data
        name, data = tab_a.export_bytes("got10k")
        assert name.endswith(".zip") and data[:2] == b"PK"
        assert not dashboard.app.errors, dashboard.app.errors
    finally:
        a.close()
        b.close()


def test_propagation_from_the_panel(dashboard: Any) -> None:
    a = ViserTestClient(dashboard.port)
    tab = _tab(dashboard, a, 1)
    try:
        _drag(tab, (30.0, 95.0), (95.0, 145.0))
        tab.gui["backend"].value = "csrt"
        tab.gui["span"].value = 10
        tab.propagate()
        a.wait_for(
            lambda: not tab.busy.locked() and len(tab.store.keys(tab.rec, 1)) > 1,
            timeout=30,
            what="propagation",
        )
        keys = tab.store.keys(tab.rec, 1)
        assert [k.frame for k in keys] == list(range(0, 11)) and all(k.machine for k in keys[1:])
        tab.accept()
        assert not any(k.machine for k in tab.store.keys(tab.rec, 1))
        time.sleep(0.1)
        assert not dashboard.app.errors, dashboard.app.errors
    finally:
        a.close()


def test_scores_panel_saves_and_summarises(tmp_path: Path) -> None:
    from app.constants import META_SCENARIO
    from app.labels.scores import load_scores
    from app.recording.writer import RecordingWriter
    from app.server.main import Dashboard
    from app.server.state import ServerConfig

    path = write_recording(tmp_path / "trial.mcap", frames=5, width=160, height=120)
    # a copy with scenario metadata, as the generator writes it
    meta_path = tmp_path / "trial_meta.mcap"
    with RecordingWriter(meta_path) as w:
        from tests.server_support import frame_image

        for i in range(5):
            w.write_compressed_image(
                "/camera/color/image_raw/compressed", i * 33_000_000, frame_image(i, 160, 120)
            )
        w.add_metadata(META_SCENARIO, {"pose": "sides", "object": "basket", "height": "high", "depth": "far"})
    del path
    d = Dashboard(ServerConfig(recordings_dir=tmp_path, port=0, initial_recording="trial_meta.mcap")).start()
    c = ViserTestClient(d.port)
    try:
        tab = c.wait_for(
            lambda: next(
                (
                    cs.extras.get("scores")
                    for cs in d.app.client_states()
                    if cs.extras.get("scores") and cs.extras["scores"].rec and cs.extras["scores"].loads
                ),
                None,
            ),
            what="scores tab on the recording, its fields loaded",
        )
        assert tab.gui["attr_pose"].value == "sides" and tab.gui["attr_object"].value == "basket"
        loads = tab.loads
        c.set_value("Rater", "ana")  # loads ana's score of this trial (none yet) into the fields
        c.wait_for(lambda: tab.loads > loads and tab.gui["rater"].value == "ana", what="the rater's fields")
        c.set_value("Height score", "0.75 one minor deviation")
        c.set_value("Pose score", "0 wrong")
        c.wait_for(
            lambda: load_scores(tab.store) and load_scores(tab.store)[0].pose == 0.0, what="the score saved"
        )
        (s,) = load_scores(tab.store)
        assert (s.rater, s.height, s.depth, s.pose) == ("ana", 0.75, None, 0.0)
        assert s.attributes["object"] == "basket"
        c.wait_for(
            lambda: "| all | all | 1 | 75.0 | - | - | 0.0 | 37.5 |" in tab.gui["summary"].content,
            what="summary",
        )
        c.wait_for(lambda: tab.gui["plot"].visible, what="the plot")
    finally:
        c.close()
        d.stop()
