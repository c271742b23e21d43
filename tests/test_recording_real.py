"""Real data: the Spot bags and the CORSMAL clip convert, and read back frame-exact; the CLI commands."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from app.constants import ROLE_CAMERA_INFO, ROLE_COLOR, ROLE_DEPTH, ROLE_TF, TOPIC_COLOR
from app.recording import Recording, RecordingError
from app.recording.convert import convert_bag

pytestmark = pytest.mark.shared


def _reference_image(msg: object, msgtype: str) -> np.ndarray:
    """Decode a message read with rosbags directly, independently of app.recording."""
    if msgtype.endswith("CompressedImage"):
        data = bytes(msg.data)  # type: ignore[attr-defined]
        if "compressedDepth" in msg.format:  # type: ignore[attr-defined]
            data = data[12:]
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img.ndim == 3 else img
    h, w, enc = msg.height, msg.width, msg.encoding  # type: ignore[attr-defined]
    dtype, ch = {"rgb8": (np.uint8, 3), "mono8": (np.uint8, 1), "16UC1": (np.uint16, 1)}[enc]
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(h, msg.step)  # type: ignore[attr-defined]
    arr = rows[:, : w * ch * np.dtype(dtype).itemsize]
    arr = np.ascontiguousarray(arr).view(dtype).reshape(h, w, ch)
    return arr[:, :, 0] if ch == 1 else arr


@pytest.mark.parametrize("bag", ["raw", "compressed", "compressedDepth"])
def test_spot_bag_converts_frame_exact(shared_dir: Path, tmp_path: Path, bag: str) -> None:
    from rosbags.highlevel import AnyReader

    src = shared_dir / "data" / "spot" / f"{bag}.bag"
    out = tmp_path / f"{bag}.mcap"
    assert main(["convert", str(src), "--out", str(out)]) == 0
    with AnyReader([src]) as ar, Recording.open(out) as rec:
        assert {t.name for t in rec.topics} == {c.topic for c in ar.connections}
        assert all(t.skip_reason is None for t in rec.topics)
        n = 0
        for conn, t_ns, raw in ar.messages():
            ref = _reference_image(ar.deserialize(raw, conn.msgtype), conn.msgtype)
            got_t, got = rec.message(conn.topic, 0)
            assert got_t == t_ns
            assert got.dtype == ref.dtype and got.shape == ref.shape, conn.topic
            np.testing.assert_array_equal(got, ref, err_msg=conn.topic)
            n += 1
        assert n == sum(t.message_count for t in rec.topics)
        # roles: the colour camera is the colour stream; the hand camera has no depth, and frontleft's
        # depth is another camera's, so it is no role beside the hand colour (app.recording.cameras)
        if bag != "compressedDepth":
            assert "hand_color" in rec.roles[ROLE_COLOR]
            assert ROLE_DEPTH not in rec.roles
        depth_topic = next(t.name for t in rec.topics if "depth" in t.name)
    # the depth topic as the depth stream (in metres)
    with Recording.open(out, roles={ROLE_DEPTH: depth_topic}) as rec:
        depth_t = rec.roles[ROLE_DEPTH]
        d = rec.at(int(rec.log_times(depth_t)[0])).depth_m
        mm = rec.message(depth_t, 0)[1]
        assert d is not None and d.dtype == np.float32 and d.shape == (240, 424)
        np.testing.assert_allclose(d, mm / 1000.0, rtol=1e-6)
        assert 0.0 < float(d.max()) < 10.0


def test_ros2_bag_folder_converts(tmp_path: Path) -> None:
    """A ROS 2 bag folder (written here with rosbags) converts too, CDR passed through unchanged."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image = ts.types["sensor_msgs/msg/Image"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    bag = tmp_path / "bag2"
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 255, (6, 7, 3), np.uint8) for _ in range(4)]
    with Writer(bag, version=8) as w:
        conn = w.add_connection("/cam/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        for i, f in enumerate(frames):
            msg = Image(Header(Time(1, i), "cam"), 6, 7, "rgb8", 0, 21, f.reshape(-1))
            w.write(conn, 1_000_000_000 + i * 1000, ts.serialize_cdr(msg, "sensor_msgs/msg/Image"))
    out = tmp_path / "b.mcap"
    stats = convert_bag(bag, out)
    assert stats.messages == 4
    with Recording.open(out) as rec:
        assert len(rec) == 4 and rec.roles[ROLE_COLOR] == "/cam/image_raw"
        for i, f in enumerate(frames):
            color = rec.frame(i).color
            assert color is not None
            np.testing.assert_array_equal(color, f)


def test_convert_bad_input(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no such file or folder"):
        convert_bag(tmp_path / "missing.bag", tmp_path / "o.mcap")
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\ngarbage")
    with pytest.raises(RecordingError, match="junk.bag: cannot read as a ROS bag"):
        convert_bag(junk, tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists() and not (tmp_path / "o.mcap.partial").exists()


@pytest.mark.slow
def test_corsmal_clip_imports_and_reads_back(shared_dir: Path, tmp_path: Path) -> None:
    video = shared_dir / "data" / "corsmal" / "handover_c1.mp4"
    calib_path = shared_dir / "data" / "corsmal" / "handover_c1_calib.json"
    out = tmp_path / "c1.mcap"
    assert main(["import-video", str(video), "--calib", str(calib_path), "--out", str(out)]) == 0
    calib = json.loads(calib_path.read_text())
    cap = cv2.VideoCapture(str(video))
    with Recording.open(out) as rec:
        assert len(rec) == 77
        assert rec.roles[ROLE_COLOR] == TOPIC_COLOR and ROLE_CAMERA_INFO in rec.roles and ROLE_TF in rec.roles
        assert rec.timeline_ns[1] - rec.timeline_ns[0] == pytest.approx(1e9 / 30, abs=1)
        errs = []
        for i in range(77):
            ok, bgr = cap.read()
            assert ok
            f = rec.frame(i)
            assert f.color is not None
            assert f.color.shape == (720, 1280, 3)
            errs.append(np.abs(f.color.astype(np.int16) - cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)).mean())
            assert f.camera is not None
        assert not cap.read()[0]
        assert max(errs) < 2.0  # JPEG quality 95 re-encoding of the decoded video frame
        camera = rec.frame(0).camera
        assert camera is not None
        np.testing.assert_allclose(camera.K, np.asarray(calib["K_rgb"]))
        # the camera pose: T_world_camera from the extrinsics (x_cam = R x_world + t)
        (tf,) = rec.frame(0).transforms
        R = np.asarray(calib["extrinsics_rgb"]["rvec"])
        t = np.asarray(calib["extrinsics_rgb"]["tvec"]).ravel()
        np.testing.assert_allclose(tf.translation, -R.T @ t, atol=1e-9)
        from scipy.spatial.transform import Rotation

        np.testing.assert_allclose(Rotation.from_quat(tf.rotation_xyzw).as_matrix(), R.T, atol=1e-6)


def test_corsmal_resize(shared_dir: Path, tmp_path: Path) -> None:
    from app.recording.import_video import import_video

    d = shared_dir / "data" / "corsmal"
    out = tmp_path / "small.mcap"
    assert import_video(d / "handover_c2.mp4", d / "handover_c2_calib.json", out, resize_width=640) == 77
    calib = json.loads((d / "handover_c2_calib.json").read_text())
    with Recording.open(out) as rec:
        f = rec.frame(40)
        assert f.color is not None and f.camera is not None
        assert f.color.shape == (360, 640, 3)
        np.testing.assert_allclose(f.camera.K[:2], np.asarray(calib["K_rgb"])[:2] * 0.5)
        assert (f.camera.width, f.camera.height) == (640, 360)


def test_import_video_bad_input(tmp_path: Path) -> None:
    from app.recording.import_video import import_video

    calib = tmp_path / "c.json"
    calib.write_text(json.dumps({"K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "width": 4, "height": 4}))
    with pytest.raises(RecordingError, match="no such video file"):
        import_video(tmp_path / "none.mp4", calib, tmp_path / "o.mcap")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(
        RecordingError, match="bad.mp4: (cannot open as a video|video has no readable frames)"
    ):
        import_video(bad, calib, tmp_path / "o.mcap")
    calib.write_text(json.dumps({"width": 4}))
    with pytest.raises(RecordingError, match="calibration needs K"):
        import_video(bad, calib, tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists()


def test_info_cli(shared_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "raw.mcap"
    convert_bag(shared_dir / "data" / "spot" / "raw.bag", out)
    capsys.readouterr()
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 1 and len(info["topics"]) == 4
    assert info["roles"]["color"] == "/spot/camera/hand_color/image"
    assert info["duration_s"] == pytest.approx(1.407654072)
    assert main(["info", str(out), "--role", "color=/spot/camera/hand_mono/image"]) == 0
    table = capsys.readouterr().out
    assert "color=/spot/camera/hand_mono/image" in table and "sensor_msgs/msg/Image" in table
