"""The bounded fuzz test (tests/fuzz.py) and what it found.

Every target of the fuzz runs a fixed number of seeded cases (about 60 s in all on an idle 2-core
machine); each must succeed or be refused in one line. A longer campaign: ``python -m tests.fuzz --seed S
--seconds N``. The regression tests below pin each failure the fuzz found, with the seed and case that
found it, on a file built the same way.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from app.constants import TOPIC_COLOR
from app.recording import Recording, RecordingWriter
from app.recording.decoders.images import compressed_to_array, set_max_image_pixels
from app.recording.errors import DecodeError
from tests import fuzz

T0 = fuzz.T0


@pytest.fixture(autouse=True)
def _default_limit():  # noqa: ANN202
    set_max_image_pixels(None)
    yield
    set_max_image_pixels(None)


def _recording(path: Path, n: int = 4, compression: str = "none") -> bytes:
    rng = np.random.default_rng(3)
    with RecordingWriter(path, compression=compression, chunk_size=2048) as w:
        for i in range(n):
            w.write_compressed_image(
                TOPIC_COLOR, T0 + i * 1000, rng.integers(0, 255, (16, 16, 3), np.uint8), format="png"
            )
    return path.read_bytes()


# --------------------------------------------------------------------------------------------------
# The bounded fuzz: a fixed number of cases per target under one seed (reproducible case by case with
# the command each failure prints): 6350 cases, about 40 s of CPU in this process, plus 12 through the
# installed command; about 60 s in all on an idle 2-core machine. Counts follow each target's cost.

SUITE_SEED = 0
SUITE_CASES = {
    "decoders": 1500,
    "reader": 600,
    "info": 500,
    "track": 250,
    "label-parsers": 1500,
    "labels-import": 400,
    "labels-show-export": 300,
    "eval": 400,
    "convert": 300,
    "import-video": 600,
}
SUITE_SUBPROCESS_CASES = (20, 21)  # mutated cases (the first ones of a target are its inputs as they are)


@pytest.fixture(scope="module")
def fuzzer(tmp_path_factory: pytest.TempPathFactory) -> fuzz.Fuzzer:
    return fuzz.Fuzzer(tmp_path_factory.mktemp("fuzz"), SUITE_SEED)


def test_the_suite_fuzzes_every_target() -> None:
    assert set(SUITE_CASES) == set(fuzz.TARGETS)


@pytest.mark.slow
@pytest.mark.parametrize("target", list(SUITE_CASES))
def test_seeded_cases_succeed_or_are_refused_in_one_line(fuzzer: fuzz.Fuzzer, target: str) -> None:
    results = fuzzer.run([target], cases=SUITE_CASES[target])
    assert len(results) == SUITE_CASES[target]
    assert not fuzz.failures(results, SUITE_SEED), "\n" + fuzz.failures(results, SUITE_SEED)
    # the mutations reach the code that refuses them, and some inputs still get through
    kinds = {r.outcome.kind for r in results}
    assert fuzz.OK in kinds and (fuzz.REFUSED in kinds or target == "info"), fuzz.table(results)


@pytest.mark.slow
@pytest.mark.parametrize("target", fuzz.SUBPROCESS_TARGETS)
def test_seeded_cases_through_the_installed_command(fuzzer: fuzz.Fuzzer, target: str) -> None:
    """No signal, no traceback, no stray C-library line breaks the one-line promise outside Python either."""
    results = [fuzzer.case(target, i, via_subprocess=True) for i in SUITE_SUBPROCESS_CASES]
    assert not fuzz.failures(results, SUITE_SEED), "\n" + fuzz.failures(results, SUITE_SEED)


def _one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    capsys.readouterr()
    rc = main(argv)
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert rc == 2 and len(lines) == 1 and fuzz.SAFETY_NET not in lines[0], err
    return lines[0]


# --------------------------------------------------------------------------------------------------
# Found by the fuzz


def test_a_chunk_whose_records_length_is_2_64_is_skipped_not_read(tmp_path: Path) -> None:
    """seed 0, track #17: ``os.pread`` was asked for 2**64 - 1 bytes (OverflowError; 2**31 would have
    allocated 2 GB). The chunk is now a problem of the recording, and reads are held to the file's size."""
    data = bytearray(_recording(tmp_path / "a.mcap"))
    chunk = next(pos for pos, op, _ in fuzz.mcap_records(bytes(data)) if op == fuzz.OP_CHUNK)
    lay = fuzz._chunk_layout(bytes(data), chunk)
    struct.pack_into("<Q", data, lay["records_length"], 2**64 - 1)
    p = tmp_path / "b.mcap"
    p.write_bytes(bytes(data[: len(data) - 40]))  # no footer: indexed by scanning
    with Recording.open(p) as rec:
        assert any("run past the chunk" in x for x in rec.problems), rec.problems


@pytest.mark.parametrize("field_at", [0, 2, 4])
def test_a_schema_record_whose_strings_do_not_parse_is_skipped(tmp_path: Path, field_at: int) -> None:
    """seed 0, info #29, #43, reader #30, #33, #34: a schema or channel record whose string lengths point past
    its end or into bytes that are not UTF-8 raised EndOfFile / UnicodeDecodeError out of the index."""
    data = bytearray(_recording(tmp_path / "a.mcap"))
    recs = fuzz.mcap_records(bytes(data))
    schema = next(pos for pos, op, _ in recs if op == fuzz.OP_SCHEMA)
    struct.pack_into("<I", data, schema + 9 + field_at, 0xFFFFFF if field_at else 0)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bytes(data[: len(data) - 40]))
    with Recording.open(cut) as rec:
        assert any("unreadable" in x and "skipped" in x for x in rec.problems), rec.problems
    assert main(["info", str(cut)]) == 0


def test_a_png_chunk_longer_than_the_image_is_refused_before_opencv() -> None:
    """seed 0, decoders #55: an IDAT declaring 2**31 - 1 bytes made OpenCV allocate 2 GB and spend 20 s."""
    ok, buf = cv2.imencode(".png", (np.arange(24 * 32, dtype=np.uint16).reshape(24, 32) * 50))
    data = bytearray(buf.tobytes())
    assert data[37:41] == b"IDAT"
    struct.pack_into(">I", data, 33, 2**31 - 1)
    with pytest.raises(DecodeError, match=r"'IDAT' chunk at offset 33 declares 2147483647 bytes, more than"):
        compressed_to_array("png", bytes(data))


def test_a_broken_ros2_schema_prints_nothing_of_its_own(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """seed 0, labels-show-export #58: mcap_ros2's parser printed "Error with: ..." on stderr before the
    command's own error line."""
    from app.recording.writer import ros2_msgdef

    p = tmp_path / "s.mcap"
    schema = ros2_msgdef("sensor_msgs/msg/CompressedImage").replace("string format", "string", 1)
    with RecordingWriter(p) as w:
        w.write_raw(TOPIC_COLOR, T0, b"\x00\x01\x00\x00", schema_name="sensor_msgs/msg/CompressedImage",
                    schema_encoding="ros2msg", schema_data=schema.encode(), message_encoding="cdr")  # fmt: skip
    line = _one_line(["labels", "show", str(p)], capsys)
    assert "no colour" in line or "cannot be parsed" in line, line
    capsys.readouterr()
    assert main(["info", str(p)]) == 0
    out, err = capsys.readouterr()
    assert "Error with" not in err and "cannot be parsed" in out


_ROT45 = [[0.5**0.5, -(0.5**0.5), 0.0], [0.5**0.5, 0.5**0.5, 0.0], [0.0, 0.0, 1.0]]


@pytest.mark.parametrize(
    ("rvec", "tvec", "expect"),
    [
        (
            [[1.0, 1e308, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            [0.0, 0.0, 1.0],
            "extrinsics rvec is not a rotation",
        ),
        (_ROT45, [1.3e308, 1.3e308, 0.0], "extrinsics tvec is too large"),
    ],
)
def test_calibration_extrinsics_that_overflow_are_refused_without_a_runtime_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], rvec: list, tvec: list, expect: str
) -> None:
    """seed 0, import-video #153: an rvec entry of 1e308 overflowed ``R @ R.T``; the RuntimeWarning (two
    lines with the source line) reached stderr before the refusal."""
    import json
    import warnings

    (tmp_path / "img").mkdir()
    for i in range(2):
        cv2.imwrite(str(tmp_path / "img" / f"{i + 1:04d}.jpg"), np.full((24, 32, 3), 40 * i, np.uint8))
    calib = {"K_rgb": [[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]], "image_width": 32, "image_height": 24,
             "extrinsics_rgb": {"rvec": rvec, "tvec": tvec}}  # fmt: skip
    (tmp_path / "c.json").write_text(json.dumps(calib))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        line = _one_line(
            [
                "import-video",
                str(tmp_path / "img"),
                "--out",
                str(tmp_path / "o.mcap"),
                "--calib",
                str(tmp_path / "c.json"),
            ],
            capsys,
        )
    assert expect in line
    assert not (tmp_path / "o.mcap").exists()


@pytest.mark.parametrize(
    "fields",
    [{"confidence": [0.9, [0.9]]}, {"confidence": "high"}, {"xyz_m": [[1, 2, 3], [4, 5]]}, {"xyz_m": "x"}],
)
def test_keypoints_whose_confidence_or_xyz_do_not_parse_are_one_decode_error(
    tmp_path: Path, fields: dict
) -> None:
    """seed 1, track #80: a keypoints message whose confidence held a list raised ValueError out of the reader."""
    from app.constants import SCHEMA_KEYPOINTS
    from app.recording import RecordingError

    p = tmp_path / "k.mcap"
    with RecordingWriter(p) as w:
        w.write_json(
            "/keypoints", T0, SCHEMA_KEYPOINTS, {"names": ["a", "b"], "x": [1, 2], "y": [3, 4], **fields}
        )
    with (
        Recording.open(p) as rec,
        pytest.raises(RecordingError, match=r"\[topic /keypoints\].*handover_studio"),
    ):
        rec.message("/keypoints", 0)


def test_a_colour_frame_of_another_size_is_skipped_by_track(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """seed 4, track #59: a JPEG whose SOF said 40x4096 in the middle of a 64x48 recording reached the
    optical flow, whose pyramids must match in size: an OpenCV assertion, the CLI's internal error."""
    p = tmp_path / "sizes.mcap"
    rng = np.random.default_rng(5)
    with RecordingWriter(p) as w:
        for i, (h, wd) in enumerate(((48, 64), (48, 64), (24, 32), (48, 64))):
            img = rng.integers(0, 255, (h, wd, 3), np.uint8)
            w.write_compressed_image(TOPIC_COLOR, T0 + i * 33_333_333, img, format="png")
    out = tmp_path / "o"
    args = ["--init-box", "10,10,20,20", "--detector", "none", "--keypoints", "none", "--matcher", "ncc"]
    with caplog.at_level("WARNING"):
        assert main(["track", str(p), "--out", str(out), *args]) == 0
    assert (out / "boxes.txt").read_text().splitlines()[2] == "0,0,0,0"
    assert any("frame 2 is 32x24, the first colour frame 64x48" in r.getMessage() for r in caplog.records)


def test_a_message_index_pointing_out_of_its_chunk_is_a_recording_error(tmp_path: Path) -> None:
    """seed 0, eval #296: a message index entry whose offset was 2**39 reached struct.unpack_from (an
    internal error of every command). The index comes from the file: its offset, and the length of the
    record it points at, are held to the chunk."""
    from app.recording import RecordingError

    p = tmp_path / "r.mcap"
    data = bytearray(_recording(p, n=2, compression="zstd"))
    indexes = [pos for pos, op, _ in fuzz.mcap_records(bytes(data)) if op == 0x07]  # MessageIndex
    assert indexes
    # opcode, length, channel id, the entries' byte length, then (log time, offset) per message
    struct.pack_into("<Q", data, indexes[0] + 9 + 2 + 4 + 8, 2**39)
    p.write_bytes(bytes(data))
    with Recording.open(p) as rec, pytest.raises(RecordingError, match="past the chunk's"):
        rec.message(TOPIC_COLOR, 0)


def test_a_calibration_integer_past_float_range_is_refused(tmp_path: Path) -> None:
    """seed 0, import-video #215: a K entry of 10**23 written as a JSON integer raised OverflowError."""
    from app.recording import RecordingError
    from app.recording.calibration import load_calibration

    p = tmp_path / "calib.json"
    p.write_text('{"width": 64, "height": 48, "K": [[1' + "0" * 400 + ", 0, 32], [0, 500, 24], [0, 0, 1]]}")
    with pytest.raises(RecordingError, match="calibration K holds a number too large for a float"):
        load_calibration(p)
