"""Builders shared by the decoder families: decoded-message fields -> project types."""

from __future__ import annotations

import base64
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.recording.decoders import field
from app.recording.errors import DecodeError
from pipelines.common.camera import CameraError, make_camera
from pipelines.common.types import CameraModel, JointState, Transform


def as_bytes(value: Any) -> bytes:
    """Bytes of a ``uint8[]`` / ``bytes`` field; JSON carries them base64-encoded."""
    if value is None:
        return b""
    if isinstance(value, bytes):
        return value
    if isinstance(value, bytearray | memoryview):
        return bytes(value)
    if isinstance(value, str):
        try:
            return base64.b64decode(value, validate=True)
        except Exception as e:
            raise DecodeError(f"image data is a string that is not base64: {e}") from None
    if isinstance(value, np.ndarray):
        return value.astype(np.uint8).tobytes()
    if isinstance(value, Sequence):
        return bytes(value)
    raise DecodeError(f"image data has type {type(value).__name__}; expected bytes")


def camera_model(
    *, width: Any, height: Any, K: Any, D: Any, distortion_model: Any, frame_id: Any
) -> CameraModel:
    """A :class:`CameraModel` from CameraInfo / CameraCalibration fields, validated by
    :func:`pipelines.common.camera.make_camera`; a bad message raises :class:`DecodeError`."""
    try:
        k = list(K if K is not None else [])
        d = list(D if D is not None else [])
        return make_camera(int(width), int(height), k, d, str(distortion_model or ""), str(frame_id or ""))
    except CameraError as e:
        raise DecodeError(str(e)) from None
    except (TypeError, ValueError) as e:
        raise DecodeError(f"camera fields are malformed: {e}") from None


def joint_state(names: Any, position: Any, velocity: Any) -> JointState:
    n = tuple(str(x) for x in (names or ()))
    p = np.asarray(list(position if position is not None else []), np.float64)
    if p.size != len(n):
        raise DecodeError(f"JointState has {len(n)} names but {p.size} positions")
    v = np.asarray(list(velocity), np.float64) if velocity is not None and len(velocity) else None
    if v is not None and v.size != len(n):
        v = None  # ROS allows velocity to be empty or absent; a wrong length is treated as absent
    return JointState(names=n, position=p, velocity=v)


def transform(parent: Any, child: Any, translation: Any, rotation: Any) -> Transform:
    t = np.array([float(field(translation, a, 0.0) or 0.0) for a in "xyz"], np.float64)
    q = np.array([float(field(rotation, a, 0.0) or 0.0) for a in "xyzw"], np.float64)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise DecodeError(f"transform {parent}->{child} has non-finite values")
    return Transform(parent=str(parent or ""), child=str(child or ""), translation=t, rotation_xyzw=q)


def encoded_image(msg: Any) -> tuple[str, bytes]:
    """``(format, data)`` of a decoded CompressedImage message (ROS 2 or Foxglove)."""
    return str(field(msg, "format", "")), as_bytes(field(msg, "data"))
