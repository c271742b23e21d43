"""convert: ROS 1 bags with non-image types keep their values; ROS 2 MCAP bag folders open directly; the bench runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.constants import ROLE_CAMERA_INFO, ROLE_COLOR, ROLE_JOINTS, ROLE_TF
from app.recording import Recording
from app.recording.convert import convert_bag


def _ros1_bag(path: Path) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    # noetic's store lacks tf2_msgs: register it from its one-line definition, as a bag would carry it
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    T = ts.types["builtin_interfaces/msg/Time"]
    H = ts.types["std_msgs/msg/Header"]
    CI = ts.types["sensor_msgs/msg/CameraInfo"]
    ROI = ts.types["sensor_msgs/msg/RegionOfInterest"]
    JS = ts.types["sensor_msgs/msg/JointState"]
    TFM = ts.types["tf2_msgs/msg/TFMessage"]
    TS = ts.types["geometry_msgs/msg/TransformStamped"]
    TR = ts.types["geometry_msgs/msg/Transform"]
    V = ts.types["geometry_msgs/msg/Vector3"]
    Q = ts.types["geometry_msgs/msg/Quaternion"]
    IMG = ts.types["sensor_msgs/msg/Image"]
    K = np.array([500.0, 0, 320, 0, 501.0, 240, 0, 0, 1])
    with Writer(path) as w:
        c_ci = w.add_connection("/cam/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        c_js = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        c_tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        c_im = w.add_connection("/cam/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        for i in range(3):
            t = 1_000_000_000 + i * 50_000_000
            h = H(i, T(1, i * 50_000_000), "cam")
            ci = CI(
                h,
                480,
                640,
                "plumb_bob",
                np.array([0.1, -0.2, 0.0, 0.0, 0.01]),
                K,
                np.eye(3).ravel(),
                np.zeros(12),
                0,
                0,
                ROI(0, 0, 0, 0, False),
            )
            w.write(c_ci, t, ts.serialize_ros1(ci, "sensor_msgs/msg/CameraInfo"))
            js = JS(h, ["a", "b"], np.array([0.5, float(i)]), np.array([0.0, 1.0]), np.zeros(0))
            w.write(c_js, t, ts.serialize_ros1(js, "sensor_msgs/msg/JointState"))
            tf = TFM([TS(H(0, T(1, 0), "world"), "cam", TR(V(1.0, 2.0, float(i)), Q(0.0, 0.0, 0.0, 1.0)))])
            w.write(c_tf, t, ts.serialize_ros1(tf, "tf2_msgs/msg/TFMessage"))
            img = np.full((2, 3, 3), i, np.uint8)
            w.write(
                c_im, t, ts.serialize_ros1(IMG(h, 2, 3, "bgr8", 0, 9, img.ravel()), "sensor_msgs/msg/Image")
            )


def test_ros1_bag_with_camera_info_joints_tf(tmp_path: Path) -> None:
    bag = tmp_path / "misc.bag"
    _ros1_bag(bag)
    out = tmp_path / "misc.mcap"
    stats = convert_bag(bag, out)
    assert stats.messages == 12 and stats.msgtypes["/tf"] == "tf2_msgs/msg/TFMessage"
    with Recording.open(out) as rec:
        assert {ROLE_COLOR, ROLE_CAMERA_INFO, ROLE_JOINTS, ROLE_TF} <= set(rec.roles)
        assert all(t.schema_encoding == "ros2msg" and t.encoding == "cdr" for t in rec.topics)
        f = rec.frame(2)
        assert f.camera is not None and f.joints is not None
        np.testing.assert_array_equal(f.camera.K.ravel(), [500.0, 0, 320, 0, 501.0, 240, 0, 0, 1])
        np.testing.assert_array_equal(f.camera.D, [0.1, -0.2, 0.0, 0.0, 0.01])
        assert f.camera.frame_id == "cam" and f.camera.distortion_model == "plumb_bob"
        assert f.joints.names == ("a", "b") and f.joints.position[1] == 2.0
        np.testing.assert_array_equal(f.transforms[0].translation, [1.0, 2.0, 2.0])
        assert (f.transforms[0].parent, f.transforms[0].child) == ("world", "cam")
        assert f.color is not None
        np.testing.assert_array_equal(f.color, np.full((2, 3, 3), 2, np.uint8))  # bgr8 of equal channels


def test_ros2_mcap_bag_folder_opens_directly(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    JS = ts.types["sensor_msgs/msg/JointState"]
    H = ts.types["std_msgs/msg/Header"]
    T = ts.types["builtin_interfaces/msg/Time"]
    folder = tmp_path / "bag"
    with Writer(folder, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        for i in range(4):
            js = JS(H(T(0, i), ""), ["q"], np.array([float(i)]), np.zeros(0), np.zeros(0))
            w.write(c, 10 + i, ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))
    with Recording.open(folder) as rec:  # the folder's single .mcap is the recording
        assert rec.path.suffix == ".mcap"
        assert [j.position[0] for _, j in rec.messages(ROLE_JOINTS)] == [0.0, 1.0, 2.0, 3.0]


@pytest.mark.slow
def test_bench_recording_runs_small(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The benchmark command end to end on a tiny file (the real figures come from --size-gb 1)."""
    assert (
        main(["bench-recording", "--size-gb", "0.004", "--dir", str(tmp_path), "--seeks", "5", "--delete"])
        == 0
    )
    out = capsys.readouterr().out
    assert "seek+decode median (ms)" in out and "peak RSS (MB)" in out and "mcap iter (peer)" in out
    assert not list(tmp_path.glob("*.mcap"))


def test_with_comment_keeps_jpeg_valid() -> None:
    import cv2

    from app.recording.bench import _textures, _with_comment

    (jpg,) = _textures(1, 0)
    assert 80_000 < len(jpg) < 260_000  # "noisy textured": ~100-200 KB at 640x480
    a = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR)
    b = cv2.imdecode(np.frombuffer(_with_comment(jpg, b"frame 12"), np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(a, b)
