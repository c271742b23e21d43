"""Robot profiles: which URDF, which joints a pipeline drives, where the camera is, where the robot stands.

A profile is a small TOML file (the built-in ones are in ``robots/profiles/``)::

    name = "my_robot"
    urdf = "my_robot.urdf"                 # relative to the .toml, absolute, or package://PKG/...
    package_dirs = ["../"]                 # optional: where package://PKG/... is looked up (PKG/ inside)
    camera_link = "head_camera_link"
    camera_offset = { xyz = [0, 0, 0], rpy = [0, 0, 0] }   # optional: optical frame in camera_link
    base_pose = { xyz = [0, 0, 0], rpy = [0, 0, 0] }       # T_world_base (base = the URDF's root link)
    predicted_joints = ["j1", "j2"]        # optional; default: every arm joint
    [arms.arm]
    joints = ["j1", "j2"]
    end_effector = "tool0"
    [reference_q]                          # optional: values of joints no arm drives (default 0)
    [home_q]                               # optional: a ready pose of the arm joints

``get_profile("dual_arm_humanoid")`` returns a built-in one, ``get_profile("path/to/profile.toml")`` any
other. Frames: ``T_world_base`` places the URDF root link ("base") in the world; the camera optical
frame (x right, y down, z forward) is ``camera_link`` composed with ``T_camera_link_optical``.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.common.registry import Registry
from robots.types import RobotProfile, RobotProfileError, joint_vector, pose_matrix
from robots.urdf import load_urdf, resolve_uri, urdf_joint_limits, urdf_joint_names

PROFILE_DIR = Path(__file__).resolve().parent / "profiles"


def _pose_from_table(table: Any, what: str, src: Path) -> np.ndarray:
    if table is None:
        return np.eye(4)
    if not isinstance(table, Mapping):
        raise RobotProfileError(f"{src}: {what} must be a table {{ xyz = [...], rpy = [...] }}")
    xyz = table.get("xyz", (0.0, 0.0, 0.0))
    rpy = table.get("rpy", (0.0, 0.0, 0.0))
    if len(xyz) != 3 or len(rpy) != 3:
        raise RobotProfileError(f"{src}: {what}.xyz and {what}.rpy take 3 numbers each")
    return pose_matrix(xyz, rpy)


def _float_table(table: Any, what: str, src: Path) -> dict[str, float]:
    if table is None:
        return {}
    if not isinstance(table, Mapping):
        raise RobotProfileError(f"{src}: [{what}] must be a table of joint = value")
    try:
        return {str(k): float(v) for k, v in table.items()}
    except (TypeError, ValueError) as e:
        raise RobotProfileError(f"{src}: [{what}] holds a non-number: {e}") from None


def _resolve_urdf_ref(ref: str, src: Path, package_dirs: tuple[Path, ...]) -> Path:
    return resolve_uri(ref, package_dirs=package_dirs, relative_to=src.parent)


def load_profile(path: str | Path) -> RobotProfile:
    """Read a profile ``.toml`` (format in the module docstring) and check it against its URDF."""
    src = Path(path).expanduser().resolve()
    if not src.is_file():
        raise RobotProfileError(f"robot profile {src} not found")
    try:
        data = tomllib.loads(src.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise RobotProfileError(f"{src}: not a readable TOML file: {e}") from None
    for key in ("urdf", "camera_link", "arms"):
        if key not in data:
            raise RobotProfileError(f"{src}: missing required key {key!r}")
    package_dirs = tuple((src.parent / p).resolve() for p in data.get("package_dirs", ()))
    urdf_path = _resolve_urdf_ref(str(data["urdf"]), src, package_dirs)
    arms_t = data["arms"]
    if not isinstance(arms_t, Mapping) or not arms_t:
        raise RobotProfileError(f"{src}: [arms] must hold at least one [arms.NAME] table")
    arms: dict[str, tuple[str, ...]] = {}
    ees: dict[str, str] = {}
    for arm, t in arms_t.items():
        if not isinstance(t, Mapping) or "joints" not in t or "end_effector" not in t:
            raise RobotProfileError(f"{src}: [arms.{arm}] needs joints = [...] and end_effector = '...'")
        arms[str(arm)] = tuple(str(j) for j in t["joints"])
        ees[str(arm)] = str(t["end_effector"])
    predicted = tuple(str(j) for j in data.get("predicted_joints", ())) or tuple(
        j for js in arms.values() for j in js
    )
    profile = RobotProfile(
        name=str(data.get("name", src.stem)),
        urdf_path=urdf_path,
        arms=arms,
        end_effectors=ees,
        camera_link=str(data["camera_link"]),
        T_world_base=_pose_from_table(data.get("base_pose"), "base_pose", src),
        predicted_joints=predicted,
        T_camera_link_optical=_pose_from_table(data.get("camera_offset"), "camera_offset", src),
        reference_q=_float_table(data.get("reference_q"), "reference_q", src),
        home_q=_float_table(data.get("home_q"), "home_q", src),
        package_dirs=package_dirs,
        description=str(data.get("description", "")),
        source=src,
    )
    _validate(profile)
    return profile


def _validate(profile: RobotProfile) -> None:
    """Every joint and link the profile names must exist in its URDF (and the arm joints must move)."""
    urdf = load_urdf(profile, load_meshes=False)
    where = f"{profile.source or profile.name}"
    actuated = set(urdf.actuated_joint_names)
    links = set(urdf.link_map)
    for arm, joints in profile.arms.items():
        bad = [j for j in joints if j not in actuated]
        if bad:
            raise RobotProfileError(
                f"{where}: arm {arm!r} names joints that are not movable joints of {profile.urdf_path.name}: {bad}"
            )
        if profile.end_effectors[arm] not in links:
            raise RobotProfileError(
                f"{where}: end_effector {profile.end_effectors[arm]!r} is not a link of the URDF"
            )
    if profile.camera_link not in links:
        raise RobotProfileError(f"{where}: camera_link {profile.camera_link!r} is not a link of the URDF")
    for what, names in (
        ("predicted_joints", profile.predicted_joints),
        ("reference_q", tuple(profile.reference_q)),
        ("home_q", tuple(profile.home_q)),
    ):
        bad = [j for j in names if j not in actuated]
        if bad:
            raise RobotProfileError(f"{where}: {what} names unknown joints {bad}")


PROFILES: Registry[RobotProfile] = Registry("robot profile")


def _builtin(name: str) -> None:
    toml = PROFILE_DIR / f"{name}.toml"
    first = ""
    for line in toml.read_text().splitlines():
        if line.startswith("description"):
            first = line.split("=", 1)[1].strip().strip('"')
            break
    PROFILES.register(name, help=first)(functools.partial(load_profile, toml))


for _name in ("dual_arm_humanoid", "legged_manipulator"):
    _builtin(_name)


@functools.lru_cache(maxsize=32)
def _get_profile_cached(key: str) -> RobotProfile:
    if key in PROFILES.names():
        return PROFILES.create(key)
    p = Path(key).expanduser()
    if p.suffix == ".toml" or p.is_file():
        return load_profile(p)
    PROFILES.get(key)  # raises UnknownBackendError listing the valid names
    raise AssertionError("unreachable")


def get_profile(name: str | Path | RobotProfile) -> RobotProfile:
    """A built-in profile by name (``"dual_arm_humanoid"``, ``"legged_manipulator"``) or a profile ``.toml`` path.

    Profiles are cached (the URDF is parsed once to check names). A wrong name raises
    :class:`~pipelines.common.errors.UnknownBackendError` listing the valid ones.
    """
    if isinstance(name, RobotProfile):
        return name
    key = str(name)
    if key not in PROFILES.names():
        p = Path(key).expanduser()
        if p.suffix == ".toml" or p.is_file():
            key = str(p.resolve())
    return _get_profile_cached(key)


def profile_names() -> list[str]:
    return PROFILES.names()


def joint_limits(profile: RobotProfile) -> dict[str, tuple[float, float]]:
    """``{joint: (lower, upper)}`` for every movable joint of the profile's URDF (rad or m).

    Continuous joints (and joints without a ``<limit>``) get ``(-inf, inf)``.
    """
    return urdf_joint_limits(profile)


def cfg_vector(
    profile: RobotProfile, values: Mapping[str, float], actuated_joint_names: Any = None
) -> np.ndarray:
    """:func:`robots.types.joint_vector` in ``actuated_joint_names`` order, by default the order of the
    profile URDF's own movable joints."""
    names = urdf_joint_names(profile) if actuated_joint_names is None else actuated_joint_names
    return joint_vector(profile, values, names)
