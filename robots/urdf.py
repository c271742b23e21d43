"""URDF loading with ``package://`` URIs resolved, optional browser-weight meshes, and frame queries.

``package://PKG/rest`` is looked up, in order, in the profile's ``package_dirs`` (as ``DIR/PKG/rest``, or
``DIR/rest`` when ``DIR`` is itself named ``PKG``), the folders of ``$ROS_PACKAGE_PATH``, and the share
folder of the installed ``example-robot-data`` wheel (``.../cmeel.prefix/share``), where the URIs
``package://example-robot-data/robots/...`` of its URDFs point.

Frames: "base" is the URDF's root link; ``T_world_base`` of the profile places it in the world.
"""

from __future__ import annotations

import functools
import logging
import os
import sys
import threading
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pipelines.common.errors import warn_or_raise
from robots.types import RobotProfile, RobotProfileError, joint_vector

if TYPE_CHECKING:
    import yourdfpy

log = logging.getLogger("handover_studio.robots")
ERD_PACKAGE = "example-robot-data"


@functools.lru_cache(maxsize=1)
def example_robot_data_share() -> Path | None:
    """The ``share`` folder holding ``example-robot-data/robots/...``, or None when the wheel is missing."""
    candidates: list[Path] = []
    try:
        from importlib.metadata import distribution

        candidates.append(Path(str(distribution(ERD_PACKAGE).locate_file("cmeel.prefix/share"))))
    except Exception:
        pass
    candidates += [Path(p) / "cmeel.prefix" / "share" for p in sys.path if p]
    for c in candidates:
        if (c / ERD_PACKAGE / "robots").is_dir():
            return c.resolve()
    return None


def package_search_dirs(package_dirs: Iterable[Path] = ()) -> list[Path]:
    dirs = [Path(p) for p in package_dirs]
    dirs += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    share = example_robot_data_share()
    if share is not None:
        dirs.append(share)
    return dirs


def resolve_uri(uri: str, *, package_dirs: Iterable[Path] = (), relative_to: Path | None = None) -> Path:
    """The file a URDF reference points to: ``package://PKG/rest``, ``file://ABS``, absolute or relative.

    Raises :class:`RobotProfileError` naming the URI and the folders searched when there is no such file.
    """
    if uri.startswith("package://"):
        pkg, _, rest = uri[len("package://") :].partition("/")
        searched = package_search_dirs(package_dirs)
        for d in searched:
            for cand in (d / pkg / rest, d / rest if d.name == pkg else None):
                if cand is not None and cand.is_file():
                    return cand.resolve()
        hint = "" if example_robot_data_share() else f" (is the {ERD_PACKAGE} wheel installed?)"
        raise RobotProfileError(
            f"cannot resolve {uri}: no {pkg}/{rest} in {[str(d) for d in searched] or 'no package dirs'}{hint}"
        )
    path = Path(uri[len("file://") :] if uri.startswith("file://") else uri).expanduser()
    if not path.is_absolute() and relative_to is not None:
        path = relative_to / path
    if not path.is_file():
        raise RobotProfileError(f"file {path} not found (from reference {uri!r})")
    return path.resolve()


def make_filename_handler(
    urdf_path: Path, package_dirs: Iterable[Path] = (), *, browser_meshes: bool = False
) -> Callable[..., str]:
    """A yourdfpy ``filename_handler``: resolves mesh URIs; with ``browser_meshes`` maps them to decimated copies."""
    dirs = tuple(package_dirs)

    def handler(fname: str) -> str:
        try:
            path = resolve_uri(fname, package_dirs=dirs, relative_to=urdf_path.parent)
        except RobotProfileError as e:
            warn_or_raise(RobotProfileError(f"{urdf_path}: mesh {e}"))
            return fname
        if browser_meshes:
            from robots.meshes import simplified_mesh_path

            return str(simplified_mesh_path(path))
        return str(path)

    return handler


def load_urdf(
    profile: RobotProfile,
    *,
    browser_meshes: bool = False,
    load_meshes: bool = True,
    load_collision_meshes: bool = False,
) -> yourdfpy.URDF:
    """The profile's URDF as a fresh ``yourdfpy.URDF`` (callers may ``update_cfg`` it freely).

    ``browser_meshes=True`` swaps every visual mesh for its decimated, cached ``.glb`` copy (see
    :mod:`robots.meshes`); the first call per robot builds the copies (seconds), later calls read them.
    The configuration starts at the profile's reference pose with arms at ``home_q``.
    """
    import yourdfpy  # lazy: it pulls in trimesh (about 0.6 s), which listing profiles does not need

    handler = make_filename_handler(profile.urdf_path, profile.package_dirs, browser_meshes=browser_meshes)
    try:
        urdf = yourdfpy.URDF.load(
            str(profile.urdf_path),
            build_scene_graph=True,
            load_meshes=load_meshes,
            build_collision_scene_graph=load_collision_meshes,
            load_collision_meshes=load_collision_meshes,
            filename_handler=handler,
        )
    except RobotProfileError:
        raise
    except Exception as e:
        raise RobotProfileError(f"{profile.urdf_path}: cannot load the URDF: {e}") from None
    urdf.update_cfg(joint_vector(profile, {}, urdf.actuated_joint_names))
    return urdf


class _KinematicModel:
    """One mesh-less URDF per profile for frame queries, guarded by a lock (update_cfg mutates it)."""

    def __init__(self, profile: RobotProfile) -> None:
        self.urdf = load_urdf(profile, load_meshes=False)
        self.lock = threading.Lock()


@functools.lru_cache(maxsize=16)
def _kinematic_model(profile: RobotProfile) -> _KinematicModel:
    return _KinematicModel(profile)


def urdf_joint_names(profile: RobotProfile) -> tuple[str, ...]:
    """Movable joints in yourdfpy's ``actuated_joint_names`` order (the order ``update_cfg`` takes)."""
    return tuple(_kinematic_model(profile).urdf.actuated_joint_names)


def urdf_joint_limits(profile: RobotProfile) -> dict[str, tuple[float, float]]:
    model = _kinematic_model(profile).urdf
    out: dict[str, tuple[float, float]] = {}
    for name in model.actuated_joint_names:
        j = model.joint_map[name]
        lim = j.limit
        if j.type == "continuous" or lim is None or lim.lower is None or lim.upper is None:
            out[name] = (-np.inf, np.inf)
        else:
            out[name] = (float(lim.lower), float(lim.upper))
    return out


def T_base_link(profile: RobotProfile, link: str, q: Mapping[str, float] | None = None) -> np.ndarray:
    """4x4 pose of ``link`` in the URDF root ("base") frame at joint values ``q`` (others at the reference pose)."""
    km = _kinematic_model(profile)
    with km.lock:
        km.urdf.update_cfg(joint_vector(profile, q or {}, km.urdf.actuated_joint_names))
        if link not in km.urdf.link_map:
            raise RobotProfileError(f"{profile.name}: no link {link!r} in {profile.urdf_path.name}")
        return np.array(km.urdf.get_transform(link, km.urdf.base_link), dtype=np.float64)


def T_base_camera(profile: RobotProfile, q: Mapping[str, float] | None = None) -> np.ndarray:
    """4x4 pose of the camera optical frame (x right, y down, z forward) in the base frame at ``q``."""
    return T_base_link(profile, profile.camera_link, q) @ profile.T_camera_link_optical


def T_world_camera(profile: RobotProfile, q: Mapping[str, float] | None = None) -> np.ndarray:
    """4x4 pose of the camera optical frame in the world (``T_world_base @ T_base_camera``)."""
    return profile.T_world_base @ T_base_camera(profile, q)


def visual_vertex_count(urdf: yourdfpy.URDF) -> int:
    """Vertices of all visual meshes of a loaded URDF (what a browser would receive)."""
    from robots.meshes import scene_vertex_count

    return scene_vertex_count(urdf.scene)
