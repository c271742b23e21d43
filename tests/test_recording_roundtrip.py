"""Every decoder round-trips through the real writer: ROS 2 CDR, Foxglove protobuf and Foxglove JSON."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from app.constants import (
    ROLE_CAMERA_INFO,
    ROLE_COLOR,
    ROLE_DEPTH,
    ROLE_GT_BOX,
    ROLE_GT_JOINTS,
    ROLE_GT_OBJECT,
    ROLE_JOINTS,
    ROLE_KEYPOINTS,
    SCHEMA_GT_BOX,
    SCHEMA_GT_OBJECT,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH,
    TOPIC_DEPTH_INFO,
    TOPIC_GT_BOX,
    TOPIC_GT_JOINTS,
    TOPIC_GT_OBJECT,
    TOPIC_JOINTS,
    TOPIC_KEYPOINTS,
    TOPIC_TF,
)
from app.recording import Recording, RecordingWriter
from pipelines.common.types import BLAZEPOSE_33, CameraModel, JointState, Keypoints, Transform

T0 = 1_700_000_000_000_000_000
RNG = np.random.default_rng(7)
RGB = RNG.integers(0, 256, (12, 16, 3), dtype=np.uint8)
MONO = RNG.integers(0, 256, (12, 16), dtype=np.uint8)
DEPTH_MM = RNG.integers(0, 8000, (12, 16), dtype=np.uint16)
DEPTH_F = RNG.uniform(0.2, 5.0, (12, 16)).astype(np.float32)
CAM = CameraModel(
    16,
    12,
    np.array([[20.0, 0, 7.5], [0, 21.0, 5.5], [0, 0, 1]]),
    np.array([0.1, -0.02, 0.001, 0.002, 0.0003]),
    "plumb_bob",
    "cam_optical",
)
FISHEYE = CameraModel(
    16, 12, np.array([[9.0, 0, 8], [0, 9.0, 6], [0, 0, 1]]), np.array([0.1, 0.01, 0, 0]), "equidistant", "fe"
)
PROFILES = ["ros2", "foxglove-protobuf", "foxglove-json"]


def _read_one(path: Path, topic: str, role: str | None = None) -> object:
    with Recording.open(path) as rec:
        t, value = rec.message(topic, 0, role=role)
        assert t == T0
        return value


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize(
    "encoding,image,expected",
    [
        ("rgb8", RGB, RGB),
        ("bgr8", RGB, RGB),
        ("rgba8", RGB, RGB),
        ("bgra8", RGB, RGB),
        ("mono8", MONO, MONO),
        ("16UC1", DEPTH_MM, DEPTH_MM),
        ("32FC1", DEPTH_F, DEPTH_F),
    ],
)
def test_raw_image_round_trip(
    tmp_path: Path, profile: str, encoding: str, image: np.ndarray, expected: np.ndarray
) -> None:
    p = tmp_path / "img.mcap"
    with RecordingWriter(p, profile=profile) as w:
        w.write_image("/cam/image", T0, image, encoding=encoding, frame_id="cam")
    got = _read_one(p, "/cam/image")
    assert isinstance(got, np.ndarray)
    assert got.dtype == expected.dtype and got.shape == expected.shape
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("profile", PROFILES)
def test_compressed_images_round_trip(tmp_path: Path, profile: str) -> None:
    p = tmp_path / "c.mcap"
    smooth = cv2.GaussianBlur(RGB, (5, 5), 2)
    with RecordingWriter(p, profile=profile) as w:
        w.write_compressed_image("/jpeg", T0, smooth, format="jpeg", quality=95)
        w.write_compressed_image("/png", T0, RGB, format="png")
        w.write_compressed_image("/mono_png", T0, MONO, format="png")
        w.write_depth_mm("/depth/compressedDepth", T0, DEPTH_MM / 1000.0, compressed=True)
    with Recording.open(p) as rec:
        jpg = rec.message("/jpeg", 0)[1]
        assert jpg.shape == (12, 16, 3) and jpg.dtype == np.uint8
        ref = cv2.cvtColor(
            cv2.imdecode(
                np.frombuffer(
                    cv2.imencode(".jpg", smooth[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])[1], np.uint8
                ),
                1,
            ),
            cv2.COLOR_BGR2RGB,
        )
        np.testing.assert_array_equal(jpg, ref)  # same bytes, same decoder
        assert np.abs(jpg.astype(int) - smooth).mean() < 6  # and close to the original (lossy)
        np.testing.assert_array_equal(rec.message("/png", 0)[1], RGB)
        np.testing.assert_array_equal(rec.message("/mono_png", 0)[1], MONO)
        np.testing.assert_array_equal(rec.message("/depth/compressedDepth", 0)[1], DEPTH_MM)
        # in the depth role the same message is float32 metres
        d = rec.message("/depth/compressedDepth", 0, role=ROLE_DEPTH)[1]
        assert d.dtype == np.float32
        np.testing.assert_allclose(d, DEPTH_MM / 1000.0, atol=1e-6)
        assert rec.roles[ROLE_COLOR] in ("/jpeg", "/png", "/mono_png")
        assert rec.roles[ROLE_DEPTH] == "/depth/compressedDepth"


def test_compressed_depth_32fc1_inverse_quantisation(tmp_path: Path) -> None:
    """compressed_depth_image_transport's 32FC1 form: ConfigHeader(format, A, B) + 16-bit PNG of v = A / d + B."""
    import struct

    depth = np.array([[0.5, 1.0, 2.0, 0.0], [3.0, 4.0, 9.0, 0.75]], np.float32)
    quant_a, quant_b = 100.0, 1.0
    v = np.zeros(depth.shape, np.uint16)
    valid = depth > 0
    v[valid] = np.round(quant_a / depth[valid] + quant_b).astype(np.uint16)
    payload = struct.pack("<iff", 0, quant_a, quant_b) + cv2.imencode(".png", v)[1].tobytes()
    p = tmp_path / "d32.mcap"
    with RecordingWriter(p) as w:
        w.write_ros2(
            "/depth/compressedDepth",
            T0,
            "sensor_msgs/msg/CompressedImage",
            {
                "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
                "format": "32FC1; compressedDepth",
                "data": payload,
            },
        )
    got = _read_one(p, "/depth/compressedDepth")
    assert isinstance(got, np.ndarray) and got.dtype == np.float32
    expect = np.where(valid, quant_a / (v.astype(np.float32) - quant_b), 0.0)
    np.testing.assert_allclose(got, expect, rtol=1e-6)
    np.testing.assert_allclose(got[valid], depth[valid], rtol=0.02)


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize(
    "camera", [CAM, FISHEYE, CameraModel(16, 12, np.eye(3) * [9, 9, 1] + [[0, 0, 8], [0, 0, 6], [0, 0, 0]])]
)
def test_camera_info_round_trip(tmp_path: Path, profile: str, camera: CameraModel) -> None:
    p = tmp_path / "ci.mcap"
    with RecordingWriter(p, profile=profile) as w:
        w.write_camera_info("/cam/camera_info", T0, camera)
    got = _read_one(p, "/cam/camera_info")
    assert isinstance(got, CameraModel)
    assert (got.width, got.height, got.distortion_model, got.frame_id) == (
        camera.width,
        camera.height,
        camera.distortion_model,
        camera.frame_id,
    )
    np.testing.assert_array_equal(got.K, camera.K)
    np.testing.assert_array_equal(got.D, camera.D)


@pytest.mark.parametrize("profile", PROFILES)
def test_tf_round_trip(tmp_path: Path, profile: str) -> None:
    tfs = [
        Transform(
            "world", "base", np.array([1.0, -2.0, 0.5]), np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)])
        ),
        Transform("base", "camera", np.array([0.1, 0.0, 1.2]), np.array([0.5, -0.5, 0.5, -0.5])),
    ]
    p = tmp_path / "tf.mcap"
    with RecordingWriter(p, profile=profile) as w:
        w.write_tf(TOPIC_TF, T0, tfs)
    got = _read_one(p, TOPIC_TF)
    assert isinstance(got, tuple) and len(got) == 2
    for a, b in zip(got, tfs, strict=True):
        assert (a.parent, a.child) == (b.parent, b.child)
        np.testing.assert_array_equal(a.translation, b.translation)
        np.testing.assert_array_equal(a.rotation_xyzw, b.rotation_xyzw)


def test_joint_state_keypoints_json_and_metadata_round_trip(tmp_path: Path) -> None:
    names = tuple(f"j{i}" for i in range(14))
    q = np.linspace(-1.0, 1.0, 14)
    kp = Keypoints(BLAZEPOSE_33, RNG.uniform(0, 640, (33, 2)), RNG.uniform(0, 1, 33))
    box = {"box_xywh": [10.5, 20.0, 30.0, 40.0], "absent": False, "cover": 3, "visible_fraction": 0.625}
    pose = {
        "frame_id": "world",
        "position_m": [1, 2, 3],
        "rotation_xyzw": [0, 0, 0, 1],
        "size_m": [0.1, 0.1, 0.2],
        "name": "cup",
    }
    p = tmp_path / "misc.mcap"
    with RecordingWriter(p) as w:
        w.write_joint_state(TOPIC_JOINTS, T0, JointState(names, q, velocity=q * 2))
        w.write_joint_state(TOPIC_GT_JOINTS, T0, JointState(names, -q))
        w.write_keypoints(TOPIC_KEYPOINTS, T0, kp)
        w.write_json(TOPIC_GT_BOX, T0, SCHEMA_GT_BOX, box)
        w.write_json(TOPIC_GT_OBJECT, T0, SCHEMA_GT_OBJECT, pose)
        w.write_json("/some/other", T0, "vendor.Thing", {"a": np.float32(1.5), "b": np.arange(3)})
        w.add_metadata("handover_studio.scenario", {"participant": "p1", "height": "1.5"})
    with Recording.open(p) as rec:
        assert rec.roles[ROLE_JOINTS] == TOPIC_JOINTS and rec.roles[ROLE_GT_JOINTS] == TOPIC_GT_JOINTS
        assert rec.roles[ROLE_KEYPOINTS] == TOPIC_KEYPOINTS
        assert rec.roles[ROLE_GT_BOX] == TOPIC_GT_BOX and rec.roles[ROLE_GT_OBJECT] == TOPIC_GT_OBJECT
        js = rec.message(TOPIC_JOINTS, 0)[1]
        assert js.names == names
        np.testing.assert_array_equal(js.position, q)
        np.testing.assert_array_equal(js.velocity, q * 2)
        assert rec.message(TOPIC_GT_JOINTS, 0)[1].velocity is None
        k = rec.message(TOPIC_KEYPOINTS, 0)[1]
        assert k.names == BLAZEPOSE_33
        np.testing.assert_array_equal(k.xy, kp.xy)
        np.testing.assert_array_equal(k.confidence, kp.confidence)
        assert rec.message(TOPIC_GT_BOX, 0)[1] == box
        assert rec.message("/some/other", 0)[1] == {"a": 1.5, "b": [0, 1, 2]}
        assert rec.metadata["handover_studio.scenario"] == {"participant": "p1", "height": "1.5"}
        f = rec.at(T0)
        assert f.keypoints is not None and f.joints is not None
        assert f.extras[ROLE_GT_BOX] == box and f.extras[ROLE_GT_OBJECT]["name"] == "cup"
        assert f.extras[ROLE_GT_JOINTS].names == names


@pytest.mark.parametrize("profile", PROFILES)
def test_full_frame_with_roles_detected(tmp_path: Path, profile: str) -> None:
    p = tmp_path / "full.mcap"
    with RecordingWriter(p, profile=profile) as w:
        w.write_compressed_image(TOPIC_COLOR, T0, RGB, format="png")
        w.write_camera_info(TOPIC_COLOR_INFO, T0, CAM)
        w.write_depth_mm(TOPIC_DEPTH, T0, DEPTH_MM / 1000.0)
        w.write_camera_info(TOPIC_DEPTH_INFO, T0, FISHEYE)
    with Recording.open(p) as rec:
        assert rec.roles == {
            ROLE_COLOR: TOPIC_COLOR,
            ROLE_DEPTH: TOPIC_DEPTH,
            ROLE_CAMERA_INFO: TOPIC_COLOR_INFO,
            "depth_camera_info": TOPIC_DEPTH_INFO,
        }
        f = rec.frame(0)
        assert f.color is not None
        np.testing.assert_array_equal(f.color, RGB)
        assert f.depth_m is not None and f.depth_m.dtype == np.float32
        np.testing.assert_allclose(f.depth_m, DEPTH_MM / 1000.0, atol=1e-6)
        assert f.camera is not None and f.camera.distortion_model == "plumb_bob"
        assert f.depth_camera is not None and f.depth_camera.distortion_model == "equidistant"
        schemas = {t.name: t.schema for t in rec.topics}
        if profile == "ros2":
            assert schemas[TOPIC_COLOR] == "sensor_msgs/msg/CompressedImage"
        else:
            assert schemas[TOPIC_COLOR] == "foxglove.CompressedImage"
            assert schemas[TOPIC_DEPTH] == "foxglove.RawImage"
            assert schemas[TOPIC_COLOR_INFO] == "foxglove.CameraCalibration"
            assert {t.encoding for t in rec.topics} == {
                "protobuf" if profile == "foxglove-protobuf" else "json"
            }


def test_ros2_files_decode_with_plain_mcap_ros2(tmp_path: Path) -> None:
    """What the writer produces is standard: mcap_ros2's own decoder reads it (so Foxglove/ROS tools do too)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    p = tmp_path / "std.mcap"
    with RecordingWriter(p) as w:
        w.write_image("/img", T0, RGB, encoding="rgb8", frame_id="cam")
        w.write_camera_info("/info", T0, CAM)
    with open(p, "rb") as f:
        msgs = {
            ch.topic: m
            for _, ch, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        }
    assert (
        msgs["/img"].encoding == "rgb8" and msgs["/img"].width == 16 and msgs["/img"].header.frame_id == "cam"
    )
    assert list(msgs["/info"].k) == list(CAM.K.ravel())


def test_foxglove_protobuf_schema_matches_published_field_numbers() -> None:
    """The hand-written descriptors carry Foxglove's published field numbers (checked against
    foxglove-schemas-protobuf 0.4.0; e.g. CompressedImage: timestamp=1, data=2, format=3, frame_id=4)."""
    from google.protobuf import descriptor_pb2

    from app.recording.decoders.foxglove import file_descriptor_set

    fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set("foxglove.CompressedImage"))
    msg = next(m for f in fds.file for m in f.message_type if m.name == "CompressedImage")
    assert {f.name: f.number for f in msg.field} == {"timestamp": 1, "data": 2, "format": 3, "frame_id": 4}
    fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set("foxglove.CameraCalibration"))
    msg = next(m for f in fds.file for m in f.message_type if m.name == "CameraCalibration")
    assert {f.name: f.number for f in msg.field}["frame_id"] == 9 and {f.name: f.number for f in msg.field}[
        "K"
    ] == 6


@pytest.mark.parametrize("profile", PROFILES)
def test_encoded_image_returns_the_recorded_bytes(tmp_path: Path, profile: str) -> None:
    p = tmp_path / "e.mcap"
    jpeg = cv2.imencode(".jpg", RGB[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()
    with RecordingWriter(p, profile=profile) as w:
        w.write_compressed_image("/jpeg", T0, jpeg, format="jpeg")
        w.write_image("/raw", T0, RGB, encoding="rgb8")
        w.write_camera_info("/info", T0, CAM)
    with Recording.open(p) as rec:
        t, fmt, data = rec.encoded_image("/jpeg", 0) or (0, "", b"")
        assert (t, fmt, data) == (T0, "jpeg", jpeg)
        assert rec.encoded_image("/raw", 0) is None
        assert rec.encoded_image("/info", 0) is None
        with pytest.raises(IndexError):
            rec.encoded_image("/jpeg", 1)
