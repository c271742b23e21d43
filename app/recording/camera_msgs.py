"""ROS ``sensor_msgs/CameraInfo`` and Foxglove ``CameraCalibration`` fields <-> :class:`CameraModel`.

The writer (:mod:`app.recording.writer`) writes cameras with :func:`camera_to_ros_fields` /
:func:`camera_to_foxglove_fields`; :func:`camera_from_ros` reads any of the spellings back. The
geometry itself (models, validation) is :mod:`pipelines.common.camera`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pipelines.common.camera import CameraError, make_camera, normalised_camera
from pipelines.common.types import CameraModel


def _field(msg: Any, *names: str) -> Any:
    for name in names:
        if isinstance(msg, Mapping):
            if name in msg:
                return msg[name]
        elif hasattr(msg, name):
            return getattr(msg, name)
    return None


def camera_from_ros(msg: Any) -> CameraModel:
    """A :class:`CameraModel` from a decoded ``sensor_msgs/CameraInfo`` (ROS 2 lowercase or ROS 1 uppercase
    fields), a Foxglove ``CameraCalibration``, or a dict with the same keys.

    Uses ``k`` (3x3 row-major), ``d``, ``distortion_model``, ``width``, ``height`` and ``header.frame_id``
    (or a top-level ``frame_id``). An all-zero ``K`` (an uncalibrated camera) raises :class:`CameraError`.
    """
    K = _field(msg, "k", "K")
    if K is None:
        raise CameraError(f"CameraInfo has no K/k field ({type(msg).__name__})")
    K_arr = np.asarray(list(K) if not isinstance(K, np.ndarray) else K, dtype=np.float64)
    if K_arr.size == 9 and not np.any(K_arr):
        raise CameraError("CameraInfo K is all zeros (uncalibrated camera)")
    D = _field(msg, "d", "D")
    D_arr = np.asarray([] if D is None else list(D) if not isinstance(D, np.ndarray) else D, dtype=np.float64)
    model = _field(msg, "distortion_model") or ""
    width, height = _field(msg, "width"), _field(msg, "height")
    if width is None or height is None:
        raise CameraError("CameraInfo has no width/height")
    header = _field(msg, "header")
    frame_id = _field(header, "frame_id") if header is not None else None
    if frame_id is None:
        frame_id = _field(msg, "frame_id") or ""
    try:
        return make_camera(int(width), int(height), K_arr, D_arr, str(model), str(frame_id))
    except CameraError as e:
        raise CameraError(f"CameraInfo (frame {frame_id!r}): {e}") from None


def camera_to_ros_fields(camera: CameraModel) -> dict[str, Any]:
    """The fields of a ROS 2 ``sensor_msgs/msg/CameraInfo`` for ``camera`` (lowercase names, lists of floats).

    ``header`` carries ``frame_id`` and a zero stamp (writers set the stamp); ``r`` is identity and
    ``p`` is ``[K | 0]`` (a monocular camera). An ideal pinhole (model ``"none"``) is written with an
    empty ``distortion_model`` and no coefficients, which :func:`camera_from_ros` reads back as ``"none"``.
    """
    camera = normalised_camera(camera)
    K = np.asarray(camera.K, dtype=np.float64).reshape(3, 3)
    P = np.concatenate([K, np.zeros((3, 1))], axis=1)
    none = camera.distortion_model == "none"
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": camera.frame_id},
        "height": int(camera.height),
        "width": int(camera.width),
        "distortion_model": "" if none else camera.distortion_model,
        "d": [] if none else [float(x) for x in np.asarray(camera.D, np.float64).ravel()],
        "k": [float(x) for x in K.ravel()],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [float(x) for x in P.ravel()],
        "binning_x": 0,
        "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }


def camera_to_foxglove_fields(camera: CameraModel) -> dict[str, Any]:
    """The fields of a ``foxglove.CameraCalibration`` for ``camera`` (the ROS fields, Foxglove's names)."""
    ros = camera_to_ros_fields(camera)
    return {
        "frame_id": ros["header"]["frame_id"],
        "width": ros["width"],
        "height": ros["height"],
        "distortion_model": ros["distortion_model"],
        "D": ros["d"],
        "K": ros["k"],
        "R": ros["r"],
        "P": ros["p"],
    }
