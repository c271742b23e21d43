"""Random access: at(t) at the boundaries, frame(i), roles, the byte-bounded cache and the index paths."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.constants import (
    ROLE_CAMERA_INFO,
    ROLE_COLOR,
    ROLE_DEPTH,
    ROLE_JOINTS,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_JOINTS,
)
from app.lru import ByteLRU
from app.recording import Recording, RecordingError, RecordingWriter
from app.recording.index import McapIndex
from pipelines.common.types import CameraModel, JointState

T0 = 5_000_000_000
DT = 100_000_000  # colour every 100 ms
N = 20
CAM = CameraModel(8, 6, np.array([[5.0, 0, 4], [0, 5.0, 3], [0, 0, 1]]))


def _color(i: int) -> np.ndarray:
    return np.full((6, 8, 3), i * 10 % 256, np.uint8)


def _write(path: Path, *, chunk_size: int = 1 << 20, compression: str = "zstd") -> Path:
    """Colour at T0 + i*DT (PNG, value 10*i), joints at T0 + i*DT + 50 ms (position i), camera info once at T0 + 250 ms."""
    with RecordingWriter(path, chunk_size=chunk_size, compression=compression) as w:
        for i in range(N):
            t = T0 + i * DT
            w.write_compressed_image(TOPIC_COLOR, t, _color(i), format="png")
            w.write_joint_state(TOPIC_JOINTS, t + DT // 2, JointState(("q",), np.array([float(i)])))
            if i == 2:
                w.write_camera_info(TOPIC_COLOR_INFO, T0 + 250_000_000, CAM)
    return path


@pytest.fixture()
def rec(tmp_path: Path) -> Iterator[Recording]:
    r = Recording.open(_write(tmp_path / "a.mcap", chunk_size=512))
    yield r
    r.close()


def test_topics_timeline_and_counts(rec: Recording) -> None:
    assert len(rec) == N
    np.testing.assert_array_equal(rec.timeline_ns, T0 + np.arange(N) * DT)
    info = {t.name: t for t in rec.topics}
    assert info[TOPIC_COLOR].message_count == N and info[TOPIC_COLOR].role == ROLE_COLOR
    assert info[TOPIC_COLOR].rate_hz == pytest.approx(10.0)
    assert info[TOPIC_COLOR].start_ns == T0 and info[TOPIC_COLOR].end_ns == T0 + (N - 1) * DT
    assert info[TOPIC_COLOR_INFO].message_count == 1 and info[TOPIC_COLOR_INFO].rate_hz == 0.0
    assert rec.duration_s == pytest.approx(((N - 1) * DT + DT // 2) * 1e-9)
    assert rec.indexed_by == "summary" and not rec.problems
    assert len(rec._index.chunks) > 5  # small chunks: the index really spans many chunks


def test_at_before_first_message_gives_none_per_stream(rec: Recording) -> None:
    f = rec.at(T0 - 1)
    assert f.index == -1 and f.color is None and f.joints is None and f.camera is None
    f = rec.at(T0)  # exactly the first colour: colour yes, joints (first at +50 ms) not yet
    assert f.index == 0 and f.color is not None and int(f.color[0, 0, 0]) == 0
    assert f.joints is None and f.camera is None


def test_at_exact_and_between(rec: Recording) -> None:
    f = rec.at(T0 + 3 * DT)  # exactly colour 3; joints 2 (at 2.5 DT); camera info (at 2.5 DT)
    assert f.index == 3 and f.color is not None and int(f.color[0, 0, 0]) == 30
    assert f.joints is not None and f.joints.position[0] == 2.0
    assert f.camera is not None and f.camera.width == 8
    f = rec.at(T0 + 3 * DT + DT // 2)  # exactly joints 3, between colours 3 and 4
    assert f.index == 3 and f.color is not None and int(f.color[0, 0, 0]) == 30
    assert f.joints is not None and f.joints.position[0] == 3.0
    f = rec.at(T0 + 3 * DT + DT // 2 - 1)  # one ns before joints 3
    assert f.joints is not None and f.joints.position[0] == 2.0
    f = rec.at(T0 + 250_000_000 - 1)  # one ns before the only camera info
    assert f.camera is None and f.joints is not None and f.joints.position[0] == 1.0
    f = rec.at(10**18)  # far after the end: the last of everything
    assert f.joints is not None
    assert f.index == N - 1 and f.joints.position[0] == N - 1 and f.camera is not None
    assert f.t_ns == 10**18


def test_frame_i_uses_timeline(rec: Recording) -> None:
    for i in (0, 7, N - 1, -1):
        f = rec.frame(i)
        k = i % N
        assert f.index == k and f.t_ns == T0 + k * DT
        assert f.color is not None and int(f.color[0, 0, 0]) == k * 10
        assert (f.joints is None) if k == 0 else (f.joints is not None and f.joints.position[0] == k - 1)
    with pytest.raises(IndexError):
        rec.frame(N)


def test_messages_by_role_in_order(rec: Recording) -> None:
    got = list(rec.messages(ROLE_JOINTS))
    assert [t for t, _ in got] == [T0 + i * DT + DT // 2 for i in range(N)]
    assert [j.position[0] for _, j in got] == list(range(N))
    with pytest.raises(RecordingError, match="no topic plays role 'depth'"):
        list(rec.messages(ROLE_DEPTH))


def test_equal_timestamps_keep_file_order(tmp_path: Path) -> None:
    p = tmp_path / "eq.mcap"
    with RecordingWriter(p) as w:
        for k in range(3):
            w.write_joint_state(TOPIC_JOINTS, T0, JointState(("q",), np.array([float(k)])))
    with Recording.open(p) as r:
        assert [j.position[0] for _, j in r.messages(ROLE_JOINTS)] == [0.0, 1.0, 2.0]
        joints = r.at(T0).joints
        assert joints is not None and joints.position[0] == 2.0  # "latest at or before": the last one written


def test_role_overrides(tmp_path: Path) -> None:
    p = tmp_path / "two.mcap"
    with RecordingWriter(p) as w:
        for i in range(3):
            w.write_compressed_image("/cam_a/image/compressed", T0 + i, _color(1), format="png")
            w.write_compressed_image("/cam_b/color/compressed", T0 + i, _color(2), format="png")
            w.write_joint_state(TOPIC_JOINTS, T0 + i, JointState(("q",), np.zeros(1)))
    with Recording.open(p) as r:
        assert r.roles[ROLE_COLOR] == "/cam_b/color/compressed"  # "color" in the name wins
    with Recording.open(p, roles={ROLE_COLOR: "/cam_a/image/compressed", ROLE_JOINTS: ""}) as r:
        assert r.roles == {ROLE_COLOR: "/cam_a/image/compressed"}
        color = r.frame(0).color
        assert color is not None and int(color[0, 0, 0]) == 10 and r.frame(0).joints is None
    with pytest.raises(RecordingError, match="not in the recording"):
        Recording.open(p, roles={ROLE_COLOR: "/nope"})
    with pytest.raises(RecordingError, match="role 'camera_info' needs camera_info"):
        Recording.open(p, roles={ROLE_CAMERA_INFO: TOPIC_JOINTS})
    with pytest.raises(RecordingError, match="unknown role"):
        Recording.open(p, roles={"colour": "/cam_a/image/compressed"})


def test_cache_is_bounded_in_bytes(tmp_path: Path) -> None:
    p = tmp_path / "big.mcap"
    rng = np.random.default_rng(0)
    with RecordingWriter(p, chunk_size=64 << 10) as w:
        for i in range(40):
            w.write_image(
                "/camera/color/image_raw",
                T0 + i,
                rng.integers(0, 255, (64, 64, 3), np.uint8),
                encoding="rgb8",
            )
    budget = 200_000  # decoded frames are 12 KiB each
    with Recording.open(p, cache_bytes=budget) as r:
        for i in range(40):
            r.frame(i)
            assert r.cache_nbytes <= budget - budget // 8
        assert r._cache.nbytes > 0 and len(r._cache) < 40
        assert r._index._chunk_cache.nbytes <= budget // 8
        a = r.frame(39).color
        assert r.frame(39).color is a  # a hit returns the cached array


def test_byte_lru_evicts_least_recent() -> None:
    c = ByteLRU(100)
    c.put("a", b"", 40)
    c.put("b", b"", 40)
    assert c.get("a") == b""  # a is now most recent
    c.put("c", b"", 40)  # evicts b
    assert c.get("b") is None and c.get("a") == b"" and c.get("c") == b""
    c.put("huge", b"", 1000)  # larger than the bound: not kept, nothing evicted
    assert c.get("huge") is None and c.nbytes == 80


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_scan_index_matches_summary_index(tmp_path: Path, compression: str) -> None:
    p = _write(tmp_path / f"{compression}.mcap", chunk_size=512, compression=compression)
    a = McapIndex(p)
    data = p.read_bytes()
    cut = tmp_path / "nofooter.mcap"
    cut.write_bytes(data[: len(data) - 8])  # no trailing magic: the reader must scan
    b = McapIndex(cut)
    assert a.indexed_by == "summary" and b.indexed_by == "scan"
    for cid, ci in a.index.items():
        cj = b.index[cid]
        np.testing.assert_array_equal(ci.log_time_ns, cj.log_time_ns)
        for i in range(len(ci)):
            assert a.message_data(cid, i) == b.message_data(cid, i)
    a.close()
    b.close()


def test_unchunked_file(tmp_path: Path) -> None:
    """Files written without chunks (some recorders do) are indexed by a scan of top-level messages."""
    from mcap.writer import Writer

    p = tmp_path / "flat.mcap"
    with open(p, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        sid = w.register_schema("handover_studio.ObjectBox", "jsonschema", b"{}")
        cid = w.register_channel("/handover/gt/object_box", "json", sid)
        for i in range(5):
            w.add_message(cid, T0 + i, b'{"box_xywh": [%d, 0, 1, 1]}' % i, T0 + i)
        w.finish()
    with Recording.open(p) as r:
        assert len(r) == 5
        assert [m["box_xywh"][0] for _, m in r.messages("gt_box")] == [0, 1, 2, 3, 4]
        assert r.at(T0 + 2).extras["gt_box"]["box_xywh"][0] == 2


@pytest.mark.parametrize("variant", ["no_message_index", "no_repeated_channels", "no_repeated_schemas"])
def test_sparse_summaries(tmp_path: Path, variant: str) -> None:
    """Writers may leave message indexes, channels or schemas out of the summary; the chunks have them."""
    from mcap.writer import IndexType, Writer

    p = tmp_path / f"{variant}.mcap"
    variant_kwargs: dict[str, dict[str, Any]] = {
        "no_message_index": {"index_types": IndexType.CHUNK},
        "no_repeated_channels": {"repeat_channels": False},
        "no_repeated_schemas": {"repeat_schemas": False},
    }
    kwargs = variant_kwargs[variant]
    with open(p, "wb") as f:
        w = Writer(f, chunk_size=256, **kwargs)
        w.start()
        sid = w.register_schema("handover_studio.ObjectBox", "jsonschema", b"{}")
        cid = w.register_channel("/handover/gt/object_box", "json", sid)
        for i in range(30):
            w.add_message(cid, T0 + i, b'{"box_xywh": [%d, 0, 1, 1], "pad": "%s"}' % (i, b"x" * 40), T0 + i)
        w.finish()
    with Recording.open(p) as r:
        assert r.indexed_by == "summary" and len(r._index.chunks) > 3
        assert r.topic("/handover/gt/object_box").schema == "handover_studio.ObjectBox"
        assert [m["box_xywh"][0] for _, m in r.messages("gt_box")] == list(range(30))


def test_index_reads_no_chunk_and_stays_small(tmp_path: Path) -> None:
    """Indexing uses the summary and the message indexes only: no chunk is decompressed, and the index
    costs 20 bytes a message (time, chunk, offset) whatever the message size."""
    p = _write(tmp_path / "idx.mcap", chunk_size=512)
    idx = McapIndex(p)
    assert idx.indexed_by == "summary" and len(idx.chunks) > 5
    assert len(idx._chunk_cache) == 0 and idx._chunk_cache.misses == 0
    n = sum(len(ci) for ci in idx.index.values())
    nbytes = sum(ci.log_time_ns.nbytes + ci.chunk.nbytes + ci.offset.nbytes for ci in idx.index.values())
    assert nbytes == 20 * n
    idx.close()


def test_closed_recording_says_so(tmp_path: Path) -> None:
    r = Recording.open(_write(tmp_path / "c.mcap"))
    r.close()
    r.close()  # idempotent
    with pytest.raises(RecordingError, match="recording is closed"):
        r.message(TOPIC_COLOR, 0)
