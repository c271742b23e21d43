"""Dashboard pieces: 2D overlays in the de-fisheyed view, the image plane's pixel mapping, pipeline
workers dropping (not queueing) requests, playback at the pipelines' rate, role overrides."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.server.cache import ResultCache
from app.server.library import RecordingLibrary
from app.server.main import Dashboard
from app.server.scene.drawers import C_GT, DrawContext, default_toggles, render_2d
from app.server.state import ServerConfig
from app.server.workers import PipelineSpec, PipelineWorker, WorkerKey, params_key
from pipelines.common.camera import fisheye_camera
from pipelines.common.types import Frame
from pipelines.common.undistort import cached_undistorter
from tests.server_support import ViserTestClient, write_recording


def test_gt_box_is_drawn_where_the_defisheye_puts_it() -> None:
    cam = fisheye_camera(640, 480, 120.0)
    img = np.full((480, 640, 3), 40, np.uint8)
    box = [400.0, 300.0, 120.0, 90.0]  # off-centre: the fisheye bends it most there
    frame = Frame(
        index=0, t_ns=0, color=img, camera=cam, extras={"gt_box": {"box_xywh": box, "absent": False}}
    )
    on = {"gt_box": True}
    raw = render_2d(frame, {}, on, undistort=False)
    rect = render_2d(frame, {}, on, undistort=True)
    assert raw is not None and rect is not None and rect.undistorted and not raw.undistorted
    und = cached_undistorter(cam)
    x, y, w, h = box
    for uv in ([x + w / 2, y], [x, y + h / 2]):  # middle of the top and of the left edge
        p_raw = np.round(uv).astype(int)
        p_rect = np.round(und.undistort_points(np.array([uv]))[0]).astype(int)
        for im, (u, v) in ((raw.image, p_raw), (rect.image, p_rect)):
            patch = im[v - 3 : v + 4, u - 3 : u + 4].reshape(-1, 3).astype(int)
            assert np.any(np.abs(patch - np.array(C_GT)).sum(axis=1) < 60), (u, v)
    # and the mapping goes back to the frame's own pixels
    back = rect.to_frame(rect.to_display(np.array([[x, y], [x + w, y + h]])))
    assert np.allclose(back, [[x, y], [x + w, y + h]], atol=0.05)


def test_the_flow_box_is_dashed_when_only_its_motion_is_fused() -> None:
    from app.server.scene.drawers import SOURCE_COLORS
    from pipelines.fast_tracking.runner import SOURCES, TrackResult

    frame = Frame(index=0, t_ns=0, color=np.full((480, 640, 3), 40, np.uint8))
    on = {"source_flow": True}
    # a large box and a small one (its edges' 8 samples each shorter than a dash)
    for box in (np.array([120.0, 100.0, 400.0, 280.0]), np.array([300.0, 200.0, 48.0, 60.0])):
        painted = {}
        for measure in ("box", "motion"):
            tr = TrackResult(0, 0, None, None, {s: (box if s == "flow" else None) for s in SOURCES}, {},
                             flow_measure=measure)  # fmt: skip
            img = render_2d(frame, {"tracker": tr}, on, undistort=False)
            assert img is not None
            x, y, w, h = box.astype(int)
            top = img.image[y - 2 : y + 3, x + 4 : x + w - 4]  # along the top edge
            hit = np.abs(top.astype(int) - 40).sum(axis=2) > 60  # drawn on the plain background
            assert np.abs(top[hit].astype(int) - np.array(SOURCE_COLORS["flow"])).sum(axis=1).min() < 60
            painted[measure] = float(hit.any(axis=0).mean())  # share of the top edge's columns drawn
        assert painted["box"] > 0.95 and 0.3 < painted["motion"] < 0.8, (box, painted)


def test_box_corners_follow_the_mapping() -> None:
    frame = Frame(index=0, t_ns=0)
    ctx = DrawContext(frame, {}, lambda uv: uv * 2.0, lambda m: m)
    c = ctx.box_corners((10, 20, 30, 40))
    assert c.min(axis=0).tolist() == [20.0, 40.0] and c.max(axis=0).tolist() == [80.0, 120.0]


def test_fit_camera_looks_at_the_image_from_wherever_the_tab_camera_was() -> None:
    """viser's ``CameraHandle`` moves the look-at point along with the position; a fit that set the
    look-at first left a tab still at the browser's default camera (3, 3, 3) looking at (-3, -3.7, -3),
    past the image: a black view in 3 of 8 new tabs."""
    from contextlib import nullcontext
    from types import SimpleNamespace

    import viser
    from viser import _messages

    from app.server.scene.image2d import View2D

    sent: list[Any] = []
    client = SimpleNamespace(
        _websock_connection=SimpleNamespace(queue_message=sent.append),
        scene=SimpleNamespace(add_frame=lambda *a, **k: SimpleNamespace(visible=True)),
        atomic=nullcontext,
    )
    cam = viser.CameraHandle(client)  # type: ignore[arg-type]
    st = cam._state  # what the browser reported: its default camera
    st.position, st.look_at, st.up_direction = (
        np.array([3.0, 3.0, 3.0]),
        np.zeros(3),
        np.array([0.0, 0.0, 1.0]),
    )
    st.wxyz, st.fov, st.image_width, st.image_height = np.array([1.0, 0, 0, 0]), np.deg2rad(75.0), 1280, 720
    st.update_timestamp = 1.0
    client.camera = cam
    view = View2D(client)  # type: ignore[arg-type]
    view.size = (640, 480)
    view.fit_camera()
    assert np.allclose(cam.look_at, 0.0), cam.look_at
    assert cam.position[0] == 0.0 and cam.position[1] < 0.0 and cam.position[2] == 0.0
    look = [m for m in sent if isinstance(m, _messages.SetCameraLookAtMessage)]
    assert look and np.allclose(look[-1].look_at, 0.0), look


def test_all_toggles_have_defaults() -> None:
    t = default_toggles()
    assert t["gt_box"] and t["kalman"] and not t["recorded_keypoints"]


@pytest.fixture()
def dash(tmp_path: Path):
    root = tmp_path / "recordings"
    write_recording(root / "sample.mcap", frames=40, width=320, height=240)
    d = Dashboard(ServerConfig(recordings_dir=root, port=0), pipelines=SPECS).start()
    clients: list[ViserTestClient] = []
    yield d, clients, root
    for c in clients:
        c.close()
    d.stop()


def _connect(d: Dashboard, clients: list[ViserTestClient]) -> ViserTestClient:
    c = ViserTestClient(d.port)
    clients.append(c)
    c.wait_for(lambda: c.image_updates(), what="the first frame")
    return c


def test_image_plane_maps_pixels_exactly(dash) -> None:
    d, clients, _ = dash
    c = _connect(d, clients)
    cs = next(iter(d.app.clients.values()))
    v2 = cs.extras["view2d"]
    msg = [m for m in c.of_type("ImageMessage") if m["name"] == "/view2d/image"][-1]
    assert msg["props"]["render_height"] == pytest.approx(1.0)
    assert msg["props"]["render_width"] == pytest.approx(320 / 240)
    uv = np.array([[0.0, 0.0], [320.0, 240.0], [123.4, 56.7]])
    xyz = v2.pixel_to_world(uv)
    # top-left of the image is up-left in the z-up world, seen from -Y
    assert xyz[0, 0] < 0 and xyz[0, 2] > 0 and np.allclose(xyz[:, 1], 0.0)
    assert np.allclose(v2.world_to_pixel(xyz), uv)
    assert np.allclose(v2.world_to_frame_pixel(xyz), uv)  # raw view: display pixels are frame pixels


@dataclass(frozen=True)
class SlowConfig:
    delay_s: float = 0.15


@dataclass(frozen=True)
class SlowResult:
    index: int
    latency_ms: dict


class SlowPipeline:
    """Sleeps, then reports the frame's mean brightness: a stand-in workload of known duration."""

    def __init__(self, config: SlowConfig = SlowConfig()) -> None:
        self.config = config

    def step(self, frame: Frame) -> SlowResult:
        time.sleep(self.config.delay_s)
        assert frame.color is not None
        return SlowResult(
            frame.index, {"sleep": self.config.delay_s * 1e3, "mean": float(frame.color.mean())}
        )


SPECS = {
    "pose": PipelineSpec(
        name="pose",
        title="Slow",
        runner="tests.test_server_scene:SlowPipeline",
        config="tests.test_server_scene:SlowConfig",
    )
}


def test_worker_drops_stale_requests_and_shares_results(tmp_path: Path) -> None:
    write_recording(tmp_path / "r.mcap", frames=20, width=64, height=48, with_depth=False)
    lib = RecordingLibrary(tmp_path, frame_cache_bytes=1 << 20, recording_cache_bytes=4 << 20)
    rec = lib.acquire("r.mcap")
    cache = ResultCache(1 << 20)
    done: list[int] = []
    ev = threading.Event()

    def on_result(w, i, r) -> None:
        done.append(i)
        ev.set()

    key = WorkerKey(rec.key, "pose", params_key({"delay_s": 0.2}))
    w = PipelineWorker(key, SPECS["pose"], {"delay_s": 0.2}, rec, cache, on_result=on_result)
    try:
        w.request(1, 0)
        time.sleep(0.05)  # frame 0 started
        for i in (1, 2, 3, 4):  # a tab scrubbing past faster than the pipeline
            w.request(1, i)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and 4 not in done:
            time.sleep(0.02)
        time.sleep(0.3)
        assert done == [0, 4], done  # 1, 2, 3 were replaced before they started
        assert w.dropped == 3
        cached = w.cached(4)
        assert cached is not None and cached.index == 4
        # a second tab asking for a computed frame gets it from the cache
        w.request(2, 4)
        time.sleep(0.3)
        assert done == [0, 4]
        # re-run recomputes
        w.rerun(2, 4)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and len(done) < 3:
            time.sleep(0.02)
        assert done == [0, 4, 4]
        assert len(w.latency) == 3 and w.latency[-1][1]["sleep"] == pytest.approx(200.0)
    finally:
        w.stop()
        w.join(2)
        lib.release(rec)


def test_playback_with_pipelines_shows_only_computed_frames(dash) -> None:
    d, clients, _ = dash
    c = _connect(d, clients)
    shown: list[int] = []
    d.app.frame_listeners.append(lambda cs, frame: shown.append(frame.index))
    c.wait_for(lambda: d.app.workers.known("pose"), what="pipeline import")
    c.set_value("Run", True)
    cs = next(iter(d.app.clients.values()))
    c.wait_for(lambda: "pose" in cs.extras.get("workers", {}), what="pipeline on")
    w = cs.extras["workers"]["pose"]
    c.wait_for(lambda: w.cached(0) is not None, what="frame 0 computed")
    shown.clear()
    c.trigger("Play / pause")
    time.sleep(2.0)
    c.trigger("Play / pause")
    # paused, the frame shows at once and its result follows (after the worker steps the frames it
    # skipped while playing, so that it is the sequential result)
    c.wait_for(lambda: not w.busy(), what="pipeline idle after pause")
    time.sleep(0.2)
    played = sorted(set(shown))
    assert len(played) >= 2
    # every frame shown while playing had its result (the replay ran at the pipeline's rate: ~0.15 s
    # a frame, so well under the 60 frames 2 s of 30 fps playback would have shown)
    assert all(w.cached(i) is not None for i in played), [i for i in played if w.cached(i) is None]
    assert len(played) < 25


def test_role_override_that_drops_the_images_is_refused_cleanly(dash) -> None:
    d, clients, _ = dash
    c = _connect(d, clients)
    c.set_value("color", "(none)")
    c.click("Apply roles")
    c.wait_for(
        lambda: any("no colour image" in m["props"]["body"] for m in c.of_type("NotificationShowMessage")),
        what="a notification",
    )
    # the tab keeps its recording and still plays
    c.click("Transport", "+1")
    c.wait_for(lambda: any(m.startswith("**Frame 1 /") for m in c.markdowns()), what="frame 1")


def test_keypoints_are_lifted_to_3d_with_depth() -> None:
    from app.server.scene.scene3d import keypoints_3d, skeleton_segments
    from pipelines.common.types import BLAZEPOSE_33, CameraModel, Keypoints

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    cam = CameraModel(640, 480, K)
    depth = np.full((480, 640), 2.0, np.float32)
    depth[:, :100] = 0.0  # no depth there
    xy = np.array([[320.0 + 9 * i, 240.0] for i in range(len(BLAZEPOSE_33))])
    xy[0] = (50.0, 50.0)  # nose where there is no depth: dropped
    kp = Keypoints(tuple(BLAZEPOSE_33), xy, np.ones(len(BLAZEPOSE_33)))
    frame = Frame(index=0, t_ns=0, camera=cam, depth_m=depth, keypoints=kp)
    lifted = keypoints_3d(frame)
    assert lifted is not None
    names, xyz = lifted
    assert "nose" not in names and len(names) == len(BLAZEPOSE_33) - 1
    i = names.index("left_shoulder")  # index 11 -> u = 419
    assert np.allclose(xyz[i], [(419 - 320) / 500 * 2.0, 0.0, 2.0], atol=1e-4)
    segs = skeleton_segments(names, xyz)
    assert segs.shape[1:] == (2, 3) and len(segs) == 8  # the two nose segments are gone


class CountingTracker:
    """Records which frames it stepped and which it was reset on (and with which box)."""

    resets: list[tuple[int, tuple[float, float, float, float] | None]] = []
    stepped: list[int] = []

    def __init__(self, config: SlowConfig = SlowConfig()) -> None:
        self._next_reset: object = None
        CountingTracker.resets = []
        CountingTracker.stepped = []

    def reset(self, init_box_xywh=None) -> None:
        self._pending = init_box_xywh

    def step(self, frame: Frame) -> SlowResult:
        if hasattr(self, "_pending"):
            CountingTracker.resets.append((frame.index, self._pending))
            del self._pending
        CountingTracker.stepped.append(frame.index)
        return SlowResult(frame.index, {})


@contextmanager
def _counting_worker(
    tmp_path: Path, frames: int, *, stateful: bool = True, on_result: Any = None
) -> Iterator[PipelineWorker]:
    """A pipeline worker running ``CountingTracker`` over a small generated recording."""
    write_recording(tmp_path / "r.mcap", frames=frames, width=64, height=48, with_depth=False)
    lib = RecordingLibrary(tmp_path, frame_cache_bytes=1 << 20, recording_cache_bytes=4 << 20)
    rec = lib.acquire("r.mcap")
    spec = PipelineSpec(
        name="tracker",
        title="Counting",
        runner="tests.test_server_scene:CountingTracker",
        config="tests.test_server_scene:SlowConfig",
        stateful=stateful,
    )
    w = PipelineWorker(
        WorkerKey(rec.key, "tracker", ()), spec, {}, rec, ResultCache(1 << 20), on_result=on_result
    )
    try:
        yield w
    finally:
        w.stop()
        w.join(2)
        lib.release(rec)


def _request_each(w: PipelineWorker, indices: tuple[int, ...]) -> None:
    """Ask for each frame in turn, waiting until the worker has it and is idle."""
    for i in indices:
        w.request(1, i)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not (w.done(i) and not w.busy()):
            time.sleep(0.01)


def test_tracker_state_continues_over_small_gaps_and_resets_on_seeks(tmp_path: Path) -> None:
    done: list[int] = []
    with _counting_worker(tmp_path, 60, on_result=lambda w, i, r: done.append(i)) as w:
        _request_each(w, (0, 3, 10, 2, 40, 35))  # +3 and +7 continue; +30 and back to 35 re-initialise
        # with nothing newer waiting, the frames a small forward jump skipped are stepped first (and
        # cached: going back to 2 shows the sequential result), so the tracker sees what a sequential
        # run sees; a seek does not catch up
        assert done == [0, 3, 10, 40, 35]
        assert CountingTracker.stepped == [*range(0, 11), 40, 35]
        assert [i for i, _ in CountingTracker.resets] == [0, 40, 35]
        assert w.done(7) and not w.done(20)
        # initialised from the recording's ground-truth box, as GOT-10k gives the first frame's box
        box0 = CountingTracker.resets[0][1]
        assert box0 is not None and len(box0) == 4 and box0[2] > 0


def test_a_stateless_pipeline_does_not_catch_up_on_skipped_frames(tmp_path: Path) -> None:
    from app.server.workers import PIPELINES

    assert PIPELINES["tracker"].stateful and not PIPELINES["pose"].stateful  # pose: frame by frame
    with _counting_worker(tmp_path, 20, stateful=False) as w:
        _request_each(w, (0, 10))
        assert CountingTracker.stepped == [0, 10] and not w.done(5)


@dataclass(frozen=True)
class JointsResult:
    index: int
    latency_ms: dict
    joints_deg: dict


class FixedPosePipeline:
    """Predicts a fixed, recognisable arm pose (30 degrees on the first left-arm joint)."""

    def __init__(self, config: SlowConfig = SlowConfig()) -> None:
        pass

    def step(self, frame: Frame) -> JointsResult:
        return JointsResult(frame.index, {}, {"arm_left_1_joint": 30.0, "arm_right_4_joint": -45.0})


@pytest.mark.slow
def test_3d_robots_follow_recorded_joints_and_the_prediction(tmp_path: Path) -> None:
    from app import constants as C
    from app.recording import RecordingWriter
    from pipelines.common.types import CameraModel, JointState

    root = tmp_path / "recordings"
    cam = CameraModel(64, 48, np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]), frame_id="cam")
    with RecordingWriter(root / "grid.mcap") as w:
        w.add_metadata(C.META_SCENARIO, {"family": "grid", "robot_profile": "dual_arm_humanoid"})
        for i in range(5):
            t = 1_000_000_000 + i * 100_000_000
            w.write_compressed_image(C.TOPIC_COLOR, t, np.full((48, 64, 3), 100 + 10 * i, np.uint8))
            w.write_camera_info(C.TOPIC_COLOR_INFO, t, cam)
            w.write_joint_state(C.TOPIC_JOINTS, t, JointState(("arm_left_2_joint",), np.array([0.1 * i])))
    specs = {
        "pose": PipelineSpec(
            name="pose",
            title="Fixed pose",
            runner="tests.test_server_scene:FixedPosePipeline",
            config="tests.test_server_scene:SlowConfig",
        )
    }
    d = Dashboard(ServerConfig(recordings_dir=root, port=0), pipelines=specs).start()
    c = ViserTestClient(d.port)
    try:
        c.wait_for(lambda: c.image_updates(), what="the first frame")
        c.set_value("View", "3D scene")
        c.wait_for(lambda: d.app.workers.known("pose"), what="pipeline import")
        c.set_value("Run", True)
        cs = next(iter(d.app.clients.values()))
        c.wait_for(
            lambda: cs.extras["scene3d"].robots is not None and cs.extras["scene3d"].robots.ready, timeout=60
        )
        c.click("Transport", "+1")

        def pred_visible() -> bool:
            vis = [m for m in c.of_type("SetSceneNodeVisibilityMessage") if m["name"] == "/world/robot_pred"]
            return bool(vis) and vis[-1]["visible"]

        c.wait_for(pred_visible, timeout=20, what="the predicted robot shown")
        moved = {
            m["name"]
            for m in c.of_type("SetOrientationMessage")
            if m["name"].startswith("/world/robot_pred/")
        }
        assert moved, "the predicted robot's joints were posed"

        # the link moved by arm_left_1_joint: in the prediction at 30 degrees, in the recording at the
        # profile's home/reference value (the recording does not drive that joint)
        def last_wxyz(name: str) -> np.ndarray:
            out = None
            with c._lock:
                for _, m in c.messages:
                    if m.get("name") != name:
                        continue
                    if "wxyz" in m:
                        out = m["wxyz"]
                    elif isinstance(m.get("props"), dict) and "wxyz" in m["props"]:
                        out = m["props"]["wxyz"]
            # viser sends an orientation only when it is not the identity (creation has none)
            return np.asarray(out if out is not None else (1.0, 0.0, 0.0, 0.0), dtype=float)

        link = "visual/torso_1_link/torso_2_link/arm_left_1_link"
        rec_q, pred_q = last_wxyz(f"/world/robot/{link}"), last_wxyz(f"/world/robot_pred/{link}")
        prof = cs.extras["scene3d"].robots.profile
        home = float(prof.home_q.get("arm_left_1_joint", prof.reference_q.get("arm_left_1_joint", 0.0)))
        angle = np.degrees(2 * np.arccos(min(abs(float(np.dot(rec_q, pred_q))), 1.0)))
        assert angle == pytest.approx(abs(30.0 - np.degrees(home)), abs=0.5)
    finally:
        c.close()
        d.stop()
