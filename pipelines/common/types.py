"""Plain data that flows between the recordings layer, the pipelines and the app.

Conventions (used everywhere in the project):
- times are integer nanoseconds (``t_ns``, ``log_time_ns``);
- colour images are ``HxWx3 uint8`` in RGB order;
- depth images are ``HxW float32`` metres, with ``0`` meaning "no measurement";
- pixel coordinates follow OpenCV/ROS: the centre of pixel (column j, row i) is at (u, v) = (j, i);
- a box covering pixel columns j0..j1 and rows i0..i1 is ``box_xywh = (j0, i0, j1 - j0 + 1, i1 - i0 + 1)``
  (GOT-10k's convention), so a mask's extent and its box agree exactly;
- boxes say their format in the name (``box_xywh``: top-left x, y, width, height in pixels).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

# The 33 BlazePose landmarks (mediapipe's order). Keypoint backends map onto these names.
BLAZEPOSE_33: tuple[str, ...] = (
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
)


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera, as in a ROS ``sensor_msgs/CameraInfo``.

    ``distortion_model`` is one of ``"plumb_bob"``, ``"rational_polynomial"`` (OpenCV radial-tangential,
    ``D`` of length 5 or 8), ``"equidistant"`` (Kannala-Brandt fisheye as ``cv2.fisheye``, ``D`` of
    length 4) or ``"none"``. ``K`` is the 3x3 camera matrix in pixels.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(0))
    distortion_model: str = "none"
    frame_id: str = ""

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])


@dataclass(frozen=True)
class Keypoints:
    """2D human keypoints of one person in one image.

    ``xy`` is ``(N, 2)`` float pixels, ``confidence`` ``(N,)`` in 0..1 (0 = not detected), ``names``
    the N landmark names (BlazePose-33 names where the backend has them). ``xyz_m`` optionally holds
    3D positions in metres (camera or world frame, as ``xyz_frame`` says).
    """

    names: tuple[str, ...]
    xy: np.ndarray
    confidence: np.ndarray
    xyz_m: np.ndarray | None = None
    xyz_frame: str = ""

    def index(self, name: str) -> int:
        return self.names.index(name)

    def get(self, name: str, min_confidence: float = 0.0) -> np.ndarray | None:
        """The ``(2,)`` pixel position of ``name``, or ``None`` if absent or below ``min_confidence``."""
        if name not in self.names:
            return None
        i = self.names.index(name)
        if float(self.confidence[i]) < min_confidence or not np.all(np.isfinite(self.xy[i])):
            return None
        return self.xy[i]


@dataclass(frozen=True)
class JointState:
    """Joint positions (radians or metres) by name, as in ``sensor_msgs/JointState``."""

    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray | None = None

    def as_dict(self) -> dict[str, float]:
        return {n: float(p) for n, p in zip(self.names, self.position, strict=True)}


@dataclass(frozen=True)
class Transform:
    """``T_parent_child``: a rigid transform as translation (m) and quaternion (x, y, z, w)."""

    parent: str
    child: str
    translation: np.ndarray
    rotation_xyzw: np.ndarray


def _empty_mapping() -> Mapping[str, Any]:
    return MappingProxyType({})


@dataclass(frozen=True)
class Frame:
    """Everything a recording holds at one instant: for each stream, its latest message at or before ``t_ns``.

    ``index`` is the frame number on the recording's timeline (its colour stream). Any field can be
    ``None`` when the recording has no such stream. ``extras`` holds further roles by name (ground
    truth, for example ``"gt_box"``), already decoded.
    """

    index: int
    t_ns: int
    color: np.ndarray | None = None
    depth_m: np.ndarray | None = None
    camera: CameraModel | None = None
    depth_camera: CameraModel | None = None
    joints: JointState | None = None
    keypoints: Keypoints | None = None
    transforms: tuple[Transform, ...] = ()
    extras: Mapping[str, Any] = field(default_factory=_empty_mapping)
