"""Seeded, reproducible fuzzing of every reader, importer and command that reads files.

A :class:`Corpus` of small real inputs is built in a temporary folder: MCAP recordings written with the
project's writer (PNG, JPEG, raw and compressedDepth images, camera info, joints, tf, the Foxglove profiles,
crops of the real images in ``../shared/data`` when it is there), a ROS 1 bag slice made of the real Spot
camera messages (cropped), image folders and a video for ``import-video``, every label format exported
from a labelled recording, and the hostile files of the security review (tests.hostile's oversized
images, tests.payloads' markup in every text field, the label files that used to raise tracebacks).

Each case takes one input and mutates it: truncation, bit flips, MCAP record lengths and chunk fields,
PNG IHDR / JPEG SOF / WebP sizes, raw image fields, wrong schemas and encodings, CDR and JSON fields set
to NaN / infinity / huge / negative / text, non-UTF-8 bytes, deleted and duplicated lines, JSON and XML
nodes. It then runs one target. A case must succeed, or be refused: a HandoverStudioError from a reader,
exit 2 with exactly one stderr line (warning lines aside) from a command. Anything else fails: another
exception, a traceback, the CLI's "internal error (a bug)" line, several lines, another exit code, a Python
warning printed on stderr, a signal (the subprocess runs), a peak RSS over the bound.

Case ``i`` of target ``T`` under seed ``S`` draws from ``random.Random(f"{S}:{T}:{i}")`` only, so any case
can be run again alone. The first cases of each target run its inputs unmutated.

    python -m tests.fuzz --seed 0 --seconds 60                 # round robin over the targets, 60 s of CPU
    python -m tests.fuzz --seed 0 --cases 200 --target info    # 200 cases of one target
    python -m tests.fuzz --seed 0 --target track --case 17 -v  # one case again, its output and traceback
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import io
import json
import logging
import os
import random
import re
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
DATA = SHARED / "data"

OK, REFUSED, FAILED = "ok", "refused", "failed"
SAFETY_NET = "internal error (a bug)"
# stderr lines that are warnings, not the error: the log format and the commands' own warning lines
# lines C libraries write on stderr themselves (libpng, libjpeg, FFmpeg, OpenCV's log): counted apart
LIBRARY_LINE = re.compile(
    r"^(?:libpng (?:warning|error): |Corrupt JPEG data|Premature end of JPEG|Invalid SOS|Unsupported marker|"
    r"Bogus |Warning: unknown JFIF|\[\w+ @ 0x[0-9a-f]+\] |\[ WARN:|\[ERROR:|\[ INFO:)"
)
WARNING_LINE = re.compile(r"^(?:(?:WARNING|INFO|DEBUG) [\w.]+: |handover-studio [\w -]+: warning: )")
TRACK_ARGS = ["--max-frames", "5", "--detector", "none", "--keypoints", "none"]
T0 = 1_000_000_000
W, H = 64, 48  # the labelled scene
N_SCENE = 8
RSS_GROWTH_MB = 1024  # a case may raise the process's peak RSS by at most this


# --------------------------------------------------------------------------------------------------
# Values a hostile file puts where a number or a name belongs

TEXT_NUMBERS = (
    "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e308", "1e999", "-1e999", "1e-320", "-1", "-5.5",
    "0", "-0", "0.5", "99999999999999999999", "9223372036854775808", "18446744073709551616",
    "1" + "0" * 400, "abc", "", " ", "0x1F", "1_000", "+5", "5.", ".5", "\u0663", "1,5", "\u00a05", "None",
    "true", "2147483648", "-2147483649", "4294967296",
)  # fmt: skip
JSON_VALUES: tuple[Any, ...] = (
    None, True, False, "", "x", "nan", "many", "<script>alert(1)</script>", "\x1b[31mred", "a" * 300,
    -1, 0, 1, 9, 2**31, 2**63, 10**30, -(10**30), 0.5, -1e308, 1e308, float("nan"), float("inf"),
    float("-inf"), [], {}, [1, 2, 3], [None] * 4, {"a": 1}, [[5, 5, 10, 10]],
)  # fmt: skip
INTS = (0, 1, 2, 3, 7, 8, 15, 16, 255, 256, 4096, 30000, 65535, 65536, 2**31 - 1, 2**31, 2**32 - 1)
HOSTILE_TEXT = (
    '<iframe srcdoc="<script>parent.__pwned=1</script>"></iframe>',
    "<script>alert(1)</script>",
    "[md](javascript:alert(1)) ![i](http://evil.example/x.png) `code`",
    "\x1b[31mred\x1b[0m",
    "line\nbreak",
    "\u202egpj.exe",
    "a" * 5000,
    "",
    "/",
    "\t",
)
ROS_TYPES = (
    "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/JointState", "tf2_msgs/msg/TFMessage", "std_msgs/msg/String", "foxglove.CompressedImage",
    "foxglove.RawImage", "foxglove.CameraCalibration", "foxglove.FrameTransforms", "handover_studio/Keypoints",
    "handover_studio/GtBox", "foxglove.ImageAnnotations", "sensor_msgs/msg/Imu", "", "<b>x</b>",
)  # fmt: skip
SCHEMA_ENCODINGS = (
    "ros2msg",
    "ros2idl",
    "jsonschema",
    "protobuf",
    "ros1msg",
    "omgidl",
    "flatbuffer",
    "",
    "x",
)
MESSAGE_ENCODINGS = ("cdr", "json", "protobuf", "ros1", "cbor", "flatbuffer", "", "x")
IMAGE_FORMATS = ("jpeg", "png", "webp", "rgb8; jpeg compressed bgr8", "16UC1; compressedDepth png",
                 "32FC1; compressedDepth png", "16UC1; compressedDepth", "bmp", "", "tiff")  # fmt: skip


Mutator = Callable[[random.Random, bytes], tuple[bytes, str]]


def _pick(r: random.Random, seq: Sequence[Any]) -> Any:
    return seq[r.randrange(len(seq))]


def _span(r: random.Random, n: int, most: int = 64) -> tuple[int, int]:
    a = r.randrange(n) if n else 0
    return a, min(n, a + 1 + r.randrange(most))


# --------------------------------------------------------------------------------------------------
# Byte mutators: any file


def m_truncate(r: random.Random, data: bytes) -> tuple[bytes, str]:
    n = r.randrange(len(data)) if data else 0
    return data[:n], f"truncate at {n}/{len(data)}"


def m_bitflip(r: random.Random, data: bytes) -> tuple[bytes, str]:
    if not data:
        return b"\x00", "flip: empty -> NUL"
    b = bytearray(data)
    where = sorted(r.randrange(len(b)) for _ in range(_pick(r, (1, 1, 2, 3, 8, 32))))
    for pos in where:
        b[pos] ^= 1 << r.randrange(8)
    return bytes(b), f"flip bits at {where[:4]}{'...' if len(where) > 4 else ''}"


SPLATS = (b"\x00", b"\xff", b"\x7f", b"\x80", b"\xff\xff\xff\xff", b"\x00\x00\x00\x80", b"\xff" * 8,
          struct.pack("<Q", 2**63), struct.pack("<I", 2**31), struct.pack(">I", 2**31), b"\x00" * 8)  # fmt: skip


def m_splat(r: random.Random, data: bytes) -> tuple[bytes, str]:
    s = _pick(r, SPLATS)
    pos = r.randrange(max(1, len(data)))
    return data[:pos] + s + data[pos + len(s) :], f"write {s.hex()} at {pos}"


def m_delete(r: random.Random, data: bytes) -> tuple[bytes, str]:
    a, b = _span(r, len(data), 256)
    return data[:a] + data[b:], f"delete [{a}:{b}]"


def m_duplicate(r: random.Random, data: bytes) -> tuple[bytes, str]:
    a, b = _span(r, len(data), 256)
    return data[:b] + data[a:b] + data[b:], f"duplicate [{a}:{b}]"


def m_zero(r: random.Random, data: bytes) -> tuple[bytes, str]:
    a, b = _span(r, len(data), 64)
    return data[:a] + bytes(b - a) + data[b:], f"zero [{a}:{b}]"


BYTE_MUTATORS: tuple[Mutator, ...] = (
    m_truncate,
    m_bitflip,
    m_bitflip,
    m_splat,
    m_delete,
    m_duplicate,
    m_zero,
)


def mutate_bytes(r: random.Random, data: bytes) -> tuple[bytes, str]:
    return _pick(r, BYTE_MUTATORS)(r, data)


# --------------------------------------------------------------------------------------------------
# MCAP structure: record lengths, chunk fields, CRCs, the footer and the summary

MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_CHUNK, OP_CHUNK_INDEX = 0x02, 0x03, 0x04, 0x06, 0x08


def mcap_records(data: bytes, start: int = 8, end: int | None = None) -> list[tuple[int, int, int]]:
    """``(offset, opcode, length)`` of the records from ``start``, as far as they parse."""
    end = len(data) if end is None else end
    out, pos = [], start
    while pos + 9 <= end:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        out.append((pos, op, length))
        if op == OP_FOOTER or pos + 9 + length > end:
            break
        pos += 9 + length
    return out


def _chunk_layout(data: bytes, pos: int) -> dict[str, int]:
    """Offsets of a Chunk record's fields (record at ``pos``)."""
    body = pos + 9
    (clen,) = struct.unpack_from("<I", data, body + 28)
    comp = body + 32
    rec_len_at = comp + clen
    return {
        "uncompressed_size": body + 16,
        "crc": body + 24,
        "compression": comp,
        "compression_len": clen,
        "records_length": rec_len_at,
        "records": rec_len_at + 8,
    }


def _set(data: bytearray, at: int, fmt: str, value: int) -> None:
    if at >= 0 and at + struct.calcsize(fmt) <= len(data):
        struct.pack_into(fmt, data, at, value)


def _length_value(r: random.Random, old: int, total: int) -> int:
    return int(
        _pick(
            r,
            (0, 1, old - 1, old + 1, old * 2, total, 2**31, 2**32, 2**63 - 1, 2**64 - 1, r.randrange(2**20)),
        )
        % 2**64
    )


def m_mcap_record_length(r: random.Random, data: bytes) -> tuple[bytes, str]:
    recs = mcap_records(data)
    inner = []  # records inside uncompressed chunks
    for pos, op, _ in recs:
        if op == OP_CHUNK:
            with contextlib.suppress(struct.error):
                lay = _chunk_layout(data, pos)
                if lay["compression_len"] == 0:
                    (rl,) = struct.unpack_from("<Q", data, lay["records_length"])
                    inner += [
                        (p, o, n, pos) for p, o, n in mcap_records(data, lay["records"], lay["records"] + rl)
                    ]
    pool = [(p, o, n, None) for p, o, n in recs] + inner
    if not pool:
        return m_truncate(r, data)
    pos, op, length, chunk = _pick(r, pool)
    new = _length_value(r, length, len(data))
    b = bytearray(data)
    _set(b, pos + 1, "<Q", new)
    if chunk is not None:
        _set(b, _chunk_layout(data, chunk)["crc"], "<I", 0)  # let the reader past the chunk's CRC
    return bytes(b), f"record op {op:#x} at {pos}{' (in a chunk)' if chunk else ''}: length {length} -> {new}"


def m_mcap_chunk(r: random.Random, data: bytes) -> tuple[bytes, str]:
    chunks = [pos for pos, op, _ in mcap_records(data) if op == OP_CHUNK]
    if not chunks:
        return m_mcap_record_length(r, data)
    pos = _pick(r, chunks)
    try:
        lay = _chunk_layout(data, pos)
    except struct.error:
        return m_truncate(r, data)
    b = bytearray(data)
    what = _pick(r, ("uncompressed_size", "crc", "compression", "records_length", "flip_records"))
    if what == "uncompressed_size":
        (old,) = struct.unpack_from("<Q", data, lay[what])
        new = _length_value(r, old, len(data))
        _set(b, lay[what], "<Q", new)
        return bytes(b), f"chunk at {pos}: uncompressed_size {old} -> {new}"
    if what == "crc":
        new = r.randrange(2**32)
        _set(b, lay[what], "<I", new)
        return bytes(b), f"chunk at {pos}: crc -> {new:#x}"
    if what == "compression":
        name = _pick(r, ("zstd", "lz4", "", "gzip", "none", "zstd\x00", "x" * 40))
        enc = name.encode()
        start = lay["compression"]
        b[start - 4 : start + lay["compression_len"]] = struct.pack("<I", len(enc)) + enc
        return bytes(b), f"chunk at {pos}: compression -> {name!r}"
    if what == "records_length":
        (old,) = struct.unpack_from("<Q", data, lay[what])
        new = _length_value(r, old, len(data))
        _set(b, lay[what], "<Q", new)
        return bytes(b), f"chunk at {pos}: records length {old} -> {new}"
    # flip bits in the records and clear the CRC: uncompressed chunks pass their bytes to the decoders
    (rl,) = struct.unpack_from("<Q", data, lay["records_length"])
    a = lay["records"]
    n = max(1, min(rl, len(data) - a))
    where = sorted(a + r.randrange(n) for _ in range(_pick(r, (1, 2, 4, 16))))
    for p in where:
        if p < len(b):
            b[p] ^= 1 << r.randrange(8)
    _set(b, lay["crc"], "<I", 0)
    return bytes(b), f"chunk at {pos}: flip bits at {where[:4]}, crc cleared"


def m_mcap_summary(r: random.Random, data: bytes) -> tuple[bytes, str]:
    """The footer's offsets, or a field of a summary record (chunk index, schema, channel), summary CRC cleared."""
    recs = mcap_records(data)
    footer = [p for p, op, _ in recs if op == OP_FOOTER]
    b = bytearray(data)
    if footer:
        _set(b, footer[-1] + 9 + 16, "<I", 0)  # summary_crc: 0 = not checked
    summary = [(p, op, n) for p, op, n in recs if op in (OP_CHUNK_INDEX, OP_SCHEMA, OP_CHANNEL)]
    if footer and (not summary or r.random() < 0.4):
        which = r.randrange(2)
        (old,) = struct.unpack_from("<Q", data, footer[-1] + 9 + 8 * which)
        new = _length_value(r, old, len(data))
        _set(b, footer[-1] + 9 + 8 * which, "<Q", new)
        return bytes(b), f"footer {('summary_start', 'summary_offset_start')[which]} {old} -> {new}"
    if not summary:
        return m_bitflip(r, data)
    pos, op, n = _pick(r, summary)
    if op == OP_CHUNK_INDEX:  # times, chunk_start_offset, chunk_length, ..., compressed/uncompressed size
        at = _pick(r, (pos + 9 + 16, pos + 9 + 24, pos + 9 + n - 16, pos + 9 + n - 8, pos + 9, pos + 9 + 32))
        (old,) = struct.unpack_from("<Q", data, at) if at + 8 <= len(data) else (0,)
        new = _length_value(r, old, len(data))
        _set(b, at, "<Q", new)
        return bytes(b), f"chunk index at {pos}: field at +{at - pos - 9} {old} -> {new}"
    # schema / channel: the id, a string length, or bits in the record
    at = pos + 9 + _pick(r, (0, 2, 4, 6))
    new = _pick(r, (0, 1, 0xFFFF, 0xFFFFFFFF, 2**31))
    _set(
        b,
        at,
        "<H" if new <= 0xFFFF and r.random() < 0.5 else "<I",
        new & (0xFFFF if new <= 0xFFFF else 0xFFFFFFFF),
    )
    return bytes(
        b
    ), f"{'schema' if op == OP_SCHEMA else 'channel'} record at {pos}: field at +{at - pos - 9} -> {new}"


MCAP_BYTE_MUTATORS: tuple[Mutator, ...] = (
    m_truncate, m_truncate, m_bitflip, m_splat, m_delete, m_duplicate, m_zero,
    m_mcap_record_length, m_mcap_record_length, m_mcap_chunk, m_mcap_chunk, m_mcap_chunk, m_mcap_summary,
    m_mcap_summary,
)  # fmt: skip


# --------------------------------------------------------------------------------------------------
# Image headers: PNG IHDR and chunk lengths, JPEG SOF and segment lengths, WebP sizes

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def m_png(r: random.Random, data: bytes) -> tuple[bytes, str]:
    if data[:8] != PNG_MAGIC or len(data) < 33:
        return mutate_bytes(r, data)
    b = bytearray(data)
    what = _pick(r, ("size", "size", "depth", "chunk_length", "idat"))
    if what == "size":
        w, h = struct.unpack_from(">II", data, 16)
        if r.random() < 0.7:
            w = _pick(r, INTS)
        if r.random() < 0.7:
            h = _pick(r, INTS)
        struct.pack_into(">II", b, 16, w, h)
        desc = f"png IHDR {w}x{h}"
    elif what == "depth":
        b[24], b[25] = _pick(r, (1, 2, 4, 8, 16, 0, 3, 255)), _pick(r, (0, 2, 3, 4, 6, 1, 7))
        b[28] = _pick(r, (0, 0, 1, 2))
        desc = f"png IHDR depth {b[24]} colour type {b[25]} interlace {b[28]}"
    elif what == "chunk_length":
        chunks, pos = [], 8
        while pos + 8 <= len(data):
            (n,) = struct.unpack_from(">I", data, pos)
            chunks.append((pos, n))
            pos += 12 + n
        pos, n = _pick(r, chunks)
        new = _pick(r, (0, 1, n - 1, n + 1, 2**31 - 1, 2**32 - 1))
        struct.pack_into(">I", b, pos, new % 2**32)
        return bytes(b), f"png chunk at {pos}: length {n} -> {new}"
    else:
        at = r.randrange(33, len(data))
        b[at] ^= 1 << r.randrange(8)
        return bytes(b), f"png flip at {at}"
    if r.random() < 0.8:  # a valid CRC gets past libpng's check to the size
        struct.pack_into(">I", b, 29, zlib.crc32(bytes(b[12:29])))
    return bytes(b), desc


def _jpeg_segments(data: bytes) -> list[tuple[int, int, int]]:
    """``(offset, marker, length)`` of a JPEG's segments up to the scan."""
    out, pos = [], 2
    while pos + 4 <= len(data) and data[pos] == 0xFF:
        marker = data[pos + 1]
        (n,) = struct.unpack_from(">H", data, pos + 2)
        out.append((pos, marker, n))
        if marker == 0xDA:
            break
        pos += 2 + n
    return out


def m_jpeg(r: random.Random, data: bytes) -> tuple[bytes, str]:
    segs = _jpeg_segments(data)
    if data[:2] != b"\xff\xd8" or not segs:
        return mutate_bytes(r, data)
    b = bytearray(data)
    sof = [s for s in segs if s[1] in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB)]
    what = _pick(r, ("size", "size", "components", "segment_length", "marker", "scan"))
    if sof and what == "size":
        pos = sof[0][0]
        h, w = struct.unpack_from(">HH", data, pos + 5)
        if r.random() < 0.7:
            w = _pick(r, INTS) % 65536
        if r.random() < 0.7:
            h = _pick(r, INTS) % 65536
        struct.pack_into(">HH", b, pos + 5, h, w)
        return bytes(b), f"jpeg SOF {w}x{h}"
    if sof and what == "components":
        pos = sof[0][0]
        b[pos + 4], b[pos + 9] = _pick(r, (8, 12, 16, 0, 255)), _pick(r, (0, 1, 2, 3, 4, 255))
        return bytes(b), f"jpeg SOF precision {b[pos + 4]} components {b[pos + 9]}"
    if what == "marker" and sof:
        pos = sof[0][0]
        b[pos + 1] = _pick(r, (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xCF, 0xC4, 0xD9, 0xDA))
        return bytes(b), f"jpeg SOF marker -> {b[pos + 1]:#x}"
    if what == "scan":
        at = r.randrange(segs[-1][0], len(data))
        b[at] ^= 1 << r.randrange(8)
        return bytes(b), f"jpeg scan flip at {at}"
    pos, marker, n = _pick(r, segs)
    new = _pick(r, (0, 1, 2, n - 1, n + 1, 65535))
    struct.pack_into(">H", b, pos + 2, new % 65536)
    return bytes(b), f"jpeg segment {marker:#x} at {pos}: length {n} -> {new}"


def m_webp(r: random.Random, data: bytes) -> tuple[bytes, str]:
    if data[:4] != b"RIFF" or len(data) < 30:
        return mutate_bytes(r, data)
    b = bytearray(data)
    at = _pick(r, (4, 16, 26, 28))
    fmt = "<H" if at >= 26 else "<I"
    new = _pick(r, (0, 1, 0x3FFF, 0xFFFF, 2**31 - 1)) % (2**16 if fmt == "<H" else 2**32)
    struct.pack_into(fmt, b, at, new)
    return bytes(b), f"webp field at {at} -> {new}"


def mutate_image(r: random.Random, data: bytes) -> tuple[bytes, str]:
    if r.random() < 0.2:
        return mutate_bytes(r, data)
    if data[:8] == PNG_MAGIC:
        return m_png(r, data)
    if data[:2] == b"\xff\xd8":
        return m_jpeg(r, data)
    if data[:4] == b"RIFF":
        return m_webp(r, data)
    if len(data) > 20 and data[12:20] == PNG_MAGIC:  # compressedDepth: the 12-byte header, then PNG
        if r.random() < 0.3:
            b = bytearray(data)
            struct.pack_into(
                "<iff", b, 0, _pick(r, (0, 1, -1)), _pick(r, (0.0, -1.0, 1e30)), _pick(r, (0.0, float("nan")))
            )
            return bytes(b), "compressedDepth header"
        png, desc = m_png(r, data[12:])
        return data[:12] + png, desc
    return mutate_bytes(r, data)


# --------------------------------------------------------------------------------------------------
# Text: label files (numbers, lines, encodings), JSON nodes, XML attributes and elements

NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
NON_UTF8 = (b"\xff", b"\xfe\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\xf8\x88\x80\x80\x80", b"\x80", b"\xe2\x82")


def t_number(r: random.Random, data: bytes) -> tuple[bytes, str]:
    found = list(NUMBER.finditer(data))
    if not found:
        return t_lines(r, data)
    m = _pick(r, found)
    new = _pick(r, TEXT_NUMBERS)
    return data[: m.start()] + new.encode() + data[
        m.end() :
    ], f"number {m.group().decode()!r} at {m.start()} -> {new[:24]!r}"


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def t_lines(r: random.Random, data: bytes) -> tuple[bytes, str]:
    lines = _lines(data)
    i = r.randrange(len(lines))
    op = _pick(r, ("delete", "duplicate", "swap", "blank", "reverse", "long"))
    if op == "delete":
        del lines[i]
    elif op == "duplicate":
        lines.insert(i, lines[i])
    elif op == "swap":
        j = r.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    elif op == "blank":
        lines.insert(i, _pick(r, (b"", b" ", b"\t", b"\r", b"#", b",,,")))
    elif op == "reverse":
        lines.reverse()
    else:
        lines.insert(i, b"5," * r.randrange(10, 20000))
    return b"\n".join(lines), f"line {i}: {op}"


def t_encoding(r: random.Random, data: bytes) -> tuple[bytes, str]:
    op = _pick(r, ("non-utf8", "non-utf8", "bom", "crlf", "utf16", "nul", "delimiter", "hostile"))
    if op == "non-utf8":
        pos = r.randrange(len(data) + 1)
        s = _pick(r, NON_UTF8)
        return data[:pos] + s + data[pos:], f"non-UTF-8 {s.hex()} at {pos}"
    if op == "bom":
        return b"\xef\xbb\xbf" + data, "UTF-8 BOM"
    if op == "crlf":
        return data.replace(b"\n", b"\r\n"), "CRLF line ends"
    if op == "utf16":
        return data.decode("utf-8", "replace").encode("utf-16"), "UTF-16"
    if op == "nul":
        pos = r.randrange(len(data) + 1)
        return data[:pos] + b"\x00" + data[pos:], f"NUL at {pos}"
    if op == "delimiter":
        d = _pick(r, (b"\t", b" ", b";", b", ", b",,"))
        return data.replace(b",", d), f"delimiter {d!r}"
    words = list(re.finditer(rb"[A-Za-z_]{2,}", data))
    text = _pick(r, HOSTILE_TEXT).encode("utf-8", "surrogatepass")
    if not words:
        return data + text, "hostile text appended"
    m = _pick(r, words)
    return data[: m.start()] + text + data[m.end() :], f"word {m.group().decode()!r} -> hostile text"


def mutate_text(r: random.Random, data: bytes) -> tuple[bytes, str]:
    f = _pick(
        r, (t_number, t_number, t_number, t_lines, t_lines, t_encoding, t_encoding, m_truncate, m_bitflip)
    )
    return f(r, data)


def _json_paths(node: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    yield path
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _json_paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:50]):
            yield from _json_paths(v, (*path, i))


def mutate_json_value(r: random.Random, doc: Any) -> tuple[Any, str]:
    """Replace, delete or duplicate one node of a parsed JSON document."""
    paths = list(_json_paths(doc))
    path = _pick(r, paths)
    if not path:
        return _pick(r, JSON_VALUES), "the document replaced"
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    op = _pick(r, ("replace", "replace", "replace", "delete", "duplicate", "wrap"))
    where = "/".join(str(p) for p in path)
    if op == "delete":
        del parent[key]
        return doc, f"{where}: deleted"
    if op == "duplicate" and isinstance(parent, list):
        parent.insert(key, json.loads(json.dumps(parent[key])))
        return doc, f"{where}: duplicated"
    if op == "wrap":
        parent[key] = [parent[key]]
        return doc, f"{where}: wrapped in a list"
    value = _pick(r, JSON_VALUES)
    parent[key] = value
    return doc, f"{where} -> {json.dumps(value)[:30]}"


def mutate_json(r: random.Random, data: bytes) -> tuple[bytes, str]:
    if r.random() < 0.25:
        return mutate_text(r, data)
    try:
        doc = json.loads(data)
    except ValueError:
        return mutate_text(r, data)
    doc, desc = mutate_json_value(r, doc)
    return json.dumps(doc).encode(), desc


XML_ATTR = re.compile(rb'(\w+)="([^"]*)"')
XML_VALUES = (
    "nan",
    "-1",
    "many",
    "",
    "1e999",
    "99999999999999999999",
    "0",
    "inf",
    "x",
    "&lt;b&gt;",
    "2.5",
    "-0",
)


def mutate_xml(r: random.Random, data: bytes) -> tuple[bytes, str]:
    op = _pick(r, ("attr", "attr", "attr", "drop_attr", "drop_element", "cover", "entity", "text"))
    attrs = list(XML_ATTR.finditer(data))
    if op in ("attr", "drop_attr") and attrs:
        m = _pick(r, attrs)
        if op == "drop_attr":
            return data[: m.start()] + data[m.end() :], f"attribute {m.group(1).decode()} dropped"
        v = _pick(r, XML_VALUES)
        return data[: m.start(2)] + v.encode() + data[m.end(2) :], f"{m.group(1).decode()}={v!r}"
    if op == "drop_element":
        els = list(re.finditer(rb"<(box|track|image|version|attribute)\b[^>]*?(/>|>.*?</\1>)", data, re.S))
        if els:
            m = _pick(r, els)
            return data[: m.start()] + data[m.end() :], f"<{m.group(1).decode()}> at {m.start()} dropped"
    if op == "cover":
        covers = list(re.finditer(rb'(<attribute name="cover">)([^<]*)(</attribute>)', data))
        if covers:
            m = _pick(r, covers)
            v = _pick(r, XML_VALUES)
            return data[: m.start(2)] + v.encode() + data[m.end(2) :], f"cover -> {v!r}"
    if op == "entity":
        doctype = b'<!DOCTYPE annotations [<!ENTITY e "5"><!ENTITY big "' + b"x" * 1000 + b'">]>'
        body = data.split(b"?>", 1)[-1] if data.startswith(b"<?xml") else data
        return b'<?xml version="1.0"?>' + doctype + body.replace(
            b'frame="0"', b'frame="&e;"', 1
        ), "DOCTYPE with entities"
    return mutate_text(r, data)


# --------------------------------------------------------------------------------------------------
# MCAP messages: rebuild a recording with one message, channel, schema or metadata record changed


@dataclass
class Msg:
    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class McapContent:
    messages: list[Msg]
    metadata: list[tuple[str, dict[str, str]]]


def read_mcap(data: bytes) -> McapContent:
    from mcap.reader import make_reader

    reader = make_reader(io.BytesIO(data))
    msgs = [
        Msg(c.topic, s.name if s else "", s.encoding if s else "", bytes(s.data) if s else b"", c.message_encoding,
            m.log_time, m.publish_time, bytes(m.data))
        for s, c, m in reader.iter_messages(log_time_order=False)
    ]  # fmt: skip
    meta = [(m.name, dict(m.metadata)) for m in make_reader(io.BytesIO(data)).iter_metadata()]
    return McapContent(msgs, meta)


def write_mcap(content: McapContent, *, compression: str = "zstd", chunk_size: int = 1 << 20) -> bytes:
    from mcap.writer import CompressionType, Writer

    buf = io.BytesIO()
    w = Writer(buf, chunk_size=chunk_size, compression=CompressionType[compression.upper()])
    w.start(profile="ros2", library="fuzz")
    schemas: dict[tuple[str, str, bytes], int] = {}
    channels: dict[tuple[str, str, int], int] = {}
    for i, m in enumerate(content.messages):
        sid = 0
        if m.schema_name or m.schema_encoding:
            key = (m.schema_name, m.schema_encoding, m.schema_data)
            if key not in schemas:
                schemas[key] = w.register_schema(m.schema_name, m.schema_encoding, m.schema_data)
            sid = schemas[key]
        ckey = (m.topic, m.message_encoding, sid)
        if ckey not in channels:
            channels[ckey] = w.register_channel(m.topic, m.message_encoding, sid)
        w.add_message(channels[ckey], log_time=m.log_time % 2**64, data=m.data,
                      publish_time=m.publish_time % 2**64, sequence=i % 2**32)  # fmt: skip
    for name, meta in content.metadata:
        w.add_metadata(name, meta)
    w.finish()
    return buf.getvalue()


def _ros2_codec(m: Msg) -> tuple[Callable[[bytes], Any], Callable[[Any], bytes]] | None:
    from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

    if m.message_encoding != "cdr" or m.schema_encoding != "ros2msg":
        return None
    try:
        text = m.schema_data.decode()
        return generate_dynamic(m.schema_name, text)[m.schema_name], serialize_dynamic(m.schema_name, text)[
            m.schema_name
        ]
    except Exception:  # noqa: BLE001 - a schema the mutations already broke: no codec
        return None


def _leaves(obj: Any, path: str = "") -> Iterator[tuple[Any, str, str, Any]]:
    """``(parent, attribute, path, value)`` of a decoded ROS 2 message's fields (lists by index)."""
    for name in getattr(obj, "__slots__", ()):
        value = getattr(obj, name)
        p = f"{path}.{name}" if path else name
        if hasattr(value, "__slots__"):
            yield from _leaves(value, p)
        else:
            yield obj, name, p, value


def _mutated_leaf(r: random.Random, value: Any) -> Any:
    if isinstance(value, bool):
        return not value
    if isinstance(value, float):
        return _pick(r, (float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 0.0, -1.0, 5e-324))
    if isinstance(value, int):
        return _pick(r, INTS)
    if isinstance(value, str):
        return _pick(
            r, (*HOSTILE_TEXT, *IMAGE_FORMATS, "rgb8", "bgr8", "mono16", "16UC1", "32FC1", "yuv422", "bgra8")
        )
    if isinstance(value, bytes | bytearray):
        return _pick(r, (b"", bytes(value[: len(value) // 2]), bytes(value) * 2, bytes(7)))
    if isinstance(value, list | np.ndarray):
        v = list(value)
        op = r.randrange(4)
        if op == 0 and v:
            v[r.randrange(len(v))] = _mutated_leaf(r, v[0]) if not hasattr(v[0], "__slots__") else v[0]
        elif op == 1:
            v = v[: r.randrange(len(v) + 1)]
        elif op == 2:
            v = v + v
        else:
            v = [float("nan")] * len(v) if v and isinstance(v[0], float) else []
        return v
    return value


def s_ros2_field(r: random.Random, c: McapContent) -> str:
    """One field of a CDR message (a size, an encoding, a K entry, a position, a frame id) replaced."""
    candidates = [i for i, m in enumerate(c.messages) if m.message_encoding == "cdr"]
    r.shuffle(candidates)
    for i in candidates[:4]:
        m = c.messages[i]
        codec = _ros2_codec(m)
        if codec is None:
            continue
        dec, enc = codec
        try:
            obj = dec(m.data)
        except Exception:  # noqa: BLE001 - already broken
            continue
        leaves = list(_leaves(obj))
        if not leaves:
            continue
        for _ in range(_pick(r, (1, 1, 2, 3))):
            parent, name, path, value = _pick(r, leaves)
            setattr(parent, name, _mutated_leaf(r, value))
        try:
            m.data = enc(obj)
        except Exception:  # noqa: BLE001 - a value its type cannot hold (an int over 32 bits): try another
            continue
        return f"{m.topic} #{i} ({m.schema_name}): {path} changed"
    return s_payload(r, c)


def s_json_field(r: random.Random, c: McapContent) -> str:
    """A node of a JSON message (Foxglove JSON, the project's keypoints, gt boxes, annotations) changed."""
    js = [i for i, m in enumerate(c.messages) if m.message_encoding == "json"]
    if not js:
        return s_ros2_field(r, c)
    i = _pick(r, js)
    m = c.messages[i]
    try:
        doc = json.loads(m.data)
    except ValueError:
        return s_payload(r, c)
    doc, desc = mutate_json_value(r, doc)
    m.data = json.dumps(doc).encode()
    return f"{m.topic} #{i}: {desc}"


def _embedded_image(m: Msg) -> tuple[int, int] | None:
    for magic in (PNG_MAGIC, b"\xff\xd8\xff", b"RIFF"):
        at = m.data.find(magic)
        if at >= 0:
            return at, len(m.data)
    return None


def s_image_header(r: random.Random, c: McapContent) -> str:
    """The PNG / JPEG / WebP inside an image message: its declared size, depth, lengths."""
    imgs = [
        i for i, m in enumerate(c.messages) if _embedded_image(m) or m.schema_name.endswith("CompressedImage")
    ]
    if not imgs:
        return s_ros2_field(r, c)
    i = _pick(r, imgs)
    m = c.messages[i]
    if m.message_encoding == "json":
        try:
            doc = json.loads(m.data)
            raw = base64.b64decode(doc["data"])
        except (ValueError, KeyError, TypeError):
            return s_payload(r, c)
        new, desc = mutate_image(r, raw)
        doc["data"] = base64.b64encode(new).decode()
        m.data = json.dumps(doc).encode()
        return f"{m.topic} #{i}: {desc}"
    found = _embedded_image(m)
    if found is None:
        return s_payload(r, c)
    at, _ = found
    tail = m.data[at:]
    # compressedDepth: keep its 12-byte header with the PNG
    start = at - 12 if at >= 12 and "compressedDepth" in m.schema_name + str(m.data[:80]) else at
    new, desc = mutate_image(r, m.data[start:])
    if len(new) == len(m.data) - start:
        m.data = m.data[:start] + new
    else:  # a length change: keep the CDR/protobuf framing by padding or cutting to the old length
        m.data = m.data[:start] + (new + bytes(len(tail)))[: len(m.data) - start]
        desc += " (length kept)"
    return f"{m.topic} #{i}: {desc}"


def s_payload(r: random.Random, c: McapContent) -> str:
    if not c.messages:
        return s_metadata(r, c)
    i = r.randrange(len(c.messages))
    m = c.messages[i]
    op = r.randrange(3)
    if op == 0:
        m.data, desc = m_bitflip(r, m.data)
    elif op == 1:
        m.data, desc = m_truncate(r, m.data)
    else:
        m.data, desc = m_splat(r, m.data)
    return f"{m.topic} #{i} payload: {desc}"


def s_schema(r: random.Random, c: McapContent) -> str:
    """A topic's schema name, schema encoding, message encoding or schema text changed (all its messages)."""
    if not c.messages:
        return s_metadata(r, c)
    topics = sorted({m.topic for m in c.messages})
    topic = _pick(r, topics)
    ms = [m for m in c.messages if m.topic == topic]
    op = _pick(r, ("other", "name", "encoding", "message_encoding", "text", "text"))
    if op == "other":
        donor = _pick(r, c.messages)
        for m in ms:
            m.schema_name, m.schema_encoding, m.schema_data = (
                donor.schema_name,
                donor.schema_encoding,
                donor.schema_data,
            )
        return f"{topic}: the schema of {donor.topic} ({donor.schema_name})"
    if op == "name":
        new = _pick(r, ROS_TYPES)
        for m in ms:
            m.schema_name = new
        return f"{topic}: schema name -> {new!r}"
    if op == "encoding":
        new = _pick(r, SCHEMA_ENCODINGS)
        for m in ms:
            m.schema_encoding = new
        return f"{topic}: schema encoding -> {new!r}"
    if op == "message_encoding":
        new = _pick(r, MESSAGE_ENCODINGS)
        for m in ms:
            m.message_encoding = new
        return f"{topic}: message encoding -> {new!r}"
    data = ms[0].schema_data
    if ms[0].schema_encoding == "ros2msg" and r.random() < 0.7:
        lines = data.split(b"\n")
        i = r.randrange(len(lines))
        what = _pick(r, ("delete", "type", "array", "garbage"))
        if what == "delete":
            del lines[i]
        elif what == "type":
            lines[i] = re.sub(
                rb"^\S+", _pick(r, (b"uint99", b"float128", b"string<=3", b"int8", b"Foo")), lines[i]
            )
        elif what == "array":
            lines[i] = re.sub(rb"^(\S+)", rb"\1[3]", lines[i])
        else:
            lines[i] = b"=== )( ==="
        new_data = b"\n".join(lines)
        desc = f"{topic}: schema line {i}: {what}"
    else:
        new_data, desc = mutate_bytes(r, data)
        desc = f"{topic}: schema data: {desc}"
    for m in ms:
        m.schema_data = new_data
    return desc


def s_times(r: random.Random, c: McapContent) -> str:
    if not c.messages:
        return s_metadata(r, c)
    op = _pick(r, ("extreme", "same", "reverse", "drop", "duplicate", "drop_topic"))
    if op == "extreme":
        i = r.randrange(len(c.messages))
        t = _pick(r, (0, 1, 2**63, 2**64 - 1, 2**62))
        c.messages[i].log_time = t
        return f"message {i}: log time {t}"
    if op == "same":
        for m in c.messages:
            m.log_time = T0
        return "every message at one log time"
    if op == "reverse":
        for m, t in zip(c.messages, [m.log_time for m in reversed(c.messages)], strict=True):
            m.log_time = t
        return "log times reversed"
    if op == "drop":
        i = r.randrange(len(c.messages))
        del c.messages[i]
        return f"message {i} dropped"
    if op == "duplicate":
        i = r.randrange(len(c.messages))
        c.messages.insert(i, Msg(**vars(c.messages[i])))
        return f"message {i} twice"
    topic = _pick(r, sorted({m.topic for m in c.messages}))
    c.messages = [m for m in c.messages if m.topic != topic]
    return f"topic {topic} dropped"


def s_metadata(r: random.Random, c: McapContent) -> str:
    """A metadata record: a value (JSON values mutated as JSON), a hostile name or key, a record added."""
    if c.metadata and r.random() < 0.7:
        i = r.randrange(len(c.metadata))
        name, meta = c.metadata[i]
        if meta:
            key = _pick(r, sorted(meta))
            value = meta[key]
            try:
                doc = json.loads(value)
                new_doc, desc = mutate_json_value(r, doc)
                meta[key] = json.dumps(new_doc)
            except ValueError:
                meta[key] = _pick(r, (*HOSTILE_TEXT, *TEXT_NUMBERS))
                desc = "text"
            return f"metadata {name}.{key}: {desc}"
    name = _pick(
        r,
        (
            "handover_studio.scenario",
            "handover_studio.labels",
            "handover_studio.calibration",
            *HOSTILE_TEXT[:4],
        ),
    )
    c.metadata.append(
        (
            name,
            {
                _pick(r, ("tracks", "scenario", "K", HOSTILE_TEXT[0])): _pick(
                    r, (*HOSTILE_TEXT, "[", "{}", "[1]", "nan")
                )
            },
        )
    )
    return f"metadata {name[:30]!r} added"


def s_topic(r: random.Random, c: McapContent) -> str:
    if not c.messages:
        return s_metadata(r, c)
    topic = _pick(r, sorted({m.topic for m in c.messages}))
    new = _pick(r, ("/" + HOSTILE_TEXT[0], HOSTILE_TEXT[1], "", "/", "/camera/color/image_raw/compressed",
                    "/camera/depth/image_raw", "/gt_box", "x" * 3000, "/a\x1b[2Jb"))  # fmt: skip
    for m in c.messages:
        if m.topic == topic:
            m.topic = new
    return f"topic {topic} -> {new[:30]!r}"


SEMANTIC: tuple[Callable[[random.Random, McapContent], str], ...] = (
    s_ros2_field, s_ros2_field, s_ros2_field, s_json_field, s_image_header, s_image_header, s_image_header,
    s_payload, s_schema, s_schema, s_times, s_metadata, s_topic,
)  # fmt: skip


def mutate_mcap(r: random.Random, data: bytes) -> tuple[bytes, str]:
    """Half the time a rebuilt recording with one message/channel/schema/metadata change, else bytes."""
    if r.random() < 0.55:
        try:
            content = read_mcap(data)
        except Exception:  # noqa: BLE001 - a base the library cannot read (a hostile one): mutate its bytes
            content = None
        if content is not None:
            desc = _pick(r, SEMANTIC)(r, content)
            compression = _pick(r, ("zstd", "lz4", "none"))
            chunk = _pick(r, (512, 4096, 1 << 20))
            try:
                return write_mcap(
                    content, compression=compression, chunk_size=chunk
                ), f"{desc} [{compression}]"
            except Exception as e:  # noqa: BLE001 - the mcap writer refused the change: say so, mutate bytes
                desc = f"({type(e).__name__} rebuilding) "
        else:
            desc = ""
    else:
        desc = ""
    new, d = _pick(r, MCAP_BYTE_MUTATORS)(r, data)
    return new, desc + d


# --------------------------------------------------------------------------------------------------
# ROS 1 bags: record header and data lengths, header fields

ROSBAG_MAGIC = b"#ROSBAG V2.0\n"


def bag_records(data: bytes) -> list[tuple[int, int, int, int]]:
    """``(offset, header_len, data_len_offset, data_len)`` of a ROS 1 bag's top-level records."""
    out, pos = [], len(ROSBAG_MAGIC)
    while pos + 8 <= len(data):
        (hl,) = struct.unpack_from("<I", data, pos)
        if pos + 8 + hl > len(data):
            break
        (dl,) = struct.unpack_from("<I", data, pos + 4 + hl)
        out.append((pos, hl, pos + 4 + hl, dl))
        pos += 8 + hl + dl
    return out


def mutate_bag(r: random.Random, data: bytes) -> tuple[bytes, str]:
    recs = bag_records(data)
    if not recs or r.random() < 0.35:
        return mutate_bytes(r, data)
    pos, hl, dlo, dl = _pick(r, recs)
    b = bytearray(data)
    op = _pick(r, ("header_len", "data_len", "field", "field", "field_len"))
    if op == "header_len":
        new = _pick(r, (0, 1, hl - 1, hl + 1, 2**31, 2**32 - 1))
        _set(b, pos, "<I", new % 2**32)
        return bytes(b), f"bag record at {pos}: header length {hl} -> {new}"
    if op == "data_len":
        new = _pick(r, (0, 1, dl - 1, dl + 1, 2**31, 2**32 - 1))
        _set(b, dlo, "<I", new % 2**32)
        return bytes(b), f"bag record at {pos}: data length {dl} -> {new}"
    # header fields: u32 length, then name=value
    fields, p = [], pos + 4
    while p + 4 <= pos + 4 + hl:
        (fl,) = struct.unpack_from("<I", data, p)
        body = data[p + 4 : p + 4 + fl]
        name = body.split(b"=", 1)[0]
        fields.append((p, fl, name))
        p += 4 + fl
    if not fields:
        return mutate_bytes(r, data)
    p, fl, name = _pick(r, fields)
    if op == "field_len":
        new = _pick(r, (0, 1, fl + 1, 2**31))
        _set(b, p, "<I", new)
        return bytes(b), f"bag field {name.decode(errors='replace')} at {p}: length {fl} -> {new}"
    vstart = p + 4 + len(name) + 1
    vlen = fl - len(name) - 1
    if vlen in (4, 8):
        fmt = "<I" if vlen == 4 else "<Q"
        new = _pick(r, (0, 1, 2**31, 2**32 - 1, len(data), len(data) * 2)) % (2**32 if vlen == 4 else 2**64)
        _set(b, vstart, fmt, new)
        return bytes(b), f"bag field {name.decode(errors='replace')} -> {new}"
    if vlen > 0:
        new_v = _pick(r, (b"bz2", b"lz4", b"none", b"zzz", b"\xff" * vlen))[:vlen].ljust(vlen, b"\x00")
        b[vstart : vstart + vlen] = new_v
        return bytes(b), f"bag field {name.decode(errors='replace')} -> {bytes(new_v)[:12]!r}"
    return mutate_bytes(r, data)


# --------------------------------------------------------------------------------------------------
# The corpus: small real inputs, built once


def _encode(ext: str, img: np.ndarray, params: Sequence[int] = ()) -> bytes:
    import cv2

    ok, buf = cv2.imencode(ext, img, list(params))
    assert ok, ext
    return buf.tobytes()


def _real_rgb(n: int, w: int, h: int) -> list[np.ndarray]:
    """``n`` small RGB crops of real frames (OTB Coke, the CHOC frame), or textured noise without ../shared."""
    import cv2

    out: list[np.ndarray] = []
    frames = sorted((DATA / "otb_coke" / "img").glob("*.jpg"))[:n]
    for i, p in enumerate(frames):
        bgr = cv2.imread(str(p))
        if bgr is not None:
            crop = bgr[120 + 3 * i : 120 + 3 * i + 4 * h, 220 : 220 + 4 * w]
            out.append(
                cv2.cvtColor(cv2.resize(crop, (w, h), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
            )
    rng = np.random.default_rng(5)
    while len(out) < n:
        noise = (rng.random((h, w, 3)) * 255).astype(np.uint8)
        out.append(cv2.GaussianBlur(noise, (0, 0), 1.5))
    return out


def _real_depth(w: int, h: int) -> np.ndarray:
    import cv2

    found = sorted((DATA / "rgbd_mug" / "depth").glob("*.png"))[:1]  # uint16 millimetres
    d = cv2.imread(str(found[0]), cv2.IMREAD_UNCHANGED) if found else None
    if d is None or d.dtype != np.uint16 or d.ndim != 2:
        yy, xx = np.mgrid[0:h, 0:w]
        return (600 + 3 * xx + 2 * yy).astype(np.uint16)
    y0, x0 = d.shape[0] // 3, d.shape[1] // 3
    return cv2.resize(d[y0 : y0 + 4 * h, x0 : x0 + 4 * w], (w, h), interpolation=cv2.INTER_NEAREST)


@dataclass
class LabelBase:
    fmt: str
    files: dict[str, bytes]  # relative path -> bytes
    target: str  # the path given to the importer


@dataclass
class Corpus:
    root: Path
    images: dict[str, tuple[str, bytes]] = field(default_factory=dict)  # name -> (format, bytes)
    recordings: dict[str, bytes] = field(default_factory=dict)
    bags: dict[str, bytes] = field(default_factory=dict)
    labels: dict[str, LabelBase] = field(default_factory=dict)
    sources: dict[str, dict[str, bytes]] = field(default_factory=dict)  # import-video inputs: rel -> bytes
    scene: bytes = b""
    scene_db: bytes = b""  # a label database for scene.mcap (two tracks)
    pred: bytes = b""  # GOT-10k-style tracker results for scene.mcap
    real: bool = False  # built from ../shared/data

    @property
    def colour_recordings(self) -> list[str]:
        return [k for k in self.recordings if not k.startswith("sidecar")]


def build_corpus(root: Path) -> Corpus:
    """Every base input, in ``root``. About a second."""
    import cv2

    from app.constants import TOPIC_COLOR, TOPIC_COLOR_INFO, TOPIC_DEPTH, TOPIC_JOINTS, TOPIC_TF
    from app.labels.synthetic import write_scene
    from app.recording import RecordingWriter
    from app.recording.decoders.images import encode_compressed_depth
    from pipelines.common.camera import pinhole_camera
    from pipelines.common.types import JointState, Keypoints, Transform
    from tests import hostile
    from tests.payloads import write_hostile_folder

    root.mkdir(parents=True, exist_ok=True)
    c = Corpus(root, real=(DATA / "otb_coke").is_dir())
    rgb = _real_rgb(6, 40, 30)
    depth = _real_depth(32, 24)
    bgr0 = cv2.cvtColor(rgb[0], cv2.COLOR_RGB2BGR)
    c.images = {
        "png": ("png", _encode(".png", bgr0)),
        "png_rgba": ("png", _encode(".png", cv2.cvtColor(bgr0, cv2.COLOR_BGR2BGRA))),
        "png_grey": ("png", _encode(".png", cv2.cvtColor(bgr0, cv2.COLOR_BGR2GRAY))),
        "png16": ("png", _encode(".png", depth)),
        "jpeg": ("jpeg", _encode(".jpg", bgr0, [cv2.IMWRITE_JPEG_QUALITY, 85])),
        "jpeg_progressive": ("jpeg", _encode(".jpg", bgr0, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])),
        "jpeg_grey": ("jpeg", _encode(".jpg", cv2.cvtColor(bgr0, cv2.COLOR_BGR2GRAY))),
        "webp": ("webp", _encode(".webp", bgr0, [cv2.IMWRITE_WEBP_QUALITY, 80])),
        "compressed_depth": ("16UC1; compressedDepth png", encode_compressed_depth(depth)),
    }

    def rec(name: str, write: Callable[[Any], None], **kw: Any) -> None:
        p = root / f"{name}.mcap"
        with RecordingWriter(p, **kw) as w:
            write(w)
        c.recordings[name] = p.read_bytes()

    cam = pinhole_camera(40, 30, 60.0)

    def ros2(w: Any) -> None:
        for i in range(4):
            t = T0 + i * 33_333_333
            w.write_compressed_image(TOPIC_COLOR, t, rgb[i], format="png", frame_id="cam")
            w.write_image(TOPIC_DEPTH, t, depth, encoding="16UC1", frame_id="cam")
            w.write_camera_info(TOPIC_COLOR_INFO, t, cam)
            w.write_joint_state(TOPIC_JOINTS, t, JointState(("a", "b"), np.array([0.1 * i, -0.2])))
            w.write_tf(
                TOPIC_TF,
                t,
                [Transform("world", "cam", np.array([0.0, 0.1, 1.0]), np.array([0.0, 0.0, 0.0, 1.0]))],
            )
            w.write_keypoints(
                "/keypoints",
                t,
                Keypoints(("left_wrist", "right_wrist"), np.full((2, 2), 10.0 + i), np.full(2, 0.9)),
            )

    def raw(w: Any) -> None:
        for i in range(3):
            t = T0 + i * 50_000_000
            w.write_image(
                TOPIC_COLOR.removesuffix("/compressed"),
                t,
                rgb[i],
                encoding=_pick(random.Random(i), ("rgb8", "bgr8", "bgra8")),
            )
            w.write_ros2(TOPIC_DEPTH + "/compressedDepth", t, "sensor_msgs/msg/CompressedImage",
                         {"header": {"stamp": {"sec": 1, "nanosec": i}, "frame_id": "cam"},
                          "format": "16UC1; compressedDepth png", "data": encode_compressed_depth(depth)})  # fmt: skip
            w.write_camera_info(TOPIC_COLOR_INFO, t, cam)

    def foxglove(w: Any) -> None:
        for i in range(3):
            t = T0 + i * 33_333_333
            w.write_compressed_image(TOPIC_COLOR, t, rgb[i], format="jpeg")
            w.write_image("/camera/mono", t, cv2.cvtColor(rgb[i], cv2.COLOR_RGB2GRAY), encoding="mono8")
            w.write_camera_info(TOPIC_COLOR_INFO, t, cam)

    rec("ros2", ros2, compression="none", chunk_size=4096)
    rec("raw", raw, compression="lz4", chunk_size=8192)
    rec("foxglove_pb", foxglove, profile="foxglove-protobuf", compression="none", chunk_size=4096)
    rec("foxglove_json", foxglove, profile="foxglove-json", chunk_size=4096)
    write_scene(root / "scene.mcap", N_SCENE, W, H)
    c.scene = c.recordings["scene"] = (root / "scene.mcap").read_bytes()
    # the security review's hostile recordings: oversized images, markup in every text field
    for name, path in hostile.build_all(root / "hostile").items():
        if name in ("png_30k", "raw_100k", "depth_30k", "foxglove_raw_100k"):
            c.recordings[name] = path.read_bytes()
    folder = write_hostile_folder(root / "payloads", frames=3)
    c.recordings["payloads"] = (folder.root / folder.recording).read_bytes()

    # the ROS 1 bag slice and the recording convert makes of it
    c.bags = _bag_slices(root, rgb, depth)
    from app.recording.convert import convert_bag

    (root / "spot.bag").write_bytes(c.bags["spot"])
    convert_bag(root / "spot.bag", root / "spot.mcap")
    c.recordings["spot"] = (root / "spot.mcap").read_bytes()

    _label_bases(c)
    _sources(c, rgb)
    return c


def _bag_slices(root: Path, rgb: list[np.ndarray], depth: np.ndarray) -> dict[str, bytes]:
    """A ROS 1 bag of the real Spot camera messages (each topic's one message, cropped small, three stamps),
    plus a CameraInfo; uncompressed and lz4. Without ../shared the same topics hold the fallback images."""
    import dataclasses

    import cv2
    from rosbags.rosbag1 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    real: dict[str, tuple[str, Any]] = {}
    for name in ("compressed", "raw", "compressedDepth"):
        p = DATA / "spot" / f"{name}.bag"
        if not p.is_file():
            continue
        with Reader(p) as r:
            for conn, _, data in r.messages():
                if "frontleft/image" in conn.topic and "depth" not in conn.topic:
                    continue  # the 640x480 front camera: the hand camera is enough
                real[conn.topic] = (conn.msgtype, ts.deserialize_ros1(data, conn.msgtype))

    def crop_raw(msg: Any, w: int, h: int) -> Any:
        ch = {"rgb8": 3, "bgr8": 3, "mono8": 1, "16UC1": 2}.get(msg.encoding, 1)
        arr = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)[:h, : w * ch]
        return dataclasses.replace(
            msg, height=h, width=w, step=w * ch, data=np.ascontiguousarray(arr).ravel()
        )

    def crop_compressed(msg: Any, w: int, h: int) -> Any:
        data = bytes(msg.data)
        if "compressedDepth" in msg.format:
            img = cv2.imdecode(np.frombuffer(data[12:], np.uint8), cv2.IMREAD_UNCHANGED)
            out = data[:12] + _encode(".png", np.ascontiguousarray(img[:h, :w]))
        else:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            ext = ".png" if "png" in msg.format else ".jpg"
            out = _encode(ext, np.ascontiguousarray(img[img.shape[0] // 3 :, img.shape[1] // 3 :][:h, :w]))
        return dataclasses.replace(msg, data=np.frombuffer(out, np.uint8))

    Image, CImage = ts.types["sensor_msgs/msg/Image"], ts.types["sensor_msgs/msg/CompressedImage"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    if not real:  # the same topics, made of the fallback images
        hdr = Header(0, Time(1, 0), "cam")
        real = {
            "/spot/camera/hand_color/image/compressed": ("sensor_msgs/msg/CompressedImage",
                CImage(hdr, "jpeg", np.frombuffer(_encode(".jpg", rgb[0]), np.uint8))),
            "/spot/camera/hand_mono/image": ("sensor_msgs/msg/Image",
                Image(hdr, 24, 32, "mono8", 0, 32, np.ascontiguousarray(rgb[0][:24, :32, 0]).ravel())),
            "/spot/depth/frontleft/image": ("sensor_msgs/msg/Image",
                Image(hdr, 24, 32, "16UC1", 0, 64, np.frombuffer(depth.tobytes(), np.uint8))),
        }  # fmt: skip
    CI, ROI = ts.types["sensor_msgs/msg/CameraInfo"], ts.types["sensor_msgs/msg/RegionOfInterest"]
    K = np.array([40.0, 0, 20, 0, 40.0, 15, 0, 0, 1])
    out: dict[str, bytes] = {}
    for key, compression in (("spot", None), ("spot_lz4", Writer.CompressionFormat.LZ4)):
        path = root / f"{key}_slice.bag"
        bag = Writer(path)
        if compression is not None:
            bag.set_compression(compression)
        with bag as w:
            conns = {t: w.add_connection(t, mt, typestore=ts) for t, (mt, _) in sorted(real.items())}
            info = w.add_connection(
                "/spot/camera/hand_color/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts
            )
            for i in range(3):
                t = T0 + i * 100_000_000
                for topic, (mt, msg) in sorted(real.items()):
                    small = (
                        crop_compressed(msg, 40, 30)
                        if mt.endswith("CompressedImage")
                        else crop_raw(msg, 32, 24)
                    )
                    small = dataclasses.replace(
                        small, header=dataclasses.replace(small.header, stamp=Time(1, i * 100_000_000))
                    )
                    w.write(conns[topic], t, ts.serialize_ros1(small, mt))
                ci = CI(Header(i, Time(1, i * 100_000_000), "hand"), 30, 40, "plumb_bob", np.zeros(5), K,
                        np.eye(3).ravel(), np.zeros(12), 0, 0, ROI(0, 0, 0, 0, False))  # fmt: skip
                w.write(info, t, ts.serialize_ros1(ci, "sensor_msgs/msg/CameraInfo"))
        out[key] = path.read_bytes()
    return out


def _label_bases(c: Corpus) -> None:
    """Every label format, exported from a labelled scene (two tracks; boxes, an absent run, covers), and
    the hostile label files of the security review."""
    from app.labels.formats import export_labels
    from app.labels.io import recording_info, tracks_from_store
    from app.labels.store import LabelStore

    recs = c.root / "labelled"
    recs.mkdir()
    rec = recs / "scene.mcap"
    rec.write_bytes(c.scene)
    store = LabelStore(recs, author="fuzz", session="fuzz")
    t1 = store.add_track("scene.mcap", "cup")
    store.set_box("scene.mcap", t1, 0, (5.0, 5.0, 12.0, 10.0), cover=8)
    store.mark_absent("scene.mcap", t1, 2)
    store.set_box("scene.mcap", t1, 3, (9.5, 7.0, 12.0, 10.0), cover=4)
    store.set_box("scene.mcap", t1, 6, (20.0, 12.0, 14.0, 11.0))
    t2 = store.add_track("scene.mcap", "hand")
    store.set_box("scene.mcap", t2, 1, (40.0, 20.0, 15.0, 18.0))
    store.set_box("scene.mcap", t2, 5, (44.0, 25.0, 15.0, 18.0), machine=True)
    tracks = tracks_from_store(store, "scene.mcap")
    store.close()
    c.scene_db = (recs / "handover_labels.sqlite").read_bytes()
    info = recording_info(rec)
    out = c.root / "exports"
    targets = {"got10k": "g", "mot": "m", "coco": "c.json", "cvat": "c.xml", "mcap": "s.mcap"}
    for fmt, target in targets.items():
        export_labels(fmt, tracks, info, out / target)
        base = out / target
        files = {
            str(p.relative_to(out)): p.read_bytes()
            for p in ([base] if base.is_file() else sorted(base.rglob("*")))
        }
        if fmt == "mot":
            target = "m/gt.txt"
        c.labels[fmt] = LabelBase(fmt, files, target)
    gt = c.labels["got10k"].files["g/groundtruth.txt"]
    c.pred = (
        b"\n".join(
            (line + b"\n").replace(b"5.00", b"6.00") if line else b"0,0,0,0" for line in gt.splitlines()
        )
        + b"\n"
    )
    c.labels.update({f"hostile/{k}": v for k, v in HOSTILE_LABELS.items()})


# The security review's label files that used to end in tracebacks or lose data (exit 2, one line now).
HOSTILE_LABELS: dict[str, LabelBase] = {
    "empty-groundtruth": LabelBase("got10k", {"g/groundtruth.txt": b""}, "g"),
    "got10k-not-utf8": LabelBase("got10k", {"g/groundtruth.txt": b"5,5,10,10\n\xff\xfe,1,2,3\n"}, "g"),
    "coco-no-bbox": LabelBase("coco", {"c.json": json.dumps({
        "images": [{"id": 1, "frame_index": 0, "width": W, "height": H}],
        "annotations": [{"id": 1, "image_id": 1, "track_id": 1}], "categories": [{"id": 1, "name": "cup"}]}).encode()},
        "c.json"),
    "coco-no-id": LabelBase("coco", {"c.json": json.dumps({
        "images": [{"frame_index": 0, "width": W, "height": H}],
        "annotations": [{"image_id": 1, "bbox": [5, 5, 10, 10]}]}).encode()}, "c.json"),
    "coco-int-annotation": LabelBase("coco", {"c.json": b'{"images": [{"id": 1}], "annotations": [7]}'}, "c.json"),
    "cvat-cover-many": LabelBase("cvat", {"c.xml": b'<?xml version="1.0" encoding="utf-8"?>\n<annotations><version>1.1</version>'
        b'<track id="1" label="cup"><box frame="0" xtl="5" ytl="5" xbr="20" ybr="20" keyframe="1" outside="0">'
        b'<attribute name="cover">many</attribute></box></track></annotations>'}, "c.xml"),
    "mot-nan-visibility": LabelBase("mot", {"m/gt.txt": b"1,1,5,5,10,10,1,1,nan\n"}, "m/gt.txt"),
    "mot-huge-id": LabelBase("mot", {"m/gt.txt": b"1,99999999999999999999,5,5,10,10,1,1,1\n"}, "m/gt.txt"),
    "coco-huge-track": LabelBase("coco", {"c.json": json.dumps({
        "images": [{"id": 1, "frame_index": 0}],
        "annotations": [{"id": 1, "image_id": 1, "bbox": [5, 5, 10, 10], "track_id": 10**30}]}).encode()}, "c.json"),
}  # fmt: skip


def _sources(c: Corpus, rgb: list[np.ndarray]) -> None:
    """import-video inputs: an OTB folder, a GOT-10k folder, an MJPG video, a CORSMAL-style calibration."""
    import cv2

    frames = [cv2.resize(cv2.cvtColor(x, cv2.COLOR_RGB2BGR), (W, H)) for x in rgb[:5]]
    otb = {f"otb/img/{i + 1:04d}.jpg": _encode(".jpg", f) for i, f in enumerate(frames)}
    otb["otb/groundtruth_rect.txt"] = b"".join(f"{10 + i},{8 + i},20,16\n".encode() for i in range(5))
    got = {
        f"got/{i + 1:08d}.{'png' if i % 2 else 'jpg'}": _encode(".png" if i % 2 else ".jpg", f)
        for i, f in enumerate(frames)
    }
    got["got/groundtruth.txt"] = b"".join(f"{9 + i}.5,{7 + i},20,16\n".encode() for i in range(5))
    got["got/absence.label"] = b"0\n0\n1\n0\n0\n"
    got["got/cover.label"] = b"8\n7\n0\n5\n8\n"
    video = c.root / "v.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 30, (W, H))
    for f in frames:
        vw.write(f)
    vw.release()
    calib_path = DATA / "corsmal" / "handover_c1_calib.json"
    calib: dict[str, Any] = (
        json.loads(calib_path.read_text())
        if calib_path.is_file()
        else {
            "K_rgb": [[923.6, 0.0, 649.8], [0.0, 923.5, 361.2], [0.0, 0.0, 1.0]],
            "image_width": 1280,
            "image_height": 720,
        }
    )
    s = W / calib["image_width"]
    calib["K_rgb"] = [[v * s if i < 2 else v for v in row] for i, row in enumerate(calib["K_rgb"])]
    calib["image_width"], calib["image_height"] = W, H
    c.sources = {
        "otb": otb,
        "got": got,
        "video": {"v.avi": video.read_bytes()},
        "calib": {"calib.json": json.dumps(calib).encode()},
    }


# --------------------------------------------------------------------------------------------------
# Running a case: outcomes


@dataclass(frozen=True)
class Outcome:
    kind: str  # ok | refused | failed
    detail: str = ""


VERBOSE = False  # set by -v: failures print their whole traceback


def _exception_failure(what: str, e: BaseException) -> Outcome:
    if VERBOSE:
        traceback.print_exception(e, file=sys.__stderr__)
    tb = traceback.extract_tb(e.__traceback__)[-1]
    prefix = f"{what}: " if what else ""
    return Outcome(
        FAILED, f"{prefix}{type(e).__name__}: {str(e)[:300]} ({Path(tb.filename).name}:{tb.lineno})"
    )


def _first_line(text: str) -> str:
    return text.strip().splitlines()[0][:300] if text.strip() else ""


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        if len(self.records) < 1000:
            self.records.append(record)


@contextlib.contextmanager
def _c_stderr() -> Iterator[list[str]]:
    """What C code writes on file descriptor 2 meanwhile (Python's ``sys.stderr`` is captured apart)."""
    lines: list[str] = []
    with contextlib.suppress(AttributeError, ValueError):
        sys.__stderr__.flush()  # type: ignore[union-attr]
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines += [x for x in tmp.read().decode("utf-8", "replace").splitlines() if x.strip()]


@contextlib.contextmanager
def _cli_warnings() -> Iterator[list[warnings.WarningMessage]]:
    """Record the Python warnings a real run would print on stderr (the interpreter's default filters)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.resetwarnings()
        warnings.simplefilter("default")
        for cat in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
            warnings.simplefilter("ignore", cat)
        yield caught


def _warning_failure(caught: Sequence[warnings.WarningMessage]) -> Outcome | None:
    if not caught:
        return None
    w = caught[0]
    return Outcome(
        FAILED,
        f"python warning on stderr: {w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})",
    )


def classify(rc: int | None, stderr: str) -> Outcome:
    """Exit 0: ok. Exit 2 with one stderr line besides warning lines, no traceback, not the safety net:
    refused. Anything else: failed."""
    if rc == 0:
        return Outcome(OK)
    lines = [line for line in stderr.splitlines() if line.strip()]
    errors = [line for line in lines if not WARNING_LINE.match(line) and not LIBRARY_LINE.match(line)]
    if rc is not None and rc < 0:
        return Outcome(FAILED, f"killed by signal {-rc}: {_first_line(stderr)}")
    if rc != 2:
        return Outcome(FAILED, f"exit {rc}: {_first_line(stderr)}")
    if "Traceback (most recent call last)" in stderr:
        return Outcome(FAILED, f"traceback: {[x for x in lines if x.strip()][-1][:300]}")
    if len(errors) != 1:
        return Outcome(FAILED, f"{len(errors)} stderr lines: {' | '.join(errors[:3])[:300]}")
    if SAFETY_NET in errors[0]:
        return Outcome(FAILED, errors[0][:400])
    if ": error: " not in errors[0]:
        return Outcome(FAILED, f"not an error line: {errors[0][:300]}")
    return Outcome(REFUSED, errors[0])


class Harness:
    """Runs cases in this process (``main()`` with output captured) or through the installed command."""

    def __init__(self, *, verbose: bool = False) -> None:
        import functools

        import app.cli

        self.verbose = verbose
        global VERBOSE
        VERBOSE = verbose
        self._main = app.cli.main
        self._cli = app.cli
        self._parser = functools.cache(app.cli.build_parser)
        self.log = _Collect()
        self.stdout = ""  # the last in-process run's standard output
        self.library_lines: list[str] = []  # the C-library lines of the last subprocess run

    @contextlib.contextmanager
    def active(self) -> Iterator[None]:
        """Logging goes to a collector (``main()``'s basicConfig then adds no stderr handler), the argument
        parser is built once, the models folder is set."""
        real_build = self._cli.build_parser
        self._cli.build_parser = self._parser  # type: ignore[assignment]
        root = logging.getLogger()
        root.addHandler(self.log)
        if self.verbose:  # the CLI logs the traceback behind its "internal error" line at debug level
            self.log.setLevel(logging.DEBUG)
            logging.getLogger("handover_studio.cli").setLevel(logging.DEBUG)
        env = dict(os.environ)
        if (SHARED / "models").is_dir():
            os.environ.setdefault("HANDOVER_STUDIO_MODELS", str(SHARED / "models"))
        try:
            yield
        finally:
            self._cli.build_parser = real_build  # type: ignore[assignment]
            root.removeHandler(self.log)
            os.environ.clear()
            os.environ.update(env)

    def cli(self, argv: list[str], *, strict: bool) -> Outcome:
        from app.recording.decoders.images import set_max_image_pixels

        out, err = io.StringIO(), io.StringIO()
        os.environ["HANDOVER_STUDIO_STRICT"] = "1" if strict else "0"
        rc: int | None = None
        with _cli_warnings() as caught, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = self._main(argv)
            except SystemExit as e:
                rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
            except Exception as e:  # noqa: BLE001 - an exception main() let out is a failure
                return _exception_failure("main() raised", e)
            finally:
                set_max_image_pixels(None)  # --max-image-pixels sets the limit for the process
        self.stdout = out.getvalue()
        if self.verbose:
            print(
                f"$ handover-studio {' '.join(argv)}  -> exit {rc}\n{out.getvalue()}{err.getvalue()}",
                file=sys.__stderr__,
            )
            for rec in self.log.records:
                if rec.exc_info:
                    traceback.print_exception(rec.exc_info[1], file=sys.__stderr__)
            self.log.records.clear()
        return _warning_failure(caught) or classify(rc, err.getvalue())

    def subprocess(self, argv: list[str], *, strict: bool) -> Outcome:
        exe = Path(sys.executable).with_name("handover-studio")
        cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "app.cli"]
        env = {**os.environ, "HANDOVER_STUDIO_STRICT": "1" if strict else "0"}
        try:
            p = subprocess.run([*cmd, *argv], capture_output=True, text=True, cwd=REPO, env=env, timeout=300)
        except subprocess.TimeoutExpired:
            return Outcome(FAILED, "no exit within 300 s")
        if self.verbose:
            print(
                f"$ handover-studio {' '.join(argv)}  -> exit {p.returncode}\n{p.stdout}{p.stderr}",
                file=sys.__stderr__,
            )
        self.library_lines = [x for x in p.stderr.splitlines() if LIBRARY_LINE.match(x)]
        return classify(p.returncode, p.stderr)


def read_recording(path: Path, *, strict: bool) -> Outcome:
    """Open, then every frame, the first messages of every topic and the colour stream's encoded images.
    A HandoverStudioError (a one-line message) is a refusal; any other exception a failure."""
    from app.constants import ROLE_COLOR
    from app.recording import Recording
    from pipelines.common.errors import HandoverStudioError

    os.environ["HANDOVER_STUDIO_STRICT"] = "1" if strict else "0"
    refused: list[str] = []

    def step(what: str, fn: Callable[[], Any]) -> Outcome | None:
        try:
            fn()
        except HandoverStudioError as e:
            if "\n" in str(e) or not str(e).strip():
                return Outcome(FAILED, f"{what}: a message that is not one line: {str(e)[:300]!r}")
            refused.append(f"{what}: {e}")
        except Exception as e:  # noqa: BLE001
            return _exception_failure(what, e)
        return None

    with _cli_warnings() as caught:
        try:
            rec = Recording.open(path)
        except HandoverStudioError as e:
            return (
                Outcome(REFUSED, str(e))
                if "\n" not in str(e)
                else Outcome(FAILED, f"open: not one line: {e!r}")
            )
        except Exception as e:  # noqa: BLE001
            return _exception_failure("open", e)
        with rec:
            for i in range(min(len(rec), 50)):
                bad = step(f"frame {i}", lambda i=i: rec.frame(i))  # type: ignore[misc]
                if bad:
                    return bad
            for t in rec.topics:
                for j in range(min(t.message_count, 3)):
                    bad = step(f"{t.name} message {j}", lambda t=t, j=j: rec.message(t.name, j))  # type: ignore[misc]
                    if bad:
                        return bad
            colour = rec.roles.get(ROLE_COLOR)
            if colour:
                for j in range(min(rec.topic(colour).message_count, 3)):
                    bad = step(f"encoded image {j}", lambda j=j: rec.encoded_image(colour, j))  # type: ignore[misc]
                    if bad:
                        return bad
            bad = step("at(end)", lambda: rec.at(rec.end_ns + 1))
            if bad:
                return bad
    warned = _warning_failure(caught)
    if warned:
        return warned
    return Outcome(REFUSED, refused[0]) if refused else Outcome(OK)


# --------------------------------------------------------------------------------------------------
# Targets: each case picks an input, mutates it, runs one reader or command


@dataclass
class Ctx:
    corpus: Corpus
    harness: Harness
    work: Path  # a fresh, empty folder for this case
    r: random.Random
    index: int
    info: Any  # the scene's RecordingInfo, for the importers
    via_subprocess: bool = False
    notes: list[str] = field(default_factory=list)
    library_lines: list[str] = field(default_factory=list)  # C-library lines a subprocess printed

    @property
    def strict(self) -> bool:
        return self.index % 2 == 1  # users run lenient; the test suite runs strict

    def cli(self, argv: list[str]) -> Outcome:
        if self.via_subprocess:
            o = self.harness.subprocess(argv, strict=self.strict)
            self.library_lines += self.harness.library_lines
            return o
        return self.harness.cli(argv, strict=self.strict)

    def write(self, rel: str, data: bytes) -> Path:
        p = self.work / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
        return p

    def note(self, text: str) -> None:
        self.notes.append(text)


def _recording_case(ctx: Ctx, names: Sequence[str] | None = None, as_name: str = "rec.mcap") -> Path:
    """A recording in ``work/recs/``: base ``index`` unmutated for the first cases, then a mutated one."""
    bases = list(names if names is not None else ctx.corpus.recordings)
    if ctx.index < len(bases):
        name = bases[ctx.index]
        ctx.note(f"{name} unmutated")
        return ctx.write(f"recs/{as_name}", ctx.corpus.recordings[name])
    name = _pick(ctx.r, bases)
    data, desc = mutate_mcap(ctx.r, ctx.corpus.recordings[name])
    if ctx.r.random() < 0.15:
        data, d2 = mutate_mcap(ctx.r, data)
        desc += f"; {d2}"
    ctx.note(f"{name}: {desc}")
    return ctx.write(f"recs/{as_name}", data)


def t_reader(ctx: Ctx) -> Outcome:
    return read_recording(_recording_case(ctx), strict=ctx.strict)


def t_info(ctx: Ctx) -> Outcome:
    p = _recording_case(ctx)
    as_json = ctx.r.random() < 0.5
    if not as_json:
        return ctx.cli(["info", str(p)])
    o = ctx.cli(["info", str(p), "--json"])
    if o.kind == OK and not ctx.via_subprocess:
        try:
            json.loads(ctx.harness.stdout)
        except ValueError as e:
            return Outcome(FAILED, f"info --json printed no JSON: {e}")
    return o


def _colour_names(ctx: Ctx) -> list[str]:
    return [n for n in ctx.corpus.recordings if n not in ("payloads",)]


def t_track(ctx: Ctx) -> Outcome:
    p = _recording_case(ctx, _colour_names(ctx), "scene.mcap")
    argv = ["track", str(p), "--out", str(ctx.work / "out"), *TRACK_ARGS]
    if ctx.r.random() < 0.25:  # ground truth from a (mutated) GOT-10k folder, the first box as the start
        files = dict(ctx.corpus.labels["got10k"].files)
        rel = _pick(ctx.r, sorted(files))
        files[rel], desc = mutate_text(ctx.r, files[rel])
        ctx.note(f"--gt {rel}: {desc}")
        for k, v in files.items():
            ctx.write(k, v)
        argv += ["--gt", str(ctx.work / "g"), "--init-box", "gt"]
    else:
        argv += ["--init-box", _pick(ctx.r, ("2,2,8,8", "4,3,10,9", "1.5,2.5,6,5"))]
    if ctx.r.random() < 0.3:
        argv += ["--matcher", "ncc"]
    return ctx.cli(argv)


def _label_case(ctx: Ctx, r: random.Random) -> tuple[LabelBase, dict[str, bytes], str]:
    names = list(ctx.corpus.labels)
    if ctx.index < len(names):
        b = ctx.corpus.labels[names[ctx.index]]
        return b, dict(b.files), f"{names[ctx.index]} unmutated"
    name = _pick(r, names)
    b = ctx.corpus.labels[name]
    files = dict(b.files)
    descs = []
    for _ in range(1 if r.random() < 0.8 else 2):
        rel = _pick(r, sorted(files))
        if r.random() < 0.08 and len(files) > 1 and rel != b.target:
            del files[rel]
            descs.append(f"{rel} deleted")
            continue
        data = files[rel]
        if rel.endswith(".json"):
            files[rel], d = mutate_json(r, data)
        elif rel.endswith(".xml"):
            files[rel], d = mutate_xml(r, data)
        elif rel.endswith(".mcap"):
            files[rel], d = mutate_mcap(r, data)
        else:
            files[rel], d = mutate_text(r, data)
        descs.append(f"{rel}: {d}")
    return b, files, f"{name}: {'; '.join(descs)}"


def _fresh_scene(ctx: Ctx, with_db: bool) -> Path:
    rec = ctx.write("recs/scene.mcap", ctx.corpus.scene)
    if with_db:
        ctx.write("recs/handover_labels.sqlite", ctx.corpus.scene_db)
    return rec


def t_label_parsers(ctx: Ctx) -> Outcome:
    """The importers alone: labels or a LabelError (a HandoverStudioError), nothing else."""
    from app.labels.formats import import_labels
    from pipelines.common.errors import HandoverStudioError

    base, files, desc = _label_case(ctx, ctx.r)
    ctx.note(desc)
    for rel, data in files.items():
        ctx.write(f"in/{rel}", data)
    with _cli_warnings() as caught:
        try:
            tracks = import_labels(base.fmt, ctx.work / "in" / base.target, ctx.info)
        except HandoverStudioError as e:
            o = Outcome(REFUSED, str(e)) if "\n" not in str(e) else Outcome(FAILED, f"not one line: {e!r}")
        except Exception as e:  # noqa: BLE001
            o = _exception_failure("", e)
        else:
            o = Outcome(OK, f"{len(tracks)} tracks")
    return _warning_failure(caught) or o


def t_labels_import(ctx: Ctx) -> Outcome:
    """``labels import`` of a mutated label file; an import that succeeds must then show, export in every
    format and import its own export again."""
    rec = _fresh_scene(ctx, with_db=ctx.r.random() < 0.5)
    base, files, desc = _label_case(ctx, ctx.r)
    ctx.note(desc)
    for rel, data in files.items():
        ctx.write(f"in/{rel}", data)
    argv = ["labels", "import", str(rec), "--format", base.fmt, str(ctx.work / "in" / base.target)]
    if ctx.r.random() < 0.6:
        argv.append("--replace")
    o = ctx.cli(argv)
    if o.kind != OK:
        return o
    for step in (["labels", "show", str(rec)], *(["labels", "export", str(rec), "--format", f, "--out", str(ctx.work / "e" / t)]
                 for f, t in (("got10k", "g"), ("mot", "m"), ("coco", "c.json"), ("cvat", "c.xml"), ("mcap", "s.mcap")))):  # fmt: skip
        after = ctx.cli(step)
        if after.kind != OK:
            return Outcome(
                FAILED,
                f"after a good import, {' '.join(step[:2])} {step[-3:-2]}: {after.kind} {after.detail}",
            )
    fmt, target = _pick(
        ctx.r, (("mot", "m/gt.txt"), ("coco", "c.json"), ("cvat", "c.xml"), ("mcap", "s.mcap"))
    )
    again = ctx.cli(
        ["labels", "import", str(rec), "--format", fmt, str(ctx.work / "e" / target), "--replace"]
    )
    if again.kind == FAILED or (again.kind == REFUSED and "no boxes" not in again.detail):
        return Outcome(FAILED, f"re-importing its own {fmt} export: {again.kind} {again.detail}")
    return o


def t_labels_show_export(ctx: Ctx) -> Outcome:
    """``labels show`` / ``labels export`` of a mutated recording whose database has two tracks."""
    rec = _recording_case(ctx, as_name="scene.mcap")
    ctx.write("recs/handover_labels.sqlite", ctx.corpus.scene_db)
    if ctx.r.random() < 0.4:
        return ctx.cli(["labels", "show", str(rec)])
    fmt, target = _pick(
        ctx.r, (("got10k", "g"), ("mot", "m"), ("coco", "c.json"), ("cvat", "c.xml"), ("mcap", "s.mcap"))
    )
    return ctx.cli(["labels", "export", str(rec), "--format", fmt, "--out", str(ctx.work / "e" / target)])


def t_eval(ctx: Ctx) -> Outcome:
    """``eval tracking`` with mutated tracker results, ground truth (NAME.gt/) or recording."""
    r = ctx.r
    what = "pred" if ctx.index == 0 else _pick(r, ("pred", "pred", "gt", "recording"))
    pred = ctx.corpus.pred
    if what == "recording":
        rec = _recording_case(ctx, as_name="scene.mcap")
        ctx.write("recs/handover_labels.sqlite", ctx.corpus.scene_db)
    else:
        rec = _fresh_scene(ctx, with_db=what == "pred")
        if what == "gt":
            for rel, data in ctx.corpus.labels["got10k"].files.items():
                ctx.write("recs/scene.gt/" + rel.removeprefix("g/"), data)
            rel = _pick(r, ("groundtruth.txt", "absence.label"))
            p = ctx.work / "recs" / "scene.gt" / rel
            data, desc = mutate_text(r, p.read_bytes())
            p.write_bytes(data)
            ctx.note(f"scene.gt/{rel}: {desc}")
        elif ctx.index:
            pred, desc = mutate_text(r, pred)
            ctx.note(f"scene.txt: {desc}")
    ctx.write("pred/scene.txt", pred)
    return ctx.cli(["eval", "tracking", str(rec), "--pred", f"m={ctx.work / 'pred'}"])


def t_convert(ctx: Ctx) -> Outcome:
    """``convert`` of a mutated ROS 1 bag slice; what it writes must then read."""
    names = list(ctx.corpus.bags)
    if ctx.index < len(names):
        name, data, desc = names[ctx.index], ctx.corpus.bags[names[ctx.index]], "unmutated"
    else:
        name = _pick(ctx.r, names)
        data, desc = mutate_bag(ctx.r, ctx.corpus.bags[name])
    ctx.note(f"{name}.bag: {desc}")
    bag = ctx.write("in.bag", data)
    out = ctx.work / "out.mcap"
    o = ctx.cli(["convert", str(bag), "--out", str(out)])
    if o.kind == OK and not ctx.via_subprocess:
        read = read_recording(out, strict=ctx.strict)
        if read.kind == FAILED:
            return Outcome(FAILED, f"convert wrote a recording that fails to read: {read.detail}")
    elif o.kind == REFUSED and out.exists():
        return Outcome(FAILED, f"a refused convert left {out.name}: {o.detail}")
    return o


def t_import_video(ctx: Ctx) -> Outcome:
    """``import-video`` of an image folder (OTB, GOT-10k) or a video with one file mutated, maybe a
    (mutated) calibration, odd options; what it writes must then read."""
    r = ctx.r
    kind = _pick(r, ("otb", "otb", "got", "got", "video"))
    files = dict(ctx.corpus.sources[kind])
    argv: list[str] = []
    desc = "unmutated"
    if ctx.index >= 3:
        rel = _pick(r, sorted(files))
        data = files[rel]
        if rel.endswith((".jpg", ".png")):
            files[rel], desc = mutate_image(r, data)
        elif rel.endswith(".avi"):
            files[rel], desc = mutate_bytes(r, data)
        elif r.random() < 0.1:
            del files[rel]
            desc = "deleted"
        else:
            files[rel], desc = mutate_text(r, data)
        desc = f"{rel}: {desc}"
    for k, v in files.items():
        ctx.write(k, v)
    if r.random() < 0.3:
        calib, d = ctx.corpus.sources["calib"]["calib.json"], "calibration"
        if r.random() < 0.6:
            calib, d = mutate_json(r, calib)
            d = f"calibration: {d}"
        argv += ["--calib", str(ctx.write("calib.json", calib))]
        desc += f"; {d}"
    if r.random() < 0.3:
        opt = _pick(r, ("--resize", "--fps", "--quality", "--hfov"))
        val = _pick(r, ("32", "16", "1", "200", "0.5", "30", "95", "10000", "nan", "-5", "1e9"))
        argv += [opt, val]
        desc += f"; {opt} {val}"
    ctx.note(f"{kind}: {desc}")
    src = ctx.work / ("v.avi" if kind == "video" else kind)
    out = ctx.work / "out" / "v.mcap"
    o = ctx.cli(["import-video", str(src), "--out", str(out), *argv])
    if o.kind == OK and not ctx.via_subprocess:
        read = read_recording(out, strict=ctx.strict)
        if read.kind == FAILED:
            return Outcome(FAILED, f"import-video wrote a recording that fails to read: {read.detail}")
    elif o.kind == REFUSED and out.exists():
        return Outcome(FAILED, f"a refused import-video left {out.name}: {o.detail}")
    return o


def t_decoders(ctx: Ctx) -> Outcome:
    """The image decoders alone on mutated PNG, JPEG, WebP and compressedDepth bytes, and raw images with
    mutated fields: an array within the pixel limit, or a DecodeError / HandoverStudioError."""
    from app.recording.decoders.images import (
        RAW_ENCODINGS,
        compressed_to_array,
        max_image_pixels,
        raw_to_array,
    )
    from app.recording.errors import DecodeError
    from pipelines.common.errors import HandoverStudioError

    r = ctx.r
    if r.random() < 0.25:
        w, h = _pick(r, (*INTS, 4, 5)), _pick(r, (*INTS, 3, 4))
        enc = _pick(r, (*sorted(RAW_ENCODINGS), "yuv422", "", "RGB8", "8UC3"))
        step = _pick(r, (0, w, w * 3, w * 2, w * 4, w * 3 + 1, 2**31))
        nbytes = _pick(r, (0, step * h, step * h - 1, 64, 4096)) if step * h < 1 << 24 else 4096
        kw = {"width": w, "height": h, "encoding": enc, "step": step, "data": bytes(max(0, min(nbytes, 1 << 24))),
              "is_bigendian": r.random() < 0.3}  # fmt: skip
        ctx.note(f"raw {enc!r} {w}x{h} step {step} data {len(kw['data'])}")
        fn: Callable[[], np.ndarray] = lambda: raw_to_array(**kw)  # noqa: E731
    else:
        names = sorted(ctx.corpus.images)
        name = names[ctx.index] if ctx.index < len(names) else _pick(r, names)
        fmt, data = ctx.corpus.images[name]
        desc = "unmutated"
        if ctx.index >= len(names):
            data, desc = mutate_image(r, data)
            if r.random() < 0.2:
                fmt = _pick(r, IMAGE_FORMATS)
        ctx.note(f"{name} as {fmt!r}: {desc}")
        fn = lambda: compressed_to_array(fmt, data)  # noqa: E731
    with _cli_warnings() as caught:
        try:
            arr = fn()
        except (DecodeError, HandoverStudioError) as e:
            o = Outcome(REFUSED, str(e))
        except Exception as e:  # noqa: BLE001
            o = _exception_failure("", e)
        else:
            pixels = arr.shape[0] * arr.shape[1] if arr.ndim >= 2 else 0
            o = (
                Outcome(OK)
                if pixels <= max_image_pixels()
                else Outcome(FAILED, f"decoded {arr.shape} over the limit")
            )
    return _warning_failure(caught) or o


TARGETS: dict[str, Callable[[Ctx], Outcome]] = {
    "decoders": t_decoders,
    "reader": t_reader,
    "info": t_info,
    "track": t_track,
    "label-parsers": t_label_parsers,
    "labels-import": t_labels_import,
    "labels-show-export": t_labels_show_export,
    "eval": t_eval,
    "convert": t_convert,
    "import-video": t_import_video,
}
SUBPROCESS_TARGETS = ("info", "track", "labels-import", "labels-show-export", "convert", "import-video")


# --------------------------------------------------------------------------------------------------
# Campaigns


@dataclass(frozen=True)
class CaseResult:
    target: str
    index: int
    description: str
    outcome: Outcome
    cpu_s: float
    subprocess: bool = False
    c_stderr: tuple[str, ...] = ()  # lines C libraries wrote on stderr during the case

    def repro(self, seed: int) -> str:
        sub = " --subprocess" if self.subprocess else ""
        return f"python -m tests.fuzz --seed {seed} --target {self.target} --case {self.index}{sub} -v"


class Fuzzer:
    """The corpus and the harness; runs cases by (target, index) under one seed."""

    def __init__(self, root: Path, seed: int, *, verbose: bool = False) -> None:
        from app.labels.io import recording_info

        self.root = root
        self.seed = seed
        self.corpus = build_corpus(root / "corpus")
        self.harness = Harness(verbose=verbose)
        self.info = recording_info(root / "corpus" / "scene.mcap")
        self._rss0 = _peak_rss_mb()

    def case(self, target: str, index: int, *, via_subprocess: bool = False) -> CaseResult:
        work = self.root / "case"
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir(parents=True)
        r = random.Random(f"{self.seed}:{target}:{index}")
        ctx = Ctx(self.corpus, self.harness, work, r, index, self.info, via_subprocess)
        cwd = os.getcwd()
        t0 = time.process_time()
        try:
            with self.harness.active(), _c_stderr() as c_lines:
                outcome = TARGETS[target](ctx)
        finally:
            os.chdir(cwd)
        if self.harness.verbose and c_lines:
            print("\n".join(["C libraries wrote on stderr:", *c_lines]), file=sys.__stderr__)
        cpu = time.process_time() - t0
        rss = _peak_rss_mb()
        if rss > self._rss0 + RSS_GROWTH_MB:
            outcome = Outcome(FAILED, f"peak RSS rose to {rss:.0f} MB (from {self._rss0:.0f} MB)")
            self._rss0 = rss
        if self.harness.verbose:
            print(f"case folder kept: {work}", file=sys.__stderr__)
        else:
            shutil.rmtree(work, ignore_errors=True)
        c_lines += ctx.library_lines
        return CaseResult(target, index, "; ".join(ctx.notes), outcome, cpu, via_subprocess, tuple(c_lines))

    def run(
        self,
        targets: Sequence[str],
        *,
        cases: dict[str, int] | int | None = None,
        seconds: float | None = None,
        start: int = 0,
        progress: Callable[[CaseResult], None] | None = None,
    ) -> list[CaseResult]:
        """Round robin over ``targets``: ``cases`` per target, or until ``seconds`` of CPU time."""
        want = {t: (cases if isinstance(cases, int) else (cases or {}).get(t, 0)) for t in targets}
        results: list[CaseResult] = []
        t0 = time.process_time()
        i = start
        while True:
            active = [t for t in targets if seconds is not None or i - start < want[t]]
            if not active or (seconds is not None and time.process_time() - t0 >= seconds):
                return results
            for t in active:
                res = self.case(t, i)
                results.append(res)
                if progress:
                    progress(res)
            i += 1


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def table(results: Sequence[CaseResult]) -> str:
    rows: list[tuple[str, ...]] = [
        ("target", "cases", "succeeded", "refused (1 line)", "failed", "C-lib stderr", "CPU s")
    ]
    names = list(dict.fromkeys(r.target + (" (subprocess)" if r.subprocess else "") for r in results))
    total = [0, 0, 0, 0, 0, 0.0]
    for n in names:
        rs = [r for r in results if r.target + (" (subprocess)" if r.subprocess else "") == n]
        counts = [len(rs), *(sum(r.outcome.kind == k for r in rs) for k in (OK, REFUSED, FAILED))]
        counts.append(sum(bool(r.c_stderr) for r in rs))
        cpu = sum(r.cpu_s for r in rs)
        rows.append((n, *map(str, counts), f"{cpu:.1f}"))
        total = [a + b for a, b in zip(total, [*counts, cpu], strict=True)]
    rows.append(("all", *(str(int(x)) for x in total[:5]), f"{total[5]:.1f}"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]

    def fmt(row: Sequence[str]) -> str:
        return "  ".join(
            c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))
        )

    return "\n".join([fmt(rows[0]), "  ".join("-" * w for w in widths), *map(fmt, rows[1:])])


def failures(results: Sequence[CaseResult], seed: int) -> str:
    return "\n".join(
        f"{r.target} #{r.index}: {r.outcome.detail}\n    input: {r.description}\n    again: {r.repro(seed)}"
        for r in results
        if r.outcome.kind == FAILED
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.fuzz", description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seconds", type=float, default=None, help="CPU seconds to fuzz for (round robin)")
    p.add_argument("--cases", type=int, default=None, help="cases per target (instead of --seconds)")
    p.add_argument("--target", action="append", choices=sorted(TARGETS), help="only this target (repeatable)")
    p.add_argument("--case", type=int, default=None, help="run case N of each --target alone")
    p.add_argument("--start", type=int, default=0, help="first case index (skip the unmutated ones with 20)")
    p.add_argument("--subprocess", action="store_true", help="with --case: through the installed command")
    p.add_argument("--keep", action="store_true", help="keep the work folder (printed)")
    p.add_argument("-v", "--verbose", action="store_true", help="print each command's output")
    args = p.parse_args(argv)
    targets = args.target or list(TARGETS)
    root = Path(tempfile.mkdtemp(prefix="handover-fuzz-"))
    try:
        t0 = time.process_time()
        fz = Fuzzer(root, args.seed, verbose=args.verbose)
        print(
            f"corpus built in {time.process_time() - t0:.1f} s CPU ({'real data from ../shared' if fz.corpus.real else 'no ../shared: synthetic images'})"
        )
        if args.case is not None:
            results = [fz.case(t, args.case, via_subprocess=args.subprocess) for t in targets]
            for res in results:
                print(
                    f"{res.target} #{res.index}: {res.outcome.kind}: {res.outcome.detail}\n    input: {res.description}"
                )
            return 1 if any(r.outcome.kind == FAILED for r in results) else 0
        seconds = args.seconds if args.seconds is not None else (None if args.cases else 60.0)

        def progress(res: CaseResult) -> None:
            if res.outcome.kind == FAILED:
                print(
                    f"FAILED {res.target} #{res.index}: {res.outcome.detail}\n    input: {res.description}",
                    flush=True,
                )

        results = fz.run(targets, cases=args.cases, seconds=seconds, start=args.start, progress=progress)
        print(f"\nseed {args.seed}, {len(results)} cases, peak RSS {_peak_rss_mb():.0f} MB\n")
        print(table(results))
        bad = failures(results, args.seed)
        if bad:
            print("\nfailures:\n" + bad)
        return 1 if bad else 0
    finally:
        if args.keep:
            print(f"work folder: {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
