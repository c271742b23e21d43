"""Rotation matrices and unit quaternions ``(x, y, z, w)``, the order ROS, Foxglove and the recordings use."""

from __future__ import annotations

import numpy as np


def quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion ``(x, y, z, w)`` with ``w >= 0`` (one of the two that name it)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(Rotation.from_matrix(np.asarray(R, np.float64)).as_quat(), np.float64)
    return q if q[3] >= 0 else -q


def matrix_from_quat_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """Quaternion ``(x, y, z, w)``, not necessarily unit -> rotation matrix; a zero quaternion is the identity."""
    x, y, z, w = (float(v) for v in q_xyzw)
    n = x * x + y * y + z * z + w * w
    if n < 1e-12:
        return np.eye(3)
    s = 2.0 / n
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
        ]
    )
