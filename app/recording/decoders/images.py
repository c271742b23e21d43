"""Raw and compressed image payloads -> numpy arrays, with the checks that catch inconsistent messages.

Natural arrays: colour ``HxWx3 uint8`` RGB, mono ``HxW uint8``, 16-bit depth ``HxW uint16`` (millimetres by
ROS convention), float depth ``HxW float32`` (metres). :func:`to_color` and :func:`to_depth_m` turn them into
what a :class:`~pipelines.common.types.Frame` holds.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

from app.recording.errors import DecodeError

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


_SOF_MARKERS = frozenset((0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF))


def jpeg_components(data: bytes) -> int | None:
    """Number of colour components in a JPEG's frame header (1 = grey, 3 = colour), ``None`` if not found."""
    pos, n = 2, len(data)
    if data[:2] != b"\xff\xd8":
        return None
    for _ in range(64):  # the frame header comes after a few APPn / DQT / COM segments
        if pos + 4 > n or data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        length = int.from_bytes(data[pos + 2 : pos + 4], "big")
        if marker in _SOF_MARKERS:
            return data[pos + 9] if pos + 10 <= n else None
        pos += 2 + length
    return None


def _imdecode(data: bytes | np.ndarray, what: str, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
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
    what = "png" if "png" in f else ("jpeg" if ("jpeg" in f or "jpg" in f) else (f.strip() or "compressed"))
    if what == "jpeg" and jpeg_components(data) == 3:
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
