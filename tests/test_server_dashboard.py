"""Dashboard, server side: a real server on port 0, a websocket client that speaks viser's protocol,
driving the GUI like a browser does and asserting on what the server sent."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from app.cache_dir import CACHEDIR_TAG, is_cache_dir, mark_cache_dir
from app.server.cache import ResultCache
from app.server.errors import DashboardError
from app.server.library import RecordingLibrary
from app.server.main import Dashboard
from app.server.playback import Playback
from app.server.state import ServerConfig
from app.server.workers import PipelineSpec
from pipelines.common.types import Frame
from tests.server_support import ViserTestClient, gt_box, write_recording

# --------------------------------------------------------------------------------------------------
# A small real pipeline for the worker tests (no model weights): finds the bright disc of the
# synthetic frames by thresholding, and fails on purpose on one frame.
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DiscConfig:
    threshold: int = 200
    fail_on: int = -1


@dataclass(frozen=True)
class DiscResult:
    index: int
    t_ns: int
    box_xywh: np.ndarray | None
    box_cov: np.ndarray | None
    sources: dict
    latency_ms: dict
    approach_state: str = ""


class DiscTracker:
    def __init__(self, config: DiscConfig = DiscConfig()) -> None:
        self.config = config
        self.resets = 0

    def reset(self, init_box_xywh=None) -> None:
        self.resets += 1

    def step(self, frame: Frame) -> DiscResult:
        if frame.index == self.config.fail_on:
            raise RuntimeError(f"synthetic failure on frame {frame.index}")
        t0 = time.perf_counter()
        assert frame.color is not None
        mask = (frame.color[..., 0] > self.config.threshold) & (frame.color[..., 1] > self.config.threshold)
        ys, xs = np.nonzero(mask)
        box = None
        if len(xs):
            box = np.array([xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)
        ms = (time.perf_counter() - t0) * 1e3
        return DiscResult(
            frame.index,
            frame.t_ns,
            box,
            np.diag([4.0, 4.0, 9.0, 9.0]),
            {"detector": box},
            {"threshold": ms},
        )


SPECS = {
    "tracker": PipelineSpec(
        name="tracker",
        title="Disc tracker",
        runner="tests.test_server_dashboard:DiscTracker",
        config="tests.test_server_dashboard:DiscConfig",
    ),
    "pose": PipelineSpec(
        name="pose",
        title="Missing pipeline",
        runner="pipelines.does_not_exist:Runner",
        config="pipelines.does_not_exist:Config",
    ),
}


# --------------------------------------------------------------------------------------------------
# Pure state
# --------------------------------------------------------------------------------------------------


def test_playback_clock_follows_time_and_drops_frames() -> None:
    tl = (np.arange(100) * 33_333_333).astype(np.int64)
    pb = Playback(tl)
    pb.play(now_s=10.0)
    assert pb.tick(now_s=10.0) == 0
    # 0.5 s later at 1x: frame 15 (the latest at or before 500 ms), whatever was shown in between
    assert pb.tick(now_s=10.5) == 15
    pb.set_speed(2.0, now_s=10.5)
    assert pb.tick(now_s=11.0) == 45
    pb.set_speed(99.0)
    assert pb.speed == 5.0
    pb.set_speed(0.0)
    assert pb.speed == 0.1
    # stepping pauses; loop wraps
    assert pb.step(-50) == 95 and not pb.playing
    assert pb.step(10) == 5
    pb.loop = False
    assert pb.step(-10) == 0
    assert pb.seek_time(1.0) == 30
    assert pb.index_at(tl[40] - 1) == 39


def test_playback_stops_at_end_without_loop() -> None:
    pb = Playback((np.arange(10) * 100_000_000).astype(np.int64), loop=False)
    pb.play(now_s=0.0)
    assert pb.tick(now_s=5.0) == 9
    assert not pb.playing


def test_result_cache_is_bounded_and_lru() -> None:
    cache = ResultCache(max_bytes=10_000)
    for i in range(50):
        cache.put(("r", "p", i), np.zeros(1000, np.uint8))
    assert cache.nbytes <= 10_000
    assert ("r", "p", 49) in cache and ("r", "p", 0) not in cache
    assert cache.evictions > 0
    cache.get(("r", "p", 45))
    cache.put(("r", "p", 50), np.zeros(1000, np.uint8))
    assert ("r", "p", 45) in cache


def test_library_refuses_paths_outside_the_folder(tmp_path: Path) -> None:
    root = tmp_path / "recs"
    root.mkdir()
    write_recording(root / "a.mcap", frames=3, width=64, height=48, with_depth=False)
    (tmp_path / "outside.mcap").write_bytes(b"x")
    lib = RecordingLibrary(root, frame_cache_bytes=1 << 20, recording_cache_bytes=1 << 20)
    assert [e.name for e in lib.list()] == ["a.mcap"]
    for bad in ("../outside.mcap", str(tmp_path / "outside.mcap"), "/etc/passwd"):
        with pytest.raises(DashboardError, match="outside the recordings folder"):
            lib.resolve(bad)
    (root / "link.mcap").symlink_to(tmp_path / "outside.mcap")
    with pytest.raises(DashboardError, match="outside"):
        lib.resolve("link.mcap")
    assert lib.resolve("a") == (root / "a.mcap").resolve()  # the stem names the one recording
    with pytest.raises(DashboardError, match="outside the recordings folder"):
        lib.resolve("../outside")
    a = lib.acquire("a.mcap")
    b = lib.acquire(str(root / "a.mcap"))
    assert a is b and a.refcount == 2 and a.n_frames == 3
    lib.release(a)
    lib.release(b)
    assert lib.open_recordings() == []


def test_library_leaves_out_cache_folders_but_opens_their_recordings(tmp_path: Path) -> None:
    root = tmp_path / "recs"
    write_recording(root / "a.mcap", frames=3, width=64, height=48, with_depth=False)
    cache = root / "bench_tracking"
    for i in range(2):
        write_recording(cache / f"gen_{i}.mcap", frames=2, width=64, height=48, with_depth=False)
    lib = RecordingLibrary(root, frame_cache_bytes=1 << 20, recording_cache_bytes=1 << 20)
    every = ["a.mcap", "bench_tracking/gen_0.mcap", "bench_tracking/gen_1.mcap"]
    assert [e.name for e in lib.list()] == every
    assert lib.scan()[1] == []
    mark_cache_dir(cache, "a test")
    assert is_cache_dir(cache)
    assert (cache / CACHEDIR_TAG).read_text().startswith("Signature: 8a477f597d28d172")
    assert [e.name for e in lib.list()] == ["a.mcap"]
    assert lib.scan() == (lib.list(), [("bench_tracking", 2)])
    assert lib.resolve("bench_tracking/gen_1.mcap") == (cache / "gen_1.mcap").resolve()
    # a tag without the specification's signature marks nothing
    (cache / CACHEDIR_TAG).write_text("not a tag\n")
    assert not is_cache_dir(cache) and len(lib.list()) == 3


# --------------------------------------------------------------------------------------------------
# A running server
# --------------------------------------------------------------------------------------------------


@pytest.fixture()
def served(tmp_path: Path):
    root = tmp_path / "recordings"
    write_recording(root / "sample.mcap", frames=40, width=320, height=240)
    dash = Dashboard(
        ServerConfig(recordings_dir=root, port=0, initial_recording="sample.mcap"), pipelines=SPECS
    )
    dash.start()
    clients: list[ViserTestClient] = []

    def connect() -> ViserTestClient:
        c = ViserTestClient(dash.port)
        clients.append(c)
        c.wait_for(lambda: c.image_updates(), what="the first frame")
        return c

    yield dash, connect, root
    for c in clients:
        c.close()
    dash.stop()


def _status(c: ViserTestClient) -> str:
    return next((m for m in c.markdowns() if m.startswith("**Frame") or "No recording" in m), "")


def _frame_of(c: ViserTestClient) -> int:
    s = _status(c)
    return int(s.split("**Frame ", 1)[1].split(" ", 1)[0])


def _at_frame(c: ViserTestClient, frame: int) -> bool:
    return _frame_of(c) == frame


def test_step_seek_and_hotkeys_send_new_frames(served) -> None:
    dash, connect, _ = served
    c = connect()
    assert c.wait_for(lambda: _status(c).startswith("**Frame 0 / 39**"), what="frame 0 status")
    img0 = c.latest_image()
    assert img0 is not None and img0.shape == (240, 320, 3)
    n0 = len(c.image_updates())
    c.click("Transport", "+1")
    c.wait_for(lambda: _frame_of(c) == 1, what="frame 1")
    c.click("Transport", "+10")
    c.wait_for(lambda: _frame_of(c) == 11, what="frame 11")
    c.trigger("Previous frame")
    c.wait_for(lambda: _frame_of(c) == 10, what="frame 10 after D")
    c.trigger("Back 10 frames")
    c.wait_for(lambda: _frame_of(c) == 0, what="frame 0 after C")
    c.set_value("Jump to frame", 25)
    c.wait_for(lambda: _frame_of(c) == 25, what="jump to frame 25")
    c.set_value("Jump to time (s)", 0.5)
    c.wait_for(lambda: _frame_of(c) == 15, what="jump to 0.5 s")
    c.set_value("Frame", 33)
    c.wait_for(lambda: _frame_of(c) == 33, what="scrubber to 33")
    assert len(c.image_updates()) >= n0 + 6
    # the frame sent is the one asked for: the synthetic disc sits where the GT box says
    img = c.latest_image()
    x, y, w, h = gt_box(33, 320, 240)
    cx, cy = int(x + w / 2), int(y + h / 2)
    assert img is not None and img[cy, cx, 0] > 200 and img[cy, cx, 2] < 120
    # the scrubber follows
    assert c.value("Frame") == 33


def test_play_advances_and_pause_stops(served) -> None:
    dash, connect, _ = served
    c = connect()
    c.trigger("Play / pause")
    c.wait_for(lambda: _frame_of(c) >= 10, timeout=5, what="playback to reach frame 10")
    c.trigger("Play / pause")
    time.sleep(0.3)
    f = _frame_of(c)
    time.sleep(0.4)
    assert _frame_of(c) == f


def test_overlay_toggle_changes_the_image(served) -> None:
    dash, connect, _ = served
    c = connect()
    c.set_value("Jump to frame", 5)
    c.wait_for(lambda: _frame_of(c) == 5)
    time.sleep(0.2)
    with_gt = c.latest_image()
    n = len(c.image_updates())
    c.set_value("Ground-truth box", False)
    c.wait_for(lambda: len(c.image_updates()) > n, what="a redraw")
    time.sleep(0.2)
    without = c.latest_image()
    assert with_gt is not None and without is not None
    x, y, w, h = gt_box(5, 320, 240)
    # the dashed GT outline (lime) is drawn on the box's left edge, and gone once toggled off
    col = int(round(x))
    edge_with = with_gt[int(y) : int(y + h), max(col - 1, 0) : col + 2].astype(int)
    edge_without = without[int(y) : int(y + h), max(col - 1, 0) : col + 2].astype(int)
    lime_with = np.sum((edge_with[..., 1] > 200) & (edge_with[..., 2] < 90))
    lime_without = np.sum((edge_without[..., 1] > 200) & (edge_without[..., 2] < 90))
    assert lime_with > 10 and lime_without < lime_with / 4


def test_tabs_have_their_own_position(served) -> None:
    dash, connect, _ = served
    a = connect()
    b = connect()
    a.set_value("Jump to frame", 20)
    a.wait_for(lambda: _frame_of(a) == 20)
    time.sleep(0.3)
    assert _frame_of(b) == 0
    b.click("Transport", "+1")
    b.wait_for(lambda: _frame_of(b) == 1)
    assert _frame_of(a) == 20


def test_a_recording_opened_by_path_from_a_cache_folder_is_what_the_picker_shows(served) -> None:
    dash, connect, root = served
    cache = root / "bench_tracking"
    write_recording(cache / "gen_0.mcap", frames=7, width=64, height=48, with_depth=False)
    mark_cache_dir(cache, "a test")
    c = connect()
    uuid = c.find("Recording", "GuiDropdownMessage")

    def picker() -> tuple[Any, tuple[str, ...]]:
        with c._lock:
            g = c.gui[uuid]
            return g.get("value"), tuple(g.get("options", ()))

    assert picker()[0].startswith("sample.mcap") and len(picker()[1]) == 1  # the cache is not listed
    c.set_value("Open path", "bench_tracking/gen_0.mcap")
    time.sleep(0.05)
    c.click("Open")
    c.wait_for(lambda: "gen_0.mcap" in str(picker()[0]), what="the picker to name the opened recording")
    value, options = picker()
    assert value == "bench_tracking/gen_0.mcap — 0.2 s · 7 frames · 5 streams (opened by path)", value
    assert options[0].startswith("sample.mcap") and options[1] == value
    assert any(m.startswith("**gen_0.mcap**") for m in c.markdowns())
    # picking the listed one again opens it, and the opened-by-path entry stays pickable
    c.set_value("Recording", options[0], "GuiDropdownMessage")
    c.wait_for(lambda: any(m.startswith("**sample.mcap**") for m in c.markdowns()), what="sample reopened")
    c.set_value("Recording", value, "GuiDropdownMessage")
    c.wait_for(lambda: any(m.startswith("**gen_0.mcap**") for m in c.markdowns()), what="gen_0 reopened")
    # a rescan keeps it
    c.click("Rescan folder")
    time.sleep(0.3)
    assert picker() == (value, options)


def test_bad_input_is_a_notification_and_other_tabs_keep_working(served, tmp_path: Path) -> None:
    dash, connect, root = served
    (root / "corrupt.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 20)
    write_recording(
        root / "no_images.mcap", frames=5, width=64, height=48, with_images=False, with_depth=False
    )
    (tmp_path / "elsewhere.mcap").write_bytes(b"")
    a = connect()
    b = connect()

    def notes() -> list[str]:
        return [f"{m['props']['title']}: {m['props']['body']}" for m in a.of_type("NotificationShowMessage")]

    for path, expect in (
        ("corrupt.mcap", "corrupt.mcap"),
        ("../elsewhere.mcap", "outside the recordings folder"),
        ("no_images.mcap", "no colour image"),
    ):
        a.set_value("Open path", path)
        time.sleep(0.05)
        a.click("Open")
        a.wait_for(
            lambda expect=expect: any(expect in n for n in notes()), what=f"a notification about {path}"
        )
    # tab b was not disturbed, tab a still shows its recording and both keep serving frames
    b.click("Transport", "+1")
    b.wait_for(lambda: _frame_of(b) == 1)
    a.click("Transport", "+1")
    a.wait_for(lambda: _frame_of(a) == 1)
    assert b.of_type("NotificationShowMessage") == [] or all(
        "Software" in m["props"]["title"] for m in b.of_type("NotificationShowMessage")
    )


def test_pipeline_results_are_drawn_cached_and_errors_notified(served, monkeypatch) -> None:
    monkeypatch.setenv("HANDOVER_STUDIO_STRICT", "0")
    dash, connect, _ = served
    c = connect()
    # the missing pipeline shows why, the real one can be switched on
    c.wait_for(lambda: any("not available" in m for m in c.markdowns()), what="'not available'")
    c.set_value("threshold", 200)
    c.set_value("Run", True)
    cs = next(iter(dash.app.clients.values()))
    c.wait_for(lambda: cs.pipelines_on.get("tracker"), what="pipeline on")
    c.wait_for(lambda: any(m.startswith("✓ frame 0") for m in c.markdowns()), what="a result for frame 0")
    worker = cs.extras["workers"]["tracker"]
    assert worker.cached(0) is not None and worker.cached(0).box_xywh is not None
    # the Kalman box (white) is drawn around the disc (the GT box, drawn on top, switched off)
    c.set_value("Ground-truth box", False)
    time.sleep(0.4)
    img = c.latest_image()
    x, y, w, h = worker.cached(0).box_xywh
    top = img[max(int(y) - 2, 0) : int(y) + 3, int(x + w / 2) - 3 : int(x + w / 2) + 3].astype(int)
    assert np.sum(top.min(axis=2) > 200) >= 4  # a white outline along the box's top edge
    # another tab on the same recording gets the cached result without recomputing
    processed = worker.processed
    c2 = connect()
    c2.set_value("Run", True)
    c2.wait_for(lambda: any(m.startswith("✓ frame 0") for m in c2.markdowns()), what="shared result")
    assert worker.processed == processed
    # a failing frame: a notification, and the tab keeps serving
    cs.pipeline_params["tracker"] = {"threshold": 200, "fail_on": 3}
    from app.server.panels.pipelines import subscribe_pipelines

    subscribe_pipelines(dash.app, cs)
    c.set_value("Jump to frame", 3)
    c.wait_for(
        lambda: any("synthetic failure" in m["props"]["body"] for m in c.of_type("NotificationShowMessage")),
        what="the error notification",
    )
    c.click("Transport", "+1")
    c.wait_for(lambda: _frame_of(c) == 4)
    assert any("synthetic failure" in e for e in dash.app.errors)


def test_latency_plot_is_sent(served, monkeypatch) -> None:
    dash, connect, _ = served
    c = connect()
    c.set_value("Run", True)
    c.trigger("Play / pause")
    c.wait_for(lambda: c.of_type("GuiUplotMessage"), timeout=8, what="the latency plot")
    plot = c.of_type("GuiUplotMessage")[-1]
    labels = [s.get("label") for s in plot["props"]["series"]]
    assert "tracker.threshold" in labels and "tracker total" in labels


def test_decode_of_jpeg_matches_the_recording(served) -> None:
    dash, connect, root = served
    c = connect()
    img = c.latest_image()
    from tests.server_support import frame_image

    ref = frame_image(0, 320, 240)
    # overlays on (GT box) only touch a thin outline; the rest is the frame, JPEG-compressed twice
    diff = np.abs(cv2.GaussianBlur(img, (5, 5), 0).astype(int) - cv2.GaussianBlur(ref, (5, 5), 0).astype(int))
    assert np.median(diff) < 6


def test_3d_view_sends_frustum_points_and_cuboid(served) -> None:
    dash, connect, _ = served
    c = connect()
    c.set_value("View", "3D scene")
    c.wait_for(lambda: c.of_type("CameraFrustumMessage"), what="the camera frustum")
    c.wait_for(
        lambda: [m for m in c.of_type("PointCloudMessage") if m["name"] == "/world/camera/points"],
        what="points",
    )
    pts = [m for m in c.of_type("PointCloudMessage") if m["name"] == "/world/camera/points"][-1]
    xyz = (
        np.frombuffer(pts["props"]["points"], np.float16).reshape(-1, 3).astype(np.float32)
    )  # viser sends float16
    # the test recording's depth is a flat 1.5 m wall: every point at z = 1.5 in the camera frame
    assert len(xyz) > 1000 and np.allclose(xyz[:, 2], 1.5, atol=0.01)
    vis = [m for m in c.of_type("SetSceneNodeVisibilityMessage") if m["name"] in ("/world", "/view2d")]
    assert {"name": "/world", "visible": True} in [{"name": m["name"], "visible": m["visible"]} for m in vis]
    c.click("Transport", "+1")
    c.wait_for(lambda: _frame_of(c) == 1)


def test_empty_folder_serves_a_page_without_a_recording(tmp_path: Path) -> None:
    root = tmp_path / "empty"
    root.mkdir()
    dash = Dashboard(ServerConfig(recordings_dir=root, port=0), pipelines={}).start()
    try:
        c = ViserTestClient(dash.port)
        try:
            c.wait_for(lambda: any("No recording open" in m for m in c.markdowns()), what="the empty status")
            c.click("Transport", "+1")  # nothing to step: no error
            time.sleep(0.3)
            assert dash.app.errors == [] and c.image_updates() == []
        finally:
            c.close()
    finally:
        dash.stop()


def test_serve_command_refuses_a_missing_folder(tmp_path: Path, capsys) -> None:
    from app.cli import main

    assert main(["serve", "--recordings", str(tmp_path / "nope"), "--port", "0"]) == 2
    assert "recordings folder not found" in capsys.readouterr().err


def test_a_stalled_browser_gets_frames_dropped_not_queued(tmp_path: Path) -> None:
    root = tmp_path / "recordings"
    # noisy 640x480 frames (~150 KB JPEGs) so the socket buffers fill quickly
    from app import constants as C
    from app.recording import RecordingWriter

    rng = np.random.default_rng(0)
    with RecordingWriter(root / "noisy.mcap") as w:
        for i in range(60):
            img = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
            w.write_compressed_image(C.TOPIC_COLOR, 1_000_000_000 + i * 33_333_333, img, quality=90)
    dash = Dashboard(ServerConfig(recordings_dir=root, port=0, overlays_on=False), pipelines={}).start()
    c = ViserTestClient(dash.port)
    try:
        c.wait_for(lambda: c.image_updates(), what="the first frame")
        cs = next(iter(dash.app.clients.values()))
        c.set_value("Speed ×", 5.0)
        c.stalled = True
        c.trigger("Play / pause")
        time.sleep(3.0)  # 3 s at 5x: 450 frames due
        rendered = cs.rendered_frames
        c.stalled = False
        c.trigger("Play / pause")
        time.sleep(1.5)
        received = len(c.image_updates())
        # the server kept following the clock (it rendered many frames) but the stalled tab was sent
        # far fewer: the newest image per node replaces an unsent one instead of queueing behind it
        assert rendered > 60
        assert received < rendered / 2, (received, rendered)
    finally:
        c.close()
        dash.stop()


def test_latency_line_shows_medians_so_one_initialisation_does_not_dominate() -> None:
    from app.server.panels.pipelines import latency_summary

    rows = [(0, {"tracker.fused": 1500.0, "tracker.init": 1490.0})]
    rows += [(i, {"tracker.fused": 8.0 + i % 2}) for i in range(1, 8)]
    text = latency_summary(rows)
    assert text.startswith("median of the last 8 results")
    assert "tracker.fused: **9.0**" in text and "tracker.init: **1490.0**" in text


def test_the_tracker_parameters_offer_their_backends_by_name() -> None:
    from app.server.workers import PIPELINES

    params = {p.name: p for p in PIPELINES["tracker"].params()}
    assert params["flow_motion"].kind == "choice" and params["flow_motion"].default == "similarity"
    assert set(params["flow_motion"].choices) == {"similarity", "homography", "median"}
    assert params["flow_measure"].choices == ("auto", "box", "motion")
    assert params["matcher"].kind == "choice" and "nanotrack-thor" in params["matcher"].choices
    assert params["ablation"].choices[0] == "full" and "simple" in params["ablation"].choices
    assert params["siamese_mode"].choices == ("thread", "lockstep")


@pytest.mark.slow
def test_eight_tabs_playing_and_seeking_lose_no_seek(served) -> None:
    """Eight tabs at once for 20 s: four play (and keep advancing), four seek to random frames, and
    every seek is answered with that frame while the others play."""
    import contextlib
    import functools
    import random
    import threading

    dash, connect, _ = served
    tabs = [connect() for _ in range(8)]
    players, seekers = tabs[:4], tabs[4:]
    for p in players:
        p.click("Transport", "Play")
    errors: list[str] = []
    seeks = [0] * len(seekers)
    stop = time.monotonic() + 20.0

    def seek_loop(k: int, c: ViserTestClient) -> None:
        rng = random.Random(k)
        try:
            while time.monotonic() < stop:
                target = rng.randrange(40)
                c.set_value("Jump to frame", target)
                c.wait_for(functools.partial(_at_frame, c, target), timeout=15.0, what=f"tab {k} at {target}")
                seeks[k] += 1
        except Exception as e:  # noqa: BLE001 - reported below, with the tab
            errors.append(f"tab {k}: {e}")

    seen: list[set[int]] = [set() for _ in players]
    threads = [threading.Thread(target=seek_loop, args=(k, c)) for k, c in enumerate(seekers)]
    for t in threads:
        t.start()
    while time.monotonic() < stop:
        for i, p in enumerate(players):
            with contextlib.suppress(IndexError, ValueError):  # a status line between two updates
                seen[i].add(_frame_of(p))
        time.sleep(0.2)
    for t in threads:
        t.join(30)
    assert not errors, errors
    assert min(seeks) >= 5, seeks  # each seeking tab was answered, again and again
    assert all(len(s) >= 5 for s in seen), [sorted(s) for s in seen]  # each playing tab kept playing
