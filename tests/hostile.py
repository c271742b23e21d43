"""Hostile recordings, built in code with the project's own writer: tiny files whose images declare sizes far
beyond what they hold (a PNG IHDR, a JPEG frame header, a raw ``sensor_msgs/Image``'s width and height).

A reader that trusts the declared size allocates gigabytes for a file of a kilobyte or two. Each builder
writes one recording with one colour (or depth) message and returns its path; :data:`CASES` names them for
the tests and for ``python -m tests.measure_hostile_rss``.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from app.constants import TOPIC_COLOR, TOPIC_DEPTH
from app.recording import RecordingWriter

T0 = 1_000_000_000
RAW_COLOR_TOPIC = TOPIC_COLOR.removesuffix("/compressed")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def png_chunk(tag: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body))


class _Bits:
    """Deflate's bit packing: fields LSB-first, Huffman codes MSB-first."""

    def __init__(self) -> None:
        self.out = bytearray()
        self.acc = 0
        self.n = 0

    def put(self, value: int, nbits: int) -> None:
        self.acc |= value << self.n
        self.n += nbits
        while self.n >= 8:
            self.out.append(self.acc & 0xFF)
            self.acc >>= 8
            self.n -= 8

    def code(self, code: int, length: int) -> None:
        self.put(int(f"{code:0{length}b}"[::-1], 2), length)

    def zeros(self, nbits: int) -> None:
        fill = (8 - self.n) % 8
        if nbits <= fill:
            self.put(0, nbits)
            return
        self.put(0, fill)
        nbits -= fill
        self.out += bytes(nbits // 8)
        self.put(0, nbits % 8)

    def flush(self) -> bytes:
        if self.n:
            self.out.append(self.acc & 0xFF)
        return bytes(self.out)


def zlib_zeros(n: int) -> bytes:
    """A valid zlib stream of ``n`` zero bytes, written directly (deflating gigabytes would take minutes).

    One dynamic-Huffman block whose codes are: length 258 -> ``0``, literal 0 -> ``10``, end -> ``11``, and
    distance 1 -> ``0``; so each 258 zeros cost two bits, deflate's best ratio (1032:1).
    """
    b = _Bits()
    b.put(1, 1)  # BFINAL
    b.put(2, 2)  # BTYPE: dynamic Huffman
    b.put(286 - 257, 5)  # HLIT
    b.put(0, 5)  # HDIST: one distance code
    b.put(19 - 4, 4)  # HCLEN: all 19 code-length codes
    order = (16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15)
    cl_len = {18: 1, 1: 2, 2: 2}  # canonical codes: 18 -> 0, 1 -> 10, 2 -> 11
    cl_code = {18: (0, 1), 1: (2, 2), 2: (3, 2)}
    for s in order:
        b.put(cl_len.get(s, 0), 3)

    def zero_lengths(k: int) -> None:
        while k:
            m = min(k, 138)
            b.code(*cl_code[18])
            b.put(m - 11, 7)
            k -= m

    b.code(*cl_code[2])  # literal 0: length 2
    zero_lengths(255)
    b.code(*cl_code[2])  # end of block: length 2
    zero_lengths(28)
    b.code(*cl_code[1])  # length code 285 (258 bytes): length 1
    b.code(*cl_code[1])  # distance code 0 (distance 1): length 1
    rest, matches = (n - 1) % 258, (n - 1) // 258
    b.code(2, 2)  # literal 0
    b.zeros(2 * matches)
    for _ in range(rest):
        b.code(2, 2)
    b.code(3, 2)  # end of block
    return b"\x78\x01" + b.flush() + struct.pack(">I", (n % 65521) << 16 | 1)


def png_declaring(
    width: int, height: int, *, bit_depth: int = 8, color_type: int = 2, complete: bool = True
) -> bytes:
    """A PNG declaring ``width x height``. ``complete``: a valid, all-black image (its IDAT is about
    ``width * height * channels / 1032`` bytes, which the MCAP chunk's zstd shrinks to a few hundred);
    else 1 KB of rows only (a truncated file)."""
    channels = {0: 1, 2: 3, 4: 2, 6: 4}[color_type]
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0)
    row = 1 + width * channels * bit_depth // 8
    idat = zlib_zeros(row * height) if complete else zlib.compress(bytes(1 << 20), 9)
    return PNG_MAGIC + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", idat) + png_chunk(b"IEND", b"")


def jpeg_declaring(width: int, height: int) -> bytes:
    """A real 16x16 JPEG whose frame header (SOF0) is patched to declare ``width x height``."""
    ok, buf = cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8))
    assert ok
    data = bytearray(buf.tobytes())
    pos = 2
    while data[pos + 1] != 0xC0:  # walk the segments to the baseline frame header
        pos += 2 + int.from_bytes(data[pos + 2 : pos + 4], "big")
    data[pos + 5 : pos + 9] = struct.pack(">HH", height, width)
    return bytes(data)


def webp_declaring(width: int, height: int) -> bytes:
    """A real lossy WebP whose VP8 frame header is patched to declare ``width x height`` (at most 16383)."""
    ok, buf = cv2.imencode(".webp", np.full((16, 16, 3), 128, np.uint8), [cv2.IMWRITE_WEBP_QUALITY, 80])
    assert ok
    data = bytearray(buf.tobytes())
    assert data[12:16] == b"VP8 " and data[23:26] == b"\x9d\x01\x2a", bytes(data[:32])
    data[26:30] = struct.pack("<HH", width & 0x3FFF, height & 0x3FFF)
    return bytes(data)


def png_30k(path: Path) -> Path:
    """The issue's case: a compressed colour image whose PNG declares 30000x30000 RGB (2.7 GB decoded)."""
    with RecordingWriter(path) as w:
        w.write_compressed_image(TOPIC_COLOR, T0, png_declaring(30000, 30000), format="png")
    return path


def jpeg_sof(path: Path) -> Path:
    """A compressed colour image whose JPEG frame header declares 30000x30000."""
    with RecordingWriter(path) as w:
        w.write_compressed_image(TOPIC_COLOR, T0, jpeg_declaring(30000, 30000), format="jpeg")
    return path


def raw_100k(path: Path) -> Path:
    """A raw ``sensor_msgs/Image`` claiming 100000x100000 rgb8, with a consistent step and 1 KB of data."""
    with RecordingWriter(path) as w:
        w.write_ros2(
            RAW_COLOR_TOPIC,
            T0,
            "sensor_msgs/msg/Image",
            {
                "header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": ""},
                "height": 100000,
                "width": 100000,
                "encoding": "rgb8",
                "is_bigendian": 0,
                "step": 300000,
                "data": bytes(1024),
            },
        )
    return path


def depth_30k(path: Path) -> Path:
    """ROS ``compressedDepth``: the 12-byte header, then a 16-bit grey PNG declaring 30000x30000."""
    payload = struct.pack("<iff", 0, 0.0, 0.0) + png_declaring(30000, 30000, bit_depth=16, color_type=0)
    with RecordingWriter(path) as w:
        w.write_ros2(
            TOPIC_DEPTH,
            T0,
            "sensor_msgs/msg/CompressedImage",
            {
                "header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": ""},
                "format": "16UC1; compressedDepth png",
                "data": payload,
            },
        )
    return path


def foxglove_png_30k(path: Path) -> Path:
    """``foxglove.CompressedImage`` (protobuf) holding the 30000x30000 PNG."""
    with RecordingWriter(path, profile="foxglove-protobuf") as w:
        w.write_compressed_image(TOPIC_COLOR, T0, png_declaring(30000, 30000), format="png")
    return path


def foxglove_raw_100k(path: Path) -> Path:
    """``foxglove.RawImage`` (JSON) claiming 100000x100000 rgb8."""
    with RecordingWriter(path, profile="foxglove-json") as w:
        w._write_foxglove(
            RAW_COLOR_TOPIC,
            T0,
            "foxglove.RawImage",
            {"frame_id": "", "width": 100000, "height": 100000, "encoding": "rgb8", "step": 300000,
             "data": bytes(1024)},
        )  # fmt: skip
    return path


def zstd_frame(records: bytes, zeros: int) -> bytes:
    """A zstd frame of ``records`` then ``zeros`` zero bytes, its content size stated in the header."""
    import io

    import zstandard

    buf = io.BytesIO()
    w = zstandard.ZstdCompressor(level=1).stream_writer(buf, size=len(records) + zeros, closefd=False)
    w.write(records)
    block = bytes(1 << 22)
    for _ in range(zeros >> 22):
        w.write(block)
    w.write(bytes(zeros & ((1 << 22) - 1)))
    w.close()
    return buf.getvalue()


def zstd_chunk_1g(path: Path) -> Path:
    """A 33 KB recording whose one chunk declares its true records' size but holds a zstd frame of those
    records and 1 GiB of zeros (zstandard trusts the frame's own size): a chunk bomb, not an image one."""
    import mcap.writer

    real = mcap.writer.zstandard.compress

    def bomb(data: bytes) -> bytes:
        return zstd_frame(data, 1 << 30)

    setattr(mcap.writer.zstandard, "compress", bomb)  # noqa: B010 - the writer's one compression call
    try:
        with RecordingWriter(path) as w:
            w.write_compressed_image(TOPIC_COLOR, T0, np.zeros((16, 16, 3), np.uint8), format="jpeg")
    finally:
        setattr(mcap.writer.zstandard, "compress", real)  # noqa: B010
    return path


# name -> (builder, topic, declared "WxH")
CASES: dict[str, tuple[Callable[[Path], Path], str, str]] = {
    "png_30k": (png_30k, TOPIC_COLOR, "30000x30000"),
    "jpeg_sof": (jpeg_sof, TOPIC_COLOR, "30000x30000"),
    "raw_100k": (raw_100k, RAW_COLOR_TOPIC, "100000x100000"),
    "depth_30k": (depth_30k, TOPIC_DEPTH, "30000x30000"),
    "foxglove_png_30k": (foxglove_png_30k, TOPIC_COLOR, "30000x30000"),
    "foxglove_raw_100k": (foxglove_raw_100k, RAW_COLOR_TOPIC, "100000x100000"),
}


# every hostile recording, for python -m tests.measure_hostile_rss
BUILDERS: dict[str, Callable[[Path], Path]] = {
    **{name: build for name, (build, _, _) in CASES.items()},
    "zstd_chunk_1g": zstd_chunk_1g,
}


def build_all(folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    return {name: build(folder / f"{name}.mcap") for name, (build, _, _) in CASES.items()}
