"""The server checks every GUI value: a tab (here a websocket client speaking viser's protocol, as a
script in a browser could) sends hostile values to every kind of control of every panel; each is refused
with a notification, the control is set back, and nothing changes on the server. The limits are the
specs of :mod:`app.server.limits`, the same ones the controls were built from."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.server import limits as L
from app.server.errors import DashboardError
from app.server.playback import Playback
from app.server.workers import PipelineSpec
from pipelines.common.types import Frame
from tests.server_support import ViserTestClient, write_recording

N_FRAMES = 20


@dataclass(frozen=True)
class CountConfig:
    threshold: int = 200
    gain: float = 1.5
    name: str = "count"


class Counter:
    """A tiny real pipeline (counts bright pixels) so the panel has parameters of each kind."""

    def __init__(self, config: CountConfig = CountConfig()) -> None:
        self.config = config

    def reset(self, init_box_xywh: Any = None) -> None:
        pass

    def step(self, frame: Frame) -> Any:
        assert frame.color is not None
        n = int((frame.color[..., 0] > self.config.threshold).sum())
        return {"index": frame.index, "t_ns": frame.t_ns, "count": n * self.config.gain, "latency_ms": {}}


SPECS = {
    "count": PipelineSpec(
        name="count",
        title="Bright pixel count",
        runner="tests.test_server_limits:Counter",
        config="tests.test_server_limits:CountConfig",
    ),
    "missing": PipelineSpec(
        name="missing",
        title="Missing pipeline",
        runner="pipelines.does_not_exist:Runner",
        config="pipelines.does_not_exist:Config",
    ),
}


@pytest.fixture(scope="module")
def tab(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from app.server.main import Dashboard
    from app.server.state import ServerConfig

    root = tmp_path_factory.mktemp("limits") / "recordings"
    write_recording(root / "scene.mcap", frames=N_FRAMES, width=160, height=120)
    dash = Dashboard(
        ServerConfig(recordings_dir=root, port=0, initial_recording="scene.mcap"), pipelines=SPECS
    ).start()
    c = ViserTestClient(dash.port)
    try:

        def ready() -> Any:
            states = list(dash.app.client_states())
            if not states:
                return None
            cs = states[0]
            labels, scores = cs.extras.get("labels"), cs.extras.get("scores")
            ok = (
                cs.recording is not None
                and labels is not None
                and labels.view2d is not None
                and labels.view2d.plane is not None
                and scores is not None
                and scores.loads
                and "pipeline_count_params" in cs.handles
                and cs.shown_index >= 0
            )
            return cs if ok else None

        cs = c.wait_for(ready, timeout=60, what="the tab with its recording, panels and pipeline parameters")
        labels = cs.extras["labels"]
        labels.store.set_box(labels.rec, 1, 0, (20.0, 20.0, 40.0, 30.0))
        yield dash, c, cs
    finally:
        c.close()
        dash.stop()


def _snapshot(cs: Any) -> dict[str, Any]:
    """Everything a GUI value could change on the server."""
    from app.labels.scores import load_scores

    labels, scores = cs.extras["labels"], cs.extras["scores"]
    pb = cs.playback
    return {
        "recording": str(cs.recording.path),
        "roles": dict(cs.extras.get("roles_override", {})),
        "index": pb.index,
        "playing": pb.playing,
        "speed": pb.speed,
        "loop": pb.loop,
        "view": cs.view,
        "undistort": cs.undistort,
        "overlays": dict(cs.overlays),
        "pipelines_on": dict(cs.pipelines_on),
        "params": {k: dict(v) for k, v in cs.pipeline_params.items()},
        "track": labels.track_id,
        "keys": [
            (t.track_id, labels.store.keys(labels.rec, t.track_id)) for t in labels.store.tracks(labels.rec)
        ],
        "scores": load_scores(scores.store),
    }


def _server_handle(cs: Any, uuid: str) -> Any:
    return cs.client.gui._gui_input_handle_from_uuid[uuid]


def _uuid(c: ViserTestClient, label: str, type_name: str | None) -> str:
    if label.startswith("uuid:"):
        return label[5:]
    return c.find(label, type_name)


def _send(c: ViserTestClient, uuid: str, updates: dict[str, Any]) -> None:
    from viser import _messages

    c._send(_messages.GuiUpdateMessage(uuid, updates))


def _refused(c: ViserTestClient, cs: Any, uuid: str, updates: dict[str, Any]) -> str:
    """Send ``updates`` for control ``uuid``; wait for the refusal; return its message."""
    guard: L.GuiGuard = cs.extras["gui_guard"]
    n_refused = len(guard.refused)
    n_notes = len(c.of_type("NotificationShowMessage"))
    _send(c, uuid, updates)
    c.wait_for(lambda: len(guard.refused) > n_refused, what=f"a refusal of {updates!r}")
    c.wait_for(
        lambda: any(m["props"]["title"] == "Refused" for m in c.of_type("NotificationShowMessage")[n_notes:]),
        what="the refusal's notification",
    )
    return guard.refused[-1]


# (control label, viser message type, hostile values)
HOSTILE: list[tuple[str, str | None, list[Any]]] = [
    (
        "Copy forward frames",
        "GuiNumberMessage",
        [100_000, 0, -5, 2.5, math.nan, math.inf, "abc", None, True, [3]],
    ),
    ("Jump to time (s)", "GuiNumberMessage", [math.nan, math.inf, -math.inf, -1.0, 1e9, "1"]),
    ("Jump to frame", "GuiNumberMessage", [N_FRAMES, -1, 1.5, math.nan, 2**62]),
    ("Frame", "GuiSliderMessage", [10**9, -1, math.nan, "3"]),
    ("Speed ×", "GuiSliderMessage", [math.nan, 0.0, 99.0, "fast"]),
    ("Loop", "GuiCheckboxMessage", ["yes", 1, None]),
    ("View", "GuiDropdownMessage", ["4D", 3, None]),
    ("De-fisheye", "GuiCheckboxMessage", [0]),
    ("All overlays", "GuiCheckboxMessage", ["false"]),
    ("Recording", "GuiDropdownMessage", ["../../etc/passwd", "scene.mcap"]),
    ("Open path", "GuiTextMessage", ["x" * 1025, 42, ["scene.mcap"]]),
    ("color", "GuiDropdownMessage", ["/no/such/topic"]),
    ("Track", "GuiDropdownMessage", ["abc", "1; DROP TABLE keys", "2", 1]),
    ("Visible eighths", "GuiSliderMessage", [9, -1, 3.5, math.nan]),
    ("Tracker", "GuiDropdownMessage", ["evil"]),
    ("Direction", "GuiDropdownMessage", ["sideways"]),
    ("Frames", "GuiNumberMessage", [0, 10**9, math.nan]),
    ("Format", "GuiDropdownMessage", ["exe", ""]),
    ("Rater", "GuiTextMessage", ["r" * 101, 5]),
    ("Note", "GuiTextMessage", ["n" * 2001]),
    ("Trial pose", "GuiTextMessage", ["p" * 201, None]),
    ("Height score", "GuiDropdownMessage", ["2 very right", 1.0]),
    ("Span start", "GuiNumberMessage", [-1, N_FRAMES, 0.5]),
    ("Transport", "GuiButtonGroupMessage", ["+1000", ""]),
    ("History", "GuiButtonGroupMessage", ["Nuke"]),
    ("Edit", "GuiButtonGroupMessage", ["Explode"]),
    ("Download", "GuiButtonGroupMessage", ["passwords.txt"]),
    ("Delete this track", "GuiButtonMessage", [False, "yes"]),
    ("threshold", "GuiNumberMessage", [10**9, -1, math.nan, 2.5]),
    ("gain", "GuiNumberMessage", [math.nan, math.inf, 1e12, -0.5]),
    ("name", "GuiTextMessage", ["n" * 1025]),
]


@pytest.mark.parametrize(("label", "type_name", "values"), HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_values_are_refused_with_a_notification_and_no_change(
    tab: Any, label: str, type_name: str | None, values: list[Any], capfd: pytest.CaptureFixture[str]
) -> None:
    dash, c, cs = tab
    uuid = _uuid(c, label, type_name)
    handle = _server_handle(cs, uuid)
    for value in values:
        before = _snapshot(cs)
        value_before = handle.value
        with c._lock:
            c.gui[uuid]["value"] = value  # the tab shows what it sent
        msg = _refused(c, cs, uuid, {"value": value})
        assert msg.startswith(label + ":"), msg
        time.sleep(0.05)  # a callback that slipped through would have run by now
        assert handle.value == value_before, (label, value)
        assert _snapshot(cs) == before, (label, value)
        if not handle._impl.is_button:  # the tab is told the server's value again
            c.wait_for(lambda v=value_before: c.gui[uuid].get("value") == v, what="the control set back")
    assert "Traceback" not in capfd.readouterr().err
    assert not dash.app.errors, dash.app.errors


def test_a_tab_may_change_values_only_and_not_disabled_or_server_controls(tab: Any) -> None:
    dash, c, cs = tab
    n_copy = _uuid(c, "Copy forward frames", "GuiNumberMessage")
    handle = _server_handle(cs, n_copy)
    before = _snapshot(cs)
    msg = _refused(c, cs, n_copy, {"max": 100_000, "value": 100_000})
    assert "value only" in msg and "max" in msg
    assert handle.max == 1000 and handle.value == 1
    fmt = _uuid(c, "Format", "GuiDropdownMessage")
    _refused(c, cs, fmt, {"options": ["exe"]})
    assert tuple(_server_handle(cs, fmt).options) == L.EXPORT_FORMAT.options
    # the "Run" switch of a pipeline that is not available is disabled: a tab cannot turn it on
    run = cs.handles["pipeline_missing_on"]
    assert run.disabled
    assert _refused(c, cs, run._impl.uuid, {"value": True}) == "Run: disabled"
    # the progress bar is the server's
    bar = cs.extras["labels"].gui["progress"]
    assert "server only" in _refused(c, cs, bar._impl.uuid, {"value": 50.0})
    assert _snapshot(cs) == before


def test_every_control_of_every_panel_is_checked(tab: Any) -> None:
    dash, c, cs = tab
    guard: L.GuiGuard = cs.extras["gui_guard"]
    inputs = list(cs.client.gui._gui_input_handle_from_uuid.values())
    assert len(inputs) > 60
    unchecked = [getattr(h, "label", h) for h in inputs if not guard.watching(h)]
    assert unchecked == []


def test_good_values_still_work(tab: Any) -> None:
    """The same controls take their good values (the guard lets them through to viser and the panels)."""
    dash, c, cs = tab
    c.set_value("Jump to frame", 7, "GuiNumberMessage")
    c.wait_for(lambda: cs.playback.index == 7, what="the jump")
    c.set_value("Jump to time (s)", 0.1, "GuiNumberMessage")
    c.wait_for(lambda: cs.playback.index == 3, what="the jump in time")
    c.set_value("Speed ×", 2.0, "GuiSliderMessage")
    c.wait_for(lambda: cs.playback.speed == 2.0, what="the speed")
    c.set_value("Speed ×", 1.0, "GuiSliderMessage")
    c.set_value("threshold", 150, "GuiNumberMessage")
    c.wait_for(lambda: cs.pipeline_params["count"]["threshold"] == 150, what="the parameter")
    c.set_value("Frame", 0, "GuiSliderMessage")
    c.wait_for(lambda: cs.playback.index == 0, what="back to frame 0")


def test_copy_forward_is_bounded_by_its_limit_and_the_recording(tab: Any) -> None:
    """The reported case: 100000 sent for "Copy forward" (widget max 1000) wrote 100,001 keys past the end
    of a 60-frame recording. Refused now; and a valid count stops at the recording's last frame."""
    dash, c, cs = tab
    labels = cs.extras["labels"]
    c.set_value("Frame", 0, "GuiSliderMessage")
    c.wait_for(lambda: labels.frame == 0, what="frame 0")
    n_copy = _uuid(c, "Copy forward frames", "GuiNumberMessage")
    _refused(c, cs, n_copy, {"value": 100_000})
    c.click("History", "Copy fwd")  # copies the control's (unchanged) value: 1 frame
    c.wait_for(lambda: len(labels.store.keys(labels.rec, 1)) == 2, what="one frame copied")
    c.set_value("Copy forward frames", 1000, "GuiNumberMessage")
    c.wait_for(lambda: _server_handle(cs, n_copy).value == 1000, what="1000 accepted")
    c.click("History", "Copy fwd")
    c.wait_for(lambda: len(labels.store.keys(labels.rec, 1)) == N_FRAMES, what="copied to the last frame")
    time.sleep(0.2)
    keys = labels.store.keys(labels.rec, 1)
    assert [k.frame for k in keys] == list(range(N_FRAMES))
    # the API refuses out-of-range counts too, and says so at the last frame
    labels.copy_forward(100_000)
    assert [k.frame for k in labels.store.keys(labels.rec, 1)] == list(range(N_FRAMES))
    labels.store.undo(labels.rec)
    labels.store.undo(labels.rec)
    assert len(labels.store.keys(labels.rec, 1)) == 1
    assert not dash.app.errors, dash.app.errors


def test_a_non_finite_drag_is_refused(tab: Any) -> None:
    from types import SimpleNamespace

    dash, c, cs = tab
    labels = cs.extras["labels"]
    before = _snapshot(cs)
    for phase in ("start", "update", "end"):
        labels._draw_event(
            SimpleNamespace(phase=phase, start_position=(0.0, math.nan, 0.0), end_position=(1.0, 1.0, 0.0)),
            new_track=False,
        )
    assert _snapshot(cs) == before and labels.drag == {}


# --------------------------------------------------------------------------------------------------
# The specs themselves
# --------------------------------------------------------------------------------------------------


def test_number_spec() -> None:
    s = L.Number("n", 1, 10, 1, 1, integer=True)
    assert s.check(3) == 3 and isinstance(s.check(3.0), int)
    for bad in (0, 11, 2.5, math.nan, math.inf, "3", None, True, [1]):
        with pytest.raises(L.GuiValueError, match="^n: "):
            s.check(bad)
    t = L.Number("t", 0.0, None, 0.1, 0.0)
    assert t.check(1e6) == 1e6
    with pytest.raises(L.GuiValueError, match=r"outside 0\.\.2"):
        t.check(2.5, hi=2.0)


def test_choice_text_flag_button_specs() -> None:
    assert L.DIRECTION.check("backward") == "backward"
    with pytest.raises(L.GuiValueError, match="not one of its options"):
        L.DIRECTION.check("sideways")
    with pytest.raises(L.GuiValueError):
        L.Choice("x").check("a", options=("b",))
    assert L.NOTE.check("n" * 2000)
    with pytest.raises(L.GuiValueError, match="2001 characters, more than its 2000"):
        L.NOTE.check("n" * 2001)
    with pytest.raises(L.GuiValueError):
        L.LOOP.check(1)
    assert L.Button("b").check(True) is True
    with pytest.raises(L.GuiValueError):
        L.Button("b").check(1)


def test_pipeline_parameters_keep_sign_and_scale() -> None:
    n = L.pipeline_param("int", "mask_size", 32)
    assert isinstance(n, L.Number) and (n.min, n.max, n.integer) == (0, 3200, True)
    f = L.pipeline_param("float", "tolerance", 0.1)
    assert isinstance(f, L.Number) and (f.min, f.max) == (0.0, 100.0)
    neg = L.pipeline_param("int", "fail_on", -1)
    assert isinstance(neg, L.Number) and neg.min == -100 and neg.check(-1) == -1
    assert isinstance(L.pipeline_param("choice", "m", "a", ("a", "b")), L.Choice)
    assert isinstance(L.pipeline_param("text", "w", "x"), L.Text)


def test_the_widget_is_built_from_the_spec(tab: Any) -> None:
    dash, c, cs = tab
    n_copy = _server_handle(cs, _uuid(c, "Copy forward frames", "GuiNumberMessage"))
    assert (n_copy.min, n_copy.max, n_copy.step) == (
        L.COPY_FORWARD.min,
        L.COPY_FORWARD.max,
        L.COPY_FORWARD.step,
    )
    cover = cs.extras["labels"].gui["cover"]
    assert (cover.min, cover.max) == (L.COVER.min, L.COVER.max)
    assert tuple(cs.extras["labels"].gui["backend"].options) == L.PROPAGATOR.options
    # a top that depends on the recording is the recording's
    assert cs.handles["scrubber"].max == N_FRAMES - 1 and cs.handles["jump_frame"].max == N_FRAMES - 1


def test_playback_refuses_non_finite_time_and_speed() -> None:
    pb = Playback((np.arange(10) * 10**8).astype(np.int64))
    with pytest.raises(DashboardError):
        pb.seek_time(math.nan)
    with pytest.raises(DashboardError):
        pb.set_speed(math.inf)
    assert pb.index == 0 and pb.speed == 1.0


def test_the_guard_says_when_viser_changed_under_it(tab: Any) -> None:
    """Installing it needs viser's own GUI update handler; without it, it refuses to start (no silent bypass)."""
    dash, c, cs = tab
    with pytest.raises(RuntimeError, match="cannot be installed"):
        L.GuiGuard(cs.client, lambda t, b: None)  # the first guard already replaced the handler


def test_limits_module_declares_each_panel_limit_once() -> None:
    """The panels take their options from the specs (one declaration each)."""
    from app.server.panels import labels, playback, scores

    assert labels.PROPAGATORS is L.PROPAGATOR.options and labels.EXPORT_FORMATS is L.EXPORT_FORMAT.options
    assert scores.CHOICES is L.SCORE.options
    assert set(playback.STEP_OPTIONS) | set(playback.STEP_OPTIONS_PLAYING) == set(L.TRANSPORT.options)
    assert Path(L.__file__).name == "limits.py"
