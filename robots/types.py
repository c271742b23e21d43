"""The plain data of a robot: :class:`RobotProfile` and the joint vector it gives a URDF.

No file is read here: :mod:`robots.profiles` builds profiles from TOML files and checks them against
their URDF (:mod:`robots.urdf`), which builds on this module too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.common.errors import HandoverStudioError


class RobotProfileError(HandoverStudioError):
    """A robot profile or URDF that cannot be used (the message names the file and the problem)."""


def pose_matrix(xyz: Any = (0.0, 0.0, 0.0), rpy: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 transform from a translation (m) and URDF roll-pitch-yaw (rad, ``R = Rz(yaw) Ry(pitch) Rx(roll)``)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = [float(a) for a in xyz]
    return T


@dataclass(frozen=True, eq=False)
class RobotProfile:
    """One robot as the pipelines and the dashboard see it (build with :func:`robots.profiles.get_profile`).

    ``arms`` maps an arm name (``"left"``, ``"right"``, ``"arm"``) to its joint names, base to tip;
    ``end_effectors`` maps the same names to the link whose pose IK controls. ``T_world_base`` (4x4)
    places the URDF root link in the world. ``predicted_joints`` are the joints a pose pipeline
    predicts (the 14 arm joints of ``dual_arm_humanoid``). ``reference_q`` fixes the joints no arm
    drives; ``home_q`` is a ready pose. ``package_dirs`` are searched for ``package://`` URIs.
    """

    name: str
    urdf_path: Path
    arms: Mapping[str, tuple[str, ...]]
    end_effectors: Mapping[str, str]
    camera_link: str
    T_world_base: np.ndarray
    predicted_joints: tuple[str, ...]
    T_camera_link_optical: np.ndarray = field(default_factory=lambda: np.eye(4))
    reference_q: Mapping[str, float] = field(default_factory=dict)
    home_q: Mapping[str, float] = field(default_factory=dict)
    package_dirs: tuple[Path, ...] = ()
    description: str = ""
    source: Path | None = None  # the .toml it came from

    @property
    def arm_joints(self) -> tuple[str, ...]:
        """Every arm joint, arm after arm in the order of ``arms``."""
        return tuple(j for joints in self.arms.values() for j in joints)

    def home(self, arm: str | None = None) -> dict[str, float]:
        """The home pose of one arm (or all) as ``{joint: value}``; joints without a value get 0."""
        names = self.arms[arm] if arm is not None else self.arm_joints
        return {j: float(self.home_q.get(j, 0.0)) for j in names}


def joint_vector(profile: RobotProfile, values: Mapping[str, float], actuated_joint_names: Any) -> np.ndarray:
    """A joint vector in the order of ``actuated_joint_names`` (yourdfpy's, what ``update_cfg`` takes).

    Joints in ``values`` take that value; others take ``reference_q`` or, for arm joints, ``home_q``
    (0 when neither names them). Unknown joint names raise :class:`RobotProfileError` with the valid ones.
    """
    names = tuple(actuated_joint_names)
    unknown = [k for k in values if k not in names]
    if unknown:
        raise RobotProfileError(
            f"joints {unknown} are not movable joints of {profile.name} ({profile.urdf_path.name}); valid: {', '.join(names)}"
        )
    out = np.empty(len(names))
    for i, n in enumerate(names):
        if n in values:
            out[i] = float(values[n])
        elif n in profile.reference_q:
            out[i] = profile.reference_q[n]
        else:
            out[i] = profile.home_q.get(n, 0.0)
    return out
