"""Branch 1 of the occlusion paper (section III-A): arm keypoint correction and shoulder/elbow angles.

``correct_arm`` implements eqs. (1)-(4): when the shoulder-elbow and elbow-wrist distances differ by more
than a tolerance, the elbow is moved to the shoulder-wrist midpoint (a relaxed arm). ``joint_angle``
implements eqs. (5)-(10); ``arm_angles`` gives the branch's four inputs (both elbows, both shoulders).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The constant of eqs. (7)-(8) that keeps a zero-length vector from dividing by zero.
EPSILON = 1e-9

#: Order of the four angles fed to the angles branch.
ANGLE_NAMES: tuple[str, ...] = ("left_elbow", "right_elbow", "left_shoulder", "right_shoulder")


@dataclass(frozen=True)
class ArmCorrection:
    """Result of :func:`correct_arm`: the (possibly moved) elbow and the two distances of eqs. (1)-(2)."""

    elbow_xy: np.ndarray
    applied: bool
    d_elbow_shoulder: float
    d_elbow_wrist: float


def correct_arm(
    shoulder_xy: np.ndarray, elbow_xy: np.ndarray, wrist_xy: np.ndarray, tolerance: float
) -> ArmCorrection:
    """Eqs. (1)-(4): move the elbow to the shoulder-wrist midpoint when ``|d_es - d_ew| > tolerance``.

    Points are ``(2,)`` pixels; ``tolerance`` is in the same units. The comparison is strict (eq. 3), so a
    difference equal to the tolerance leaves the elbow where it is.
    """
    s = np.asarray(shoulder_xy, dtype=np.float64)
    e = np.asarray(elbow_xy, dtype=np.float64)
    w = np.asarray(wrist_xy, dtype=np.float64)
    d_es = float(np.sqrt((e[0] - s[0]) ** 2 + (e[1] - s[1]) ** 2))  # (1)
    d_ew = float(np.sqrt((e[0] - w[0]) ** 2 + (e[1] - w[1]) ** 2))  # (2)
    if abs(d_es - d_ew) > tolerance:  # (3)
        corrected = np.array([(s[0] + w[0]) / 2.0, (s[1] + w[1]) / 2.0])  # (4)
        return ArmCorrection(corrected, True, d_es, d_ew)
    return ArmCorrection(e.copy(), False, d_es, d_ew)


def joint_angle(a: np.ndarray, b: np.ndarray, c: np.ndarray, eps: float = EPSILON) -> float:
    """Eqs. (5)-(10): the angle ABC at B in degrees, in [0, 180].

    A zero-length vector gives a cosine of 0 (the numerator is 0, the norms are ``eps``), so 90 degrees.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    ba = a - b  # (5)
    bc = c - b  # (6)
    norm_ba = float(np.linalg.norm(ba)) + eps  # (7)
    norm_bc = float(np.linalg.norm(bc)) + eps  # (8)
    cos_theta = float(np.clip(np.dot(ba, bc) / (norm_ba * norm_bc), -1.0, 1.0))  # (9)
    return float(np.arccos(cos_theta) * 180.0 / np.pi)  # (10)


def arm_angles(
    points: dict[str, np.ndarray], neck_xy: np.ndarray | None = None, eps: float = EPSILON
) -> dict[str, float]:
    """The four branch-1 angles (degrees) from ``points`` keyed by BlazePose names.

    Elbow angle: A = shoulder, B = elbow, C = wrist. Shoulder angle: A = neck, B = shoulder, C = elbow.
    ``neck_xy`` defaults to the mid-shoulder point (BlazePose has no neck landmark).
    """
    ls, rs = points["left_shoulder"], points["right_shoulder"]
    neck = (np.asarray(ls, float) + np.asarray(rs, float)) / 2.0 if neck_xy is None else neck_xy
    return {
        "left_elbow": joint_angle(ls, points["left_elbow"], points["left_wrist"], eps),
        "right_elbow": joint_angle(rs, points["right_elbow"], points["right_wrist"], eps),
        "left_shoulder": joint_angle(neck, ls, points["left_elbow"], eps),
        "right_shoulder": joint_angle(neck, rs, points["right_elbow"], eps),
    }
