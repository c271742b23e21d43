"""Raw and compressed image payloads -> numpy arrays, with the checks that catch inconsistent messages.

Natural arrays: colour ``HxWx3 uint8`` RGB, mono ``HxW uint8``, 16-bit depth ``HxW uint16`` (millimetres by
ROS convention), float depth ``HxW float32`` (metres). :func:`to_color` and :func:`to_depth_m` turn them into
what a :class:`~pipelines.common.types.Frame` holds.

Nothing is decoded on trust: a compressed image's header (PNG IHDR, JPEG frame header, WebP VP8/VP8L/VP8X) is
read by the small parsers below, its format is taken from its content (only PNG, JPEG and WebP reach OpenCV),
and its declared size is held to :func:`max_image_pixels` before OpenCV allocates anything; a raw image's
width and height are checked the same way before its buffer is.
"""

from __future__ import annotations

import logging
import os
import re
import struct
from dataclasses import dataclass

import cv2
import numpy as np

from app.recording.errors import DecodeError, ImageSizeError

log = logging.getLogger(__name__)

# encoding -> (channels, numpy dtype, channel order)
RAW_ENCODINGS: dict[str, tuple[int, str, str]] = {
    "rgb8": (3, "u1", "rgb"),
    "bgr8": (3, "u1", "bgr"),
    "rgba8": (4, "u1", "rgba"),
    "bgra8": (4, "u1", "bgra"),
    "mono8": (1, "u1", "mono"),
    "8uc1": (1, "u1", "mono"),
    "8uc3": (3, "u1", "bgr"),
    "mono16": (1, "u2", "mono"),
    "16uc1": (1, "u2", "mono"),
    "32fc1": (1, "f4", "mono"),
}
DEPTH_ENCODINGS = ("16UC1", "32FC1", "mono16")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# --- the pixel limit ----------------------------------------------------------------------------------
# Every decoder reads the size an image declares (PNG IHDR, JPEG frame header, WebP VP8/VP8L/VP8X header, a
# raw message's width and height) and refuses it above this limit before anything is allocated: a 1.4 KB
# recording can hold a valid 30000x30000 PNG (zstd shrinks its 2.6 MB of deflated zeros), 5.4 GB decoded.
# 40 MP is a 7680x5200 image, well above any camera stream; decoded as RGB it is 120 MB.
MAX_IMAGE_PIXELS_ENV = "HANDOVER_STUDIO_MAX_IMAGE_PIXELS"
DEFAULT_MAX_IMAGE_PIXELS = 40_000_000
_limit: int | None = None  # set_max_image_pixels (the CLI's --max-image-pixels); None: env var or default
_bad_env_warned = ""


def parse_pixel_count(text: str) -> int:
    """``"40000000"``, ``"40e6"``, ``"40M"`` / ``"40MP"``, ``"1.5G"``, ``"500k"`` -> a positive pixel count."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([kKmMgG]?)[pP]?\s*", str(text))
    if m is None:
        raise ValueError(f"{text!r} is not a pixel count (e.g. 40000000, 40e6 or 40M)")
    value = float(m.group(1)) * {"": 1, "k": 1e3, "m": 1e6, "g": 1e9}[m.group(2).lower()]
    if not 1 <= value <= 1e15:
        raise ValueError(f"{text!r} is not a pixel count between 1 and 1e15")
    return int(value)


def set_max_image_pixels(pixels: int | None) -> None:
    """Set the process-wide pixel limit (``None``: back to ``$HANDOVER_STUDIO_MAX_IMAGE_PIXELS`` or the default).

    The dashboard's threads read the same setting, so ``serve --max-image-pixels`` covers every tab."""
    global _limit
    if pixels is not None and int(pixels) < 1:
        raise ValueError(f"the pixel limit must be positive, got {pixels}")
    _limit = None if pixels is None else int(pixels)


def max_image_pixels() -> int:
    """The pixel limit in force: :func:`set_max_image_pixels`, else the environment variable, else 40 MP."""
    global _bad_env_warned
    if _limit is not None:
        return _limit
    env = os.environ.get(MAX_IMAGE_PIXELS_ENV, "").strip()
    if env:
        try:
            return parse_pixel_count(env)
        except ValueError as e:
            if _bad_env_warned != env:
                _bad_env_warned = env
                log.warning("$%s: %s; using %d", MAX_IMAGE_PIXELS_ENV, e, DEFAULT_MAX_IMAGE_PIXELS)
    return DEFAULT_MAX_IMAGE_PIXELS


def check_pixels(what: str, width: int, height: int) -> None:
    """Raise :class:`ImageSizeError` when ``width x height`` is over the limit."""
    limit = max_image_pixels()
    if width * height > limit:
        raise ImageSizeError(what, width, height, limit)


# --- image headers, read without decoding -----------------------------------------------------------
@dataclass(frozen=True)
class ImageHeader:
    """What a compressed image's header declares: its format, size, channels and bits per channel."""

    kind: str  # "png", "jpeg" or "webp"
    width: int
    height: int
    channels: int
    bit_depth: int


# deflate's best ratio is 1032:1 (two bits per 258-byte match), so a PNG's IDAT can never be shorter than this
_DEFLATE_MAX_RATIO = 1033


def png_header(data: bytes, what: str = "png") -> ImageHeader:
    """The IHDR of a PNG, checked against the IDAT bytes that follow: an image whose IDAT is shorter than
    any deflate stream of its declared size could be is refused (truncated or forged)."""
    n = len(data)
    if data[:8] != PNG_MAGIC:
        raise DecodeError(f"cannot decode {what} image ({n} bytes are not a PNG stream)")
    if n < 33 or data[12:16] != b"IHDR" or int.from_bytes(data[8:12], "big") != 13:
        raise DecodeError(
            f"cannot decode {what} image ({n} bytes: the PNG does not start with an IHDR chunk)"
        )
    width, height, bit_depth, color_type, _, _, interlace = struct.unpack_from(">IIBBBBB", data, 16)
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}.get(color_type)
    if channels is None or bit_depth not in (1, 2, 4, 8, 16) or interlace > 1:
        raise DecodeError(
            f"cannot decode {what} image: its IHDR has colour type {color_type}, bit depth {bit_depth}"
        )
    if width == 0 or height == 0 or width > 0x7FFFFFFF or height > 0x7FFFFFFF:
        raise DecodeError(f"cannot decode {what} image: its IHDR declares {width}x{height} pixels")
    check_pixels(f"{what} image", width, height)
    idat, pos = 0, 8
    while pos + 8 <= n:  # walk the chunks: length, type, data, CRC
        length = int.from_bytes(data[pos : pos + 4], "big")
        kind = data[pos + 4 : pos + 8]
        if pos + 12 + length > n:  # OpenCV allocates a chunk's declared length before reading it (2 GB)
            raise DecodeError(
                f"cannot decode {what} image: its {kind.decode('latin-1')!r} chunk at offset {pos} declares "
                f"{length} bytes, more than the {max(0, n - pos - 12)} left (truncated or forged)"
            )
        if kind == b"IDAT":
            idat += length
        if kind == b"IEND":
            break
        pos += 12 + length
    raw = height * (1 + (width * channels * bit_depth + 7) // 8)
    if idat < raw // _DEFLATE_MAX_RATIO:
        raise DecodeError(
            f"cannot decode {what} image: it declares {width}x{height} pixels but holds {idat} bytes of image "
            f"data, fewer than the {raw // _DEFLATE_MAX_RATIO} any such PNG needs (truncated or forged)"
        )
    return ImageHeader("png", width, height, 3 if color_type == 3 else channels, bit_depth)


_SOF_MARKERS = frozenset((0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF))


def jpeg_header(data: bytes, what: str = "jpeg") -> ImageHeader:
    """The frame header (SOFn) of a JPEG, found the way libjpeg finds it: segment by segment from SOI, bytes
    between segments skipped up to the next marker, standalone markers passed over, the first SOF taken."""
    n = len(data)
    bad = f"cannot decode {what} image ({n} bytes are not a valid jpeg stream"
    if data[:2] != b"\xff\xd8":
        raise DecodeError(f"{bad}: no start-of-image marker)")
    pos = 2
    while True:
        pos = data.find(b"\xff", pos)  # libjpeg skips extraneous bytes before a marker
        while 0 <= pos < n and data[pos] == 0xFF:  # and any fill bytes
            pos += 1
        if pos < 0 or pos >= n:
            raise DecodeError(f"{bad}: no frame header)")
        marker = data[pos]
        pos += 1
        if marker == 0x00:  # a stuffed FF 00 is not a marker: libjpeg skips it as extraneous bytes
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # TEM, RSTn, a stray SOI: no length
            continue
        if marker in (0xD9, 0xDA):
            raise DecodeError(f"{bad}: no frame header before the {'end' if marker == 0xD9 else 'scan'})")
        if pos + 2 > n:
            raise DecodeError(f"{bad}: no frame header)")
        length = int.from_bytes(data[pos : pos + 2], "big")
        if marker in _SOF_MARKERS:
            if length < 8 or pos + 8 > n:
                raise DecodeError(f"{bad}: its frame header is truncated)")
            bits, height, width, comps = struct.unpack_from(">BHHB", data, pos + 2)
            if width == 0 or height == 0 or comps == 0:
                raise DecodeError(
                    f"cannot decode {what} image: its frame header declares {width}x{height} pixels"
                )
            check_pixels(f"{what} image", width, height)
            return ImageHeader("jpeg", width, height, comps, bits)
        if length < 2:
            raise DecodeError(f"{bad}: a segment of length {length})")
        pos += length


def webp_header(data: bytes, what: str = "webp") -> ImageHeader:
    """The size a WebP declares: the VP8X canvas, or the VP8 / VP8L frame of a simple file."""
    n = len(data)
    bad = f"cannot decode {what} image ({n} bytes are not a valid webp stream"
    if n < 30 or data[:4] != b"RIFF" or data[8:12] != b"WEBP":
        raise DecodeError(f"{bad})")
    fourcc = data[12:16]
    if fourcc == b"VP8X":
        width = 1 + int.from_bytes(data[24:27], "little")
        height = 1 + int.from_bytes(data[27:30], "little")
    elif fourcc == b"VP8 ":
        if data[23:26] != b"\x9d\x01\x2a":
            raise DecodeError(f"{bad}: no VP8 start code)")
        width = int.from_bytes(data[26:28], "little") & 0x3FFF
        height = int.from_bytes(data[28:30], "little") & 0x3FFF
    elif fourcc == b"VP8L":
        if data[20] != 0x2F:
            raise DecodeError(f"{bad}: no VP8L signature)")
        bits = int.from_bytes(data[21:25], "little")
        width, height = 1 + (bits & 0x3FFF), 1 + ((bits >> 14) & 0x3FFF)
    else:
        raise DecodeError(f"{bad}: unknown chunk {fourcc!r})")
    if width == 0 or height == 0:
        raise DecodeError(f"cannot decode {what} image: it declares {width}x{height} pixels")
    check_pixels(f"{what} image", width, height)
    return ImageHeader("webp", width, height, 3, 8)


def image_header(data: bytes, what: str = "compressed") -> ImageHeader:
    """The header of a compressed image, by its content (OpenCV picks its decoder by content, too): PNG,
    JPEG or WebP. Anything else (TIFF, BMP, PNM, EXR, ... which OpenCV would also decode) is refused, as is
    an image over the pixel limit (:class:`ImageSizeError`)."""
    if len(data) == 0:
        raise DecodeError(f"{what} image has no data")
    if data[:8] == PNG_MAGIC:
        return png_header(data, "png")
    if data[:3] == b"\xff\xd8\xff" or (what == "jpeg" and data[:2] == b"\xff\xd8"):
        return jpeg_header(data, "jpeg")
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return webp_header(data, "webp")
    raise DecodeError(f"cannot decode {what} image ({len(data)} bytes are not a PNG, JPEG or WebP stream)")


def raw_to_array(
    *, width: int, height: int, encoding: str, step: int, data: bytes, is_bigendian: bool = False
) -> np.ndarray:
    """Decode a ``sensor_msgs/Image`` / ``foxglove.RawImage`` payload; raises DecodeError on any mismatch."""
    spec = RAW_ENCODINGS.get(encoding.lower())
    if spec is None:
        raise DecodeError(
            f"unsupported image encoding {encoding!r} (supported: {', '.join(sorted(RAW_ENCODINGS))})"
        )
    channels, dtype, order = spec
    itemsize = np.dtype(dtype).itemsize
    row_bytes = width * channels * itemsize
    if width <= 0 or height <= 0:
        raise DecodeError(f"image size {width}x{height} is empty")
    check_pixels(f"{encoding} image", width, height)
    if step < row_bytes:
        raise DecodeError(
            f"{encoding} {width}x{height} needs step >= {row_bytes} bytes, message has step {step}"
        )
    if len(data) != step * height:
        raise DecodeError(
            f"{encoding} {width}x{height} with step {step} needs {step * height} bytes, message has {len(data)}"
        )
    rows = np.frombuffer(data, np.uint8).reshape(height, step)[:, :row_bytes]
    endian = ">" if is_bigendian and itemsize > 1 else "<"
    arr = np.ascontiguousarray(rows).view(endian + dtype).reshape(height, width, channels)
    if endian == ">":
        arr = arr.astype(dtype)
    if order == "rgb":
        return arr.copy()
    if order == "bgr":
        return np.ascontiguousarray(arr[:, :, ::-1])
    if order == "rgba":
        return np.ascontiguousarray(arr[:, :, :3])
    if order == "bgra":
        return np.ascontiguousarray(arr[:, :, 2::-1])
    return arr[:, :, 0].copy()


def jpeg_components(data: bytes) -> int | None:
    """Number of colour components in a JPEG's frame header (1 = grey, 3 = colour), ``None`` if not found."""
    try:
        return jpeg_header(data).channels
    except DecodeError:
        return None


def _imdecode(data: bytes | np.ndarray, what: str, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """OpenCV's decode, called only once the header has been read and checked against the pixel limit."""
    buf = np.frombuffer(data, np.uint8) if not isinstance(data, np.ndarray) else data
    if buf.size == 0:
        raise DecodeError(f"{what} image has no data")
    img = cv2.imdecode(buf, flags)
    if img is None:
        raise DecodeError(f"cannot decode {what} image ({buf.size} bytes are not a valid {what} stream)")
    return img


def compressed_to_array(fmt: str, data: bytes) -> np.ndarray:
    """Decode a ``CompressedImage`` payload (jpeg, png, webp, ROS ``compressedDepth``)."""
    f = fmt.lower()
    if "compresseddepth" in f:
        return _compressed_depth(fmt, data)
    what = "png" if "png" in f else ("jpeg" if ("jpeg" in f or "jpg" in f) else "compressed")
    header = image_header(data, what)  # by content; raises before decoding when it is over the limit
    what = header.kind
    if what == "jpeg" and header.channels == 3:
        return _imdecode(data, what, cv2.IMREAD_COLOR_RGB)  # straight to RGB, no BGR->RGB pass
    img = _imdecode(data, what)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    return img


def _compressed_depth(fmt: str, data: bytes) -> np.ndarray:
    """ROS ``compressed_depth_image_transport``: a 12-byte ConfigHeader (format, depthQuantA, depthQuantB), then PNG.

    16UC1 depth is stored as-is (millimetres); 32FC1 as quantised inverse depth: ``d = A / (v - B)``, ``v = 0``
    meaning no measurement.
    """
    encoding = fmt.split(";")[0].strip()
    if data[:8] == PNG_MAGIC:  # very old publishers wrote no header
        header, png = None, data
    else:
        if len(data) < 12 + 8:
            raise DecodeError(
                f"compressedDepth payload of {len(data)} bytes is too short for its 12-byte header"
            )
        header, png = struct.unpack_from("<iff", data, 0), data[12:]
    info = png_header(png, "compressedDepth png")  # raises before decoding when it is over the limit
    if info.channels != 1 or info.bit_depth != 16:
        raise DecodeError(
            f"compressedDepth PNG has {info.channels} channel(s) of {info.bit_depth} bits; expected one 16-bit channel"
        )
    img = _imdecode(png, "compressedDepth png")
    if img.ndim != 2:
        raise DecodeError(f"compressedDepth image has shape {img.shape}; expected a single-channel PNG")
    if encoding.upper() == "32FC1":
        if header is None or img.dtype != np.uint16:
            raise DecodeError("32FC1 compressedDepth needs the quantisation header and a 16-bit PNG")
        _, quant_a, quant_b = header
        v = img.astype(np.float32)
        out = np.zeros(v.shape, np.float32)
        valid = v != 0
        out[valid] = quant_a / (v[valid] - quant_b)
        return out
    if img.dtype != np.uint16:
        raise DecodeError(f"{encoding or '16UC1'} compressedDepth PNG is {img.dtype}; expected 16-bit")
    return img


def encode_compressed_depth(depth_mm: np.ndarray) -> bytes:
    """Encode ``HxW uint16`` millimetres the way ``compressed_depth_image_transport`` does for 16UC1."""
    if depth_mm.dtype != np.uint16 or depth_mm.ndim != 2:
        raise ValueError("compressedDepth needs an HxW uint16 image")
    ok, png = cv2.imencode(".png", depth_mm)
    if not ok:
        raise ValueError("PNG encoding failed")
    return struct.pack("<iff", 0, 0.0, 0.0) + png.tobytes()


def to_color(img: np.ndarray) -> np.ndarray:
    """A natural image array as ``HxWx3 uint8`` RGB (mono is repeated into three channels)."""
    if img.dtype != np.uint8:
        raise DecodeError(
            f"colour stream holds a {img.dtype} image of shape {img.shape}; expected 8-bit colour or mono"
        )
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim == 3 and img.shape[2] == 3:
        return img
    raise DecodeError(f"colour stream holds an image of shape {img.shape}; expected HxW or HxWx3")


def to_depth_m(img: np.ndarray) -> np.ndarray:
    """A natural depth array as ``HxW float32`` metres, 0 = no measurement (uint16 is read as millimetres)."""
    if img.ndim != 2:
        raise DecodeError(
            f"depth stream holds a {img.dtype} image of shape {img.shape}; expected single-channel 16UC1 (mm) or 32FC1 (m)"
        )
    if img.dtype == np.uint16:
        return img.astype(np.float32) / np.float32(1000.0)
    if img.dtype == np.float32:
        out = np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0)
        out[out < 0] = 0.0
        return out
    raise DecodeError(
        f"depth stream holds a {img.dtype} image; expected 16UC1 (uint16 mm) or 32FC1 (float32 m)"
    )
