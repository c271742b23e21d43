"""Images that declare more than they hold: every decoder reads the declared size first and refuses what is
over the pixel limit (one line naming file, topic, message index and size), and nothing is allocated.

The hostile recordings are built by :mod:`tests.hostile`; the CLI runs here measure each command's peak RSS
in its own process (a memory bound, not a timing), as ``python -m tests.measure_hostile_rss`` does.
"""

from __future__ import annotations

import logging
import resource
import struct
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from app.constants import ROLE_COLOR, TOPIC_COLOR, TOPIC_DEPTH
from app.recording import Recording, RecordingError, RecordingWriter
from app.recording.decoders import images
from app.recording.decoders.images import (
    DEFAULT_MAX_IMAGE_PIXELS,
    MAX_IMAGE_PIXELS_ENV,
    compressed_to_array,
    image_header,
    max_image_pixels,
    parse_pixel_count,
    raw_to_array,
    set_max_image_pixels,
)
from app.recording.errors import DecodeError, ImageSizeError, ImageTooLargeError
from pipelines.common.errors import HandoverStudioError
from tests import hostile
from tests.measure_hostile_rss import measure_cli, measure_serve

T0 = hostile.T0
RNG = np.random.default_rng(7)
IMG = RNG.integers(0, 255, (23, 37, 3), np.uint8)


@pytest.fixture(autouse=True)
def _default_limit(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    monkeypatch.delenv(MAX_IMAGE_PIXELS_ENV, raising=False)
    set_max_image_pixels(None)
    yield
    set_max_image_pixels(None)  # --max-image-pixels in an in-process main() sets it for the process


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return hostile.build_all(tmp_path_factory.mktemp("hostile"))


def _encode(ext: str, img: np.ndarray, params: list[int] | None = None) -> bytes:
    ok, buf = cv2.imencode(ext, img, params or [])
    assert ok
    return buf.tobytes()


# --------------------------------------------------------------------------------------------------
# The hostile recordings
# --------------------------------------------------------------------------------------------------


def test_the_fixtures_are_tiny_and_what_they_claim(fixtures: dict[str, Path]) -> None:
    for path in fixtures.values():
        assert path.stat().st_size < 2000, path
    # the PNG is a real, complete image (zstd shrinks its 2.6 MB of deflated zeros): at a small size the same
    # builder's output decodes to exactly what it declares
    small = cv2.imdecode(np.frombuffer(hostile.png_declaring(300, 200), np.uint8), cv2.IMREAD_UNCHANGED)
    assert small.shape == (200, 300, 3) and not small.any()
    depth = hostile.png_declaring(50, 40, bit_depth=16, color_type=0)
    assert compressed_to_array("16UC1; compressedDepth png", struct.pack("<iff", 0, 0, 0) + depth).shape == (
        40,
        50,
    )
    assert cv2.imdecode(np.frombuffer(hostile.jpeg_declaring(48, 32), np.uint8), cv2.IMREAD_COLOR).shape[
        :2
    ] == (
        32,
        48,
    )


@pytest.mark.parametrize("case", list(hostile.CASES))
def test_each_hostile_image_is_refused_with_one_line(fixtures: dict[str, Path], case: str) -> None:
    _, topic, size = hostile.CASES[case]
    path = fixtures[case]
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with Recording.open(path) as rec:
        with pytest.raises(ImageTooLargeError) as e:
            rec.frame(0)  # strict mode (the suite): the refusal is raised
        err = e.value
        assert isinstance(err, HandoverStudioError) and isinstance(err, RecordingError)
        assert (err.path, err.topic, err.index) == (path, topic, 0)
        assert f"{err.width}x{err.height}" == size and err.limit == DEFAULT_MAX_IMAGE_PIXELS
        text = str(err)
        assert "\n" not in text
        assert text.startswith(f"{path} [topic {topic}]: message 0 (t={T0} ns): ")
        assert f"declares {size} pixels" in text and "over the 40.0 MP limit; not decoded" in text
        if topic != TOPIC_DEPTH:  # a colour-or-depth guess at open met it first: `info` lists it
            assert rec.problems == [f"topic {topic}: {err.problem}"]
    # nothing near the declared size was allocated (the smallest case would be 900 MB as grey)
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mb < 200, grown_mb


def test_in_replay_the_frame_comes_back_without_the_image(
    fixtures: dict[str, Path], monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setenv("HANDOVER_STUDIO_STRICT", "0")
    with caplog.at_level(logging.WARNING), Recording.open(fixtures["png_30k"]) as rec:
        for _ in range(5):
            f = rec.frame(0)
            assert f.color is None
            assert "png image declares 30000x30000 pixels" in f.extras["errors"][ROLE_COLOR]
        assert len(rec.errors) == 1 and isinstance(rec.errors[0], ImageTooLargeError)
    # reported once (plus the note made at open), not once per visit
    said = [r.getMessage() for r in caplog.records if "30000x30000" in r.getMessage()]
    assert len(said) == 2, said


def test_the_recorded_bytes_are_not_passed_on_either(fixtures: dict[str, Path], tmp_path: Path) -> None:
    """The dashboard forwards a recorded JPEG to the browser undecoded: that path is held to the limit too."""
    with Recording.open(fixtures["jpeg_sof"]) as rec, pytest.raises(ImageTooLargeError, match="30000x30000"):
        rec.encoded_image(TOPIC_COLOR, 0)
    p = tmp_path / "ok.mcap"
    with RecordingWriter(p) as w:
        w.write_compressed_image(TOPIC_COLOR, T0, IMG, format="jpeg")
    with Recording.open(p) as rec:
        assert rec.encoded_image(TOPIC_COLOR, 0) is not None


# --------------------------------------------------------------------------------------------------
# The limit
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text,value",
    [("40000000", 40_000_000), ("40e6", 40_000_000), ("40M", 40_000_000), ("40MP", 40_000_000),
     ("1.5G", 1_500_000_000), ("500k", 500_000), (" 12 ", 12)],
)  # fmt: skip
def test_pixel_counts_parse(text: str, value: int) -> None:
    assert parse_pixel_count(text) == value


@pytest.mark.parametrize("text", ["0", "-5", "abc", "nan", "inf", "", "4e20", "0.5"])
def test_bad_pixel_counts_are_refused(text: str) -> None:
    with pytest.raises(ValueError, match="pixel count"):
        parse_pixel_count(text)


def test_the_limit_comes_from_the_setting_then_the_environment_then_the_default(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    assert max_image_pixels() == DEFAULT_MAX_IMAGE_PIXELS == 40_000_000
    monkeypatch.setenv(MAX_IMAGE_PIXELS_ENV, "2M")
    assert max_image_pixels() == 2_000_000
    set_max_image_pixels(1234)
    assert max_image_pixels() == 1234
    set_max_image_pixels(None)
    monkeypatch.setenv(MAX_IMAGE_PIXELS_ENV, "lots")
    with caplog.at_level(logging.WARNING):
        assert max_image_pixels() == DEFAULT_MAX_IMAGE_PIXELS
        assert max_image_pixels() == DEFAULT_MAX_IMAGE_PIXELS
    assert [r.getMessage() for r in caplog.records if MAX_IMAGE_PIXELS_ENV in r.getMessage()] == [
        f"${MAX_IMAGE_PIXELS_ENV}: 'lots' is not a pixel count (e.g. 40000000, 40e6 or 40M); using 40000000"
    ]
    with pytest.raises(ValueError):
        set_max_image_pixels(0)


def _payloads() -> dict[str, tuple[str, bytes]]:
    """(format, bytes) of one 37x23 image in every compressed form the decoders take."""
    grey16 = RNG.integers(0, 65535, (23, 37), np.uint16)
    return {
        "png": ("png", _encode(".png", IMG)),
        "png grey16": ("png", _encode(".png", grey16)),
        "png 1-bit": ("png", _encode(".png", IMG[:, :, 0], [cv2.IMWRITE_PNG_BILEVEL, 1])),
        "jpeg": ("jpeg", _encode(".jpg", IMG)),
        "jpeg progressive": ("jpeg", _encode(".jpg", IMG, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])),
        "jpeg grey": ("jpeg", _encode(".jpg", IMG[:, :, 0])),
        "webp lossy": ("webp", _encode(".webp", IMG, [cv2.IMWRITE_WEBP_QUALITY, 80])),
        "webp lossless": ("webp", _encode(".webp", IMG, [cv2.IMWRITE_WEBP_QUALITY, 101])),
        "webp extended": ("webp", _encode(".webp", np.dstack([IMG, IMG[:, :, :1]]))),
        "compressedDepth": ("16UC1; compressedDepth png", struct.pack("<iff", 0, 0, 0) + _encode(".png", grey16)),
    }  # fmt: skip


@pytest.mark.parametrize("name", list(_payloads()))
def test_headers_read_the_size_the_decoder_then_produces(name: str) -> None:
    fmt, data = _payloads()[name]
    body = data[12:] if "compressedDepth" in fmt else data
    h = image_header(body)
    assert (h.width, h.height) == (37, 23)
    assert h.kind == name.split()[0].replace("compressedDepth", "png")
    assert compressed_to_array(fmt, data).shape[:2] == (23, 37)
    # the limit is inclusive: exactly 37 x 23 pixels pass, one fewer is refused
    set_max_image_pixels(37 * 23)
    assert compressed_to_array(fmt, data).shape[:2] == (23, 37)
    set_max_image_pixels(37 * 23 - 1)
    with pytest.raises(
        ImageSizeError, match="declares 37x23 pixels \\(851 pixels\\), over the 850 pixels limit"
    ):
        compressed_to_array(fmt, data)


@pytest.mark.parametrize("encoding", ["rgb8", "bgra8", "mono16", "32FC1"])
def test_raw_images_are_held_to_the_limit_before_their_buffer_is_checked(encoding: str) -> None:
    channels, dtype, _ = images.RAW_ENCODINGS[encoding.lower()]
    step = 37 * channels * np.dtype(dtype).itemsize
    data = bytes(step * 23)
    assert raw_to_array(width=37, height=23, encoding=encoding, step=step, data=data).shape[:2] == (23, 37)
    set_max_image_pixels(850)
    with pytest.raises(ImageSizeError, match=f"{encoding} image declares 37x23 pixels") as e:
        raw_to_array(width=37, height=23, encoding=encoding, step=step, data=data)
    assert (e.value.width, e.value.height, e.value.limit) == (37, 23, 850)
    set_max_image_pixels(None)
    with pytest.raises(ImageSizeError, match="declares 100000x100000 pixels"):  # the size, not the 1 KB data
        raw_to_array(width=100000, height=100000, encoding=encoding, step=100000 * step, data=bytes(1024))
    with pytest.raises(DecodeError, match="needs step >= "):
        raw_to_array(width=37, height=23, encoding=encoding, step=step - 1, data=data)


def test_the_cli_option_sets_the_limit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "small.mcap"
    with RecordingWriter(p) as w:
        w.write_compressed_image(TOPIC_COLOR, T0, IMG, format="png")
    assert main(["info", str(p)]) == 0
    assert "problem" not in capsys.readouterr().out
    assert main(["info", str(p), "--max-image-pixels", "800"]) == 0
    out = capsys.readouterr().out
    assert f"problem: topic {TOPIC_COLOR}: message 0 (t={T0} ns): png image declares 37x23 pixels" in out
    assert main(["labels", "show", str(p), "--max-image-pixels", "800"]) == 2  # strict mode: the refusal
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "37x23" in err and f"[topic {TOPIC_COLOR}]: message 0" in err
    set_max_image_pixels(None)
    with pytest.raises(SystemExit) as e:
        main(["info", str(p), "--max-image-pixels", "many"])
    assert e.value.code == 2
    assert "--max-image-pixels: 'many' is not a pixel count" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------------
# What OpenCV would decode but the header check does not let through
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".bmp", ".tiff", ".ppm", ".ras"])
def test_other_formats_opencv_reads_are_refused(ext: str) -> None:
    data = _encode(ext, IMG)
    assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) is not None  # OpenCV would
    with pytest.raises(DecodeError, match="are not a PNG, JPEG or WebP stream"):
        compressed_to_array("png", data)


def test_a_tiny_pnm_declaring_30000x30000_is_not_decoded() -> None:
    with pytest.raises(DecodeError, match="not a PNG, JPEG or WebP stream"):
        compressed_to_array("jpeg", b"P5\n30000 30000\n255\n" + bytes(64))


def test_a_png_too_short_for_its_size_is_refused_even_under_a_raised_limit() -> None:
    set_max_image_pixels(2_000_000_000)
    data = hostile.png_declaring(30000, 30000, complete=False)  # 1 KB of rows
    least = 30000 * (1 + 30000 * 3) // 1033  # deflate's best ratio is 1032:1
    with pytest.raises(
        DecodeError, match=rf"holds 1039 bytes of image data, fewer than the {least} any such PNG"
    ):
        compressed_to_array("png", data)
    whole = hostile.png_declaring(3000, 3000)  # the complete image of a legal size passes the same check
    assert len(whole) < 3000 * 9001 // 1000 and compressed_to_array("png", whole).shape == (3000, 3000, 3)


def test_compressed_depth_must_be_one_16_bit_channel_before_it_is_decoded() -> None:
    set_max_image_pixels(10_000)
    for png, what in (
        (_encode(".png", IMG[:, :, 0]), "1 channel\\(s\\) of 8 bits"),
        (_encode(".png", IMG), "3 channel"),
    ):
        with pytest.raises(DecodeError, match=f"compressedDepth PNG has {what}"):
            compressed_to_array("16UC1; compressedDepth png", struct.pack("<iff", 0, 0, 0) + png)
    big = hostile.png_declaring(200, 100, bit_depth=16, color_type=0)
    with pytest.raises(ImageSizeError, match="compressedDepth png image declares 200x100"):
        compressed_to_array("16UC1; compressedDepth png", struct.pack("<iff", 0, 0, 0) + big)
    with pytest.raises(DecodeError, match="not a PNG stream"):  # only PNG may follow the header
        compressed_to_array(
            "16UC1; compressedDepth png", struct.pack("<iff", 0, 0, 0) + _encode(".tiff", IMG)
        )


def _segment(marker: int, body: bytes) -> bytes:
    return bytes((0xFF, marker)) + struct.pack(">H", len(body) + 2) + body


def test_the_jpeg_frame_header_is_the_one_libjpeg_reads() -> None:
    real = _encode(".jpg", IMG)
    assert real[2:4] == b"\xff\xe0" and real[4:6] == b"\x00\x10"  # SOI, then a 16-byte APP0
    fake_sof = b"\xff\xc0\x00\x11\x08\x75\x30\x75\x30\x03"  # a 30000x30000 SOF0 inside a comment
    cases = {
        "sof in a comment": real[:2] + _segment(0xFE, fake_sof) + real[2:],
        "extraneous bytes": real[:20] + b"junk\x00" + real[20:],  # after APP0 (OpenCV wants FF D8 FF first)
        "stuffed ff00 before a marker": real[:20] + b"\xff\x00" + real[20:],
        "fill bytes": real[:20] + b"\xff\xff\xff" + real[20:],
    }
    for name, data in cases.items():
        h = image_header(data, "jpeg")
        assert (h.width, h.height, h.channels) == (37, 23, 3), name
        decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        assert decoded is not None and decoded.shape == (23, 37, 3), name  # libjpeg agrees
    for data, problem in (
        (real[:2] + _segment(0xDA, b"\x00" * 8), "no frame header before the scan"),
        (real[:2] + _segment(0xC0, b"\x08\x00\x00\x00\x25\x03" + bytes(9)), "declares 37x0 pixels"),
        (real[:40], "no frame header"),
    ):
        with pytest.raises(DecodeError, match=problem):
            image_header(data, "jpeg")


def test_webp_headers_over_the_limit() -> None:
    data = hostile.webp_declaring(16383, 16383)
    with pytest.raises(ImageSizeError, match="webp image declares 16383x16383 pixels \\(268.4 MP\\)"):
        compressed_to_array("webp", data)


# --------------------------------------------------------------------------------------------------
# The CLI and its memory, each command in its own process, as a user runs it (not strict)
# --------------------------------------------------------------------------------------------------

RSS_LIMIT_MB = 1024


@pytest.mark.parametrize(
    "case,command,code",
    [("png_30k", "info", 0), ("png_30k", "labels-show", 2), ("png_30k", "track", 2), ("png_30k", "pose", 2),
     ("raw_100k", "info", 0), ("jpeg_sof", "labels-show", 2)],
)  # fmt: skip
def test_cli_on_hostile_recordings_stays_under_1_gb(
    fixtures: dict[str, Path],
    tmp_path: Path,
    request: pytest.FixtureRequest,
    case: str,
    command: str,
    code: int,
) -> None:
    if command in ("track", "pose"):
        request.getfixturevalue("models_dir")  # their default detector / keypoint models
    _, topic, size = hostile.CASES[case]
    run = measure_cli(case, command, fixtures[case], tmp_path)
    stderr = (tmp_path / "stderr.txt").read_text()
    stdout = (tmp_path / "stdout.txt").read_text()
    assert "Traceback" not in stderr and run.exit_code == code, (run, stderr[-2000:])
    said = stdout if command == "info" else stderr
    assert (
        f"[topic {topic}]: message 0 (t={T0} ns)" in said or f"topic {topic}: message 0 (t={T0} ns)" in said
    )
    assert f"declares {size} pixels" in said
    if code == 2:  # the last line is the command's own error, naming the file
        assert run.message.startswith(f"handover-studio {command.replace('-', ' ')}: error: ")
        assert str(fixtures[case]) in run.message
        if command == "labels-show":
            assert f"[topic {topic}]" in run.message and f"declares {size} pixels" in run.message
    assert run.peak_rss_mb < RSS_LIMIT_MB, run


def test_the_dashboard_notifies_and_keeps_serving_other_tabs_under_1_gb(
    fixtures: dict[str, Path], tmp_path: Path
) -> None:
    """``serve`` in its own process: tab A opens the 30000x30000 PNG twice (another recording between), tab B
    steps through another recording meanwhile; the refusal is a notification and B gets every frame."""
    run = measure_serve("png_30k", fixtures["png_30k"], tmp_path)
    log = (tmp_path / "serve.log").read_text()
    assert "Traceback" not in log, log[-3000:]
    assert run.exit_code == 0, run  # still running when the tabs were done
    assert "png image declares 30000x30000 pixels" in run.message and "png_30k.mcap" in run.message, run
    assert run.note.startswith("tab B: 9 steps"), run
    assert run.peak_rss_mb < RSS_LIMIT_MB, run


def test_a_refused_depth_image_is_one_notification_in_the_dashboard(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from app.server.main import Dashboard
    from app.server.state import ServerConfig
    from tests.server_support import ViserTestClient

    monkeypatch.setenv("HANDOVER_STUDIO_STRICT", "0")  # a server warns and carries on
    root = tmp_path / "recordings"
    path = root / "depth_bomb.mcap"
    bomb = struct.pack("<iff", 0, 0.0, 0.0) + hostile.png_declaring(30000, 30000, bit_depth=16, color_type=0)
    with RecordingWriter(path) as w:
        for i in range(4):
            t = T0 + i * 33_000_000
            w.write_compressed_image(TOPIC_COLOR, t, IMG // 2 + 20 * i, format="png")  # PNG: always decoded
            if i == 1:
                w.write_ros2(
                    TOPIC_DEPTH,
                    t,
                    "sensor_msgs/msg/CompressedImage",
                    {"header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": ""},
                     "format": "16UC1; compressedDepth png", "data": bomb},
                )  # fmt: skip
            else:
                w.write_depth_mm(TOPIC_DEPTH, t, np.ones((23, 37)), compressed=True)
    dash = Dashboard(
        ServerConfig(recordings_dir=root, port=0, initial_recording=path.name), pipelines={}
    ).start()
    c = ViserTestClient(dash.port)
    try:
        c.wait_for(c.image_updates, timeout=60, what="the first frame")  # a loaded machine is slow to start

        def notes() -> list[str]:
            return [
                f"{m['props']['title']}: {m['props']['body']}" for m in c.of_type("NotificationShowMessage")
            ]

        def frame_shown() -> int:
            s = next((m for m in c.markdowns() if m.startswith("**Frame")), "**Frame -1 ")
            return int(s.split("**Frame ", 1)[1].split(" ", 1)[0])

        for want in (1, 2, 1, 0, 1):  # frame 1's depth declares 30000x30000; it is met three times
            c.set_value("Jump to frame", want)
            c.wait_for(lambda: frame_shown() == want, timeout=30, what=f"frame {want}")  # noqa: B023
        said = [s for s in notes() if "30000x30000" in s]
        assert said == [
            f"Stream not shown: depth_bomb.mcap: frame 1: depth: message 1 (t={T0 + 33_000_000} ns): "
            "compressedDepth png image declares 30000x30000 pixels (900.0 MP), over the 40.0 MP limit; not "
            "decoded (--max-image-pixels or $HANDOVER_STUDIO_MAX_IMAGE_PIXELS sets the limit)"
        ], notes()
    finally:
        c.close()
        dash.stop()


# --------------------------------------------------------------------------------------------------
# Chunks: decompressed whole, so held to the size they declare
# --------------------------------------------------------------------------------------------------


def test_a_chunk_whose_zstd_frame_holds_1_gib_is_refused_unread(tmp_path: Path) -> None:
    path = hostile.zstd_chunk_1g(tmp_path / "bomb.mcap")
    assert path.stat().st_size < 40_000
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with (
        Recording.open(path) as rec,
        pytest.raises(
            RecordingError, match=r"corrupt \(zstd: its zstd frame states 10737\d{5} bytes, the chunk"
        ),
    ):
        rec.frame(0)
    assert (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024 < 200


def test_chunk_codecs_are_held_to_the_declared_size() -> None:
    import lz4.frame
    import zstandard

    from app.recording.index import MAX_CHUNK_BYTES, _decompress

    data = bytes(range(256)) * 40
    for codec, packed in (("zstd", zstandard.compress(data)), ("lz4", lz4.frame.compress(data))):
        assert _decompress(codec, packed, len(data)) == data
        with pytest.raises(ValueError, match="more than the 512 MiB a chunk may hold"):
            _decompress(codec, packed, MAX_CHUNK_BYTES + 1)
    with pytest.raises(ValueError, match="holds more than the 1000 bytes it declares"):
        _decompress("lz4", lz4.frame.compress(bytes(10 << 20)), 1000)
    with pytest.raises(ValueError, match=f"its zstd frame states {len(data)} bytes, the chunk 1000"):
        _decompress("zstd", zstandard.compress(data), 1000)
    unsized = zstandard.ZstdCompressor(write_content_size=False).compress(data)
    with pytest.raises(zstandard.ZstdError):
        _decompress("zstd", unsized, 1000)
