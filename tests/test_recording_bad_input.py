"""Bad input: each gives one clear RecordingError naming file, topic and problem; the rest stays usable."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.constants import ROLE_COLOR, ROLE_DEPTH, TOPIC_COLOR, TOPIC_DEPTH, TOPIC_JOINTS
from app.recording import Recording, RecordingError, RecordingWriter
from pipelines.common.types import Frame, JointState

T0 = 1_000_000_000
N = 30


def _good(path: Path, chunk_size: int = 2048) -> Path:
    rng = np.random.default_rng(1)
    with RecordingWriter(path, chunk_size=chunk_size) as w:
        for i in range(N):
            img = rng.integers(0, 255, (16, 16, 3), np.uint8)
            img[0, 0, 0] = i
            w.write_compressed_image(TOPIC_COLOR, T0 + i * 1000, img, format="png")
            w.write_joint_state(TOPIC_JOINTS, T0 + i * 1000, JointState(("q",), np.array([float(i)])))
    return path


def _color(frame: Frame) -> np.ndarray:
    assert frame.color is not None
    return frame.color


def _header(t: int = 0) -> dict:
    return {"stamp": {"sec": 0, "nanosec": t}, "frame_id": ""}


def test_missing_path() -> None:
    with pytest.raises(RecordingError, match=r"/no/such/rec\.mcap: no such file") as e:
        Recording.open("/no/such/rec.mcap")
    assert e.value.path == Path("/no/such/rec.mcap") and e.value.topic is None


def test_directory(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    with pytest.raises(RecordingError, match="is a directory.*ROS 2 bag folder"):
        Recording.open(tmp_path / "bag")


@pytest.mark.parametrize(
    "content,match",
    [
        (b"", "file is empty"),
        (b"hello, this is text and not a recording\n" * 10, "not an MCAP file"),
        (b"#ROSBAG V2.0\n" + b"\0" * 100, "a ROS 1 bag"),
        (b"\x89MCAP0\r", "not an MCAP file"),  # shorter than the magic
    ],
)
def test_not_an_mcap(tmp_path: Path, content: bytes, match: str) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    with pytest.raises(RecordingError, match=match) as e:
        Recording.open(p)
    assert str(p) in str(e.value)


def test_unreadable_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = _good(tmp_path / "locked.mcap")
    if os.geteuid() == 0:  # root reads through chmod 000: make the open itself fail as it would for a user
        real_open = os.open

        def deny(path: object, *a: object, **k: object) -> int:
            if Path(str(path)) == p:
                raise PermissionError(13, "Permission denied", str(path))
            return real_open(path, *a, **k)  # type: ignore[arg-type]

        monkeypatch.setattr(os, "open", deny)
    else:
        p.chmod(0)
    with pytest.raises(RecordingError, match="permission denied"):
        Recording.open(p)


@pytest.mark.parametrize("fraction", [0.35, 0.6, 0.97])
def test_truncated_file_opens_with_what_is_readable(tmp_path: Path, fraction: float) -> None:
    full = _good(tmp_path / "full.mcap")
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with Recording.open(cut) as rec:
        assert rec.indexed_by == "scan"
        assert any("truncated" in p or "no footer" in p for p in rec.problems)
        assert 0 < len(rec) <= N
        if fraction < 0.9:
            assert len(rec) < N
        for i in range(len(rec)):  # every frame that survived decodes, with its own content
            f = rec.frame(i)
            assert f.color is not None
            assert int(f.color[0, 0, 0]) == i
            assert f.joints is not None
    # and `info` reports the problem instead of failing
    assert main(["info", str(cut)]) == 0


def test_corrupt_chunk_spoils_only_its_messages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = _good(tmp_path / "c.mcap", chunk_size=1024)
    rec0 = Recording.open(p)
    chunks = rec0._index.chunks
    assert len(chunks) >= 4
    victim = chunks[len(chunks) // 2]
    ci = rec0._index.index[rec0._channel_of[TOPIC_COLOR]]
    bad_frames = {i for i in range(N) if ci.chunk[i] == len(chunks) // 2}
    rec0.close()
    assert bad_frames
    data = bytearray(p.read_bytes())
    mid = victim.data_offset + victim.data_length // 2
    data[mid : mid + 16] = bytes(16)  # zero 16 bytes inside the compressed records
    p.write_bytes(bytes(data))

    with Recording.open(p) as rec:
        assert rec.indexed_by == "summary" and len(rec) == N
        bad = min(bad_frames)
        with pytest.raises(RecordingError, match="corrupt") as e:
            rec.frame(bad)  # strict mode (tests): the error is raised ...
        assert e.value.topic in (TOPIC_COLOR, TOPIC_JOINTS) and str(p) in str(e.value)
        good = next(i for i in range(N) if i not in bad_frames and i - 1 not in bad_frames)
        assert int(_color(rec.frame(good))[0, 0, 0]) == good  # ... and the other frames still read

    monkeypatch.setenv("HANDOVER_STUDIO_STRICT", "0")
    with Recording.open(p) as rec:
        f = rec.frame(bad)  # replay mode: the frame comes back without the broken streams
        assert f.color is None and "corrupt" in f.extras["errors"][ROLE_COLOR]
        assert len(rec.errors) >= 1
        ok = [i for i in range(N) if rec.frame(i).color is not None]
        assert len(ok) >= N - len(bad_frames) - 1


def test_corrupt_summary_falls_back_to_scan(tmp_path: Path) -> None:
    p = _good(tmp_path / "s.mcap")
    data = bytearray(p.read_bytes())
    # the footer's summary_start points into the summary; send it into the middle of a chunk
    footer = len(data) - 8 - 29
    data[footer + 9 : footer + 17] = (len(data) // 3).to_bytes(8, "little")
    p.write_bytes(bytes(data))
    with Recording.open(p) as rec:
        assert rec.indexed_by == "scan" and len(rec) == N
        assert any("summary unreadable" in x for x in rec.problems)
        assert int(_color(rec.frame(N - 1))[0, 0, 0]) == N - 1


@pytest.mark.parametrize(
    "fields,problem",
    [
        (
            {"height": 4, "width": 5, "encoding": "rgb8", "step": 15, "data": bytes(59)},
            "needs 60 bytes, message has 59",
        ),
        (
            {"height": 4, "width": 5, "encoding": "rgb8", "step": 12, "data": bytes(48)},
            r"needs step >= 15 bytes, message has step 12",
        ),
        (
            {"height": 4, "width": 5, "encoding": "16UC1", "step": 10, "data": bytes(80)},
            "needs 40 bytes, message has 80",
        ),
        (
            {"height": 4, "width": 5, "encoding": "yuv422_yuy2", "step": 10, "data": bytes(40)},
            "unsupported image encoding 'yuv422_yuy2'",
        ),
        ({"height": 0, "width": 5, "encoding": "mono8", "step": 5, "data": b""}, "image size 5x0 is empty"),
    ],
)
def test_image_whose_encoding_size_step_disagree(tmp_path: Path, fields: dict, problem: str) -> None:
    p = tmp_path / "bad_image.mcap"
    with RecordingWriter(p) as w:
        w.write_image(
            TOPIC_COLOR.removesuffix("/compressed"), T0, np.zeros((4, 5, 3), np.uint8), encoding="rgb8"
        )
        w.write_ros2(
            TOPIC_COLOR.removesuffix("/compressed"),
            T0 + 10,
            "sensor_msgs/msg/Image",
            {"header": _header(), "is_bigendian": 0, **fields},
        )
        w.write_image(
            TOPIC_COLOR.removesuffix("/compressed"), T0 + 20, np.ones((4, 5, 3), np.uint8), encoding="rgb8"
        )
        w.write_joint_state(TOPIC_JOINTS, T0 + 10, JointState(("q",), np.array([7.0])))
    with Recording.open(p) as rec:
        with pytest.raises(RecordingError, match=problem) as e:
            rec.frame(1)
        assert (
            e.value.topic == "/camera/color/image_raw"
            and "message 1" in str(e.value)
            and str(p) in str(e.value)
        )
        assert _color(rec.frame(2))[0, 0, 0] == 1 and _color(rec.frame(0))[0, 0, 0] == 0  # neighbours fine
        assert rec.message(TOPIC_JOINTS, 0)[1].position[0] == 7.0  # other topics fine


def test_corrupt_jpeg(tmp_path: Path) -> None:
    p = tmp_path / "jpeg.mcap"
    with RecordingWriter(p) as w:
        w.write_compressed_image(TOPIC_COLOR, T0, b"\xff\xd8 not really a jpeg", format="jpeg")
        w.write_compressed_image(TOPIC_COLOR, T0 + 1, np.zeros((8, 8, 3), np.uint8), format="jpeg")
    with Recording.open(p) as rec:
        with pytest.raises(RecordingError, match=r"cannot decode jpeg image \(20 bytes") as e:
            rec.frame(0)
        assert e.value.topic == TOPIC_COLOR
        assert _color(rec.frame(1)).shape == (8, 8, 3)


def test_depth_of_wrong_type(tmp_path: Path) -> None:
    p = tmp_path / "depth.mcap"
    with RecordingWriter(p) as w:
        w.write_compressed_image(TOPIC_COLOR, T0, np.zeros((4, 4, 3), np.uint8), format="png")
        w.write_image(
            TOPIC_DEPTH, T0, np.zeros((4, 4, 3), np.uint8), encoding="rgb8"
        )  # colour on the depth topic
        w.write_image("/camera/depth/mono", T0, np.zeros((4, 4), np.uint8), encoding="mono8")
    with Recording.open(p) as rec:
        assert rec.roles[ROLE_DEPTH] == TOPIC_DEPTH
        with pytest.raises(
            RecordingError, match=r"depth stream holds a uint8 image of shape \(4, 4, 3\)"
        ) as e:
            rec.frame(0)
        assert e.value.topic == TOPIC_DEPTH
    with (
        Recording.open(p, roles={ROLE_DEPTH: "/camera/depth/mono"}) as rec,
        pytest.raises(RecordingError, match="depth stream holds a uint8 image; expected 16UC1"),
    ):
        rec.frame(0)
    with Recording.open(p, roles={ROLE_DEPTH: ""}) as rec:
        assert _color(rec.frame(0)).shape == (4, 4, 3)


def test_unknown_schema_is_listed_and_skipped(tmp_path: Path) -> None:
    p = tmp_path / "unknown.mcap"
    with RecordingWriter(p) as w:
        w.write_raw(
            "/weird",
            T0,
            b"\x00\x01",
            schema_name="my_msgs/msg/Weird",
            schema_encoding="ros2msg",
            schema_data=b"int32 x\n",
            message_encoding="cdr",
        )
        w.write_raw(
            "/idl",
            T0,
            b"\x00",
            schema_name="sensor_msgs/msg/Image",
            schema_encoding="ros2idl",
            schema_data=b"module sensor_msgs {};",
            message_encoding="cdr",
        )
        w.write_raw(
            "/flat",
            T0,
            b"x",
            schema_name="x.Y",
            schema_encoding="flatbuffer",
            schema_data=b"",
            message_encoding="flatbuffer",
        )
        w.write_joint_state(TOPIC_JOINTS, T0, JointState(("q",), np.array([1.0])))
    with Recording.open(p) as rec:
        info = {t.name: t for t in rec.topics}
        assert info["/weird"].skip_reason and "my_msgs/msg/Weird" in info["/weird"].skip_reason
        assert info["/idl"].skip_reason is not None and info["/flat"].skip_reason is not None
        assert "ros2idl" in info["/idl"].skip_reason
        assert "flatbuffer" in info["/flat"].skip_reason
        assert all(info[t].role is None for t in ("/weird", "/idl", "/flat"))
        assert info[TOPIC_JOINTS].skip_reason is None
        joints = rec.at(T0).joints
        assert joints is not None and joints.position[0] == 1.0
        with pytest.raises(RecordingError, match="no decoder for schema 'my_msgs/msg/Weird'") as e:
            rec.message("/weird", 0)
        assert e.value.topic == "/weird"
        with pytest.raises(
            RecordingError, match="needs image messages; this is a topic that cannot be decoded"
        ):
            Recording.open(p, roles={ROLE_COLOR: "/weird"})


def test_truncated_cdr_payload(tmp_path: Path) -> None:
    p = tmp_path / "cdr.mcap"
    from app.recording.writer import ros2_msgdef

    with RecordingWriter(p) as w:
        w.write_raw(
            TOPIC_JOINTS,
            T0,
            b"\x00\x01\x00\x00\x05",
            schema_name="sensor_msgs/msg/JointState",
            schema_encoding="ros2msg",
            schema_data=ros2_msgdef("sensor_msgs/msg/JointState").encode(),
            message_encoding="cdr",
        )
    with (
        Recording.open(p) as rec,
        pytest.raises(RecordingError, match="does not decode as sensor_msgs/msg/JointState"),
    ):
        rec.frame(0)


def test_cli_prints_one_line_and_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "text.mcap"
    p.write_text("not an mcap")
    assert main(["info", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not an MCAP file" in err and str(p) in err
