"""Robots in the 3D view: the URDF driven by the recording's joint states, and the predicted pose as a
second, translucent robot beside it.

URDFs load with browser-sized meshes (``robots.urdf.load_urdf(profile, browser_meshes=True)``) once
per profile, in the background (the first build of the decimated meshes takes seconds); every tab
then adds its own :class:`viser.extras.ViserUrdf` under ``/world``. ``ViserUrdf.update_cfg`` runs the
forward kinematics on the shared ``yourdfpy.URDF``, so it takes the profile's lock.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import viser

log = logging.getLogger("handover_studio.server.robots")

PRED_OFFSET_M = np.array([0.0, 1.2, 0.0])  # the predicted robot stands beside the recorded one
PRED_COLOR = (0.35, 0.7, 1.0, 0.4)

_LOADED: dict[str, tuple[Any, Any, threading.Lock]] = {}  # profile name -> (profile, urdf, lock)
_LOADING: dict[str, list[Callable[[Any], None]]] = {}
_FAILED: dict[str, str] = {}
_GLOBAL = threading.Lock()


def profile_for(metadata: Mapping[str, Mapping[str, str]], joint_names: tuple[str, ...] = ()) -> str | None:
    """The robot profile of a recording: its scenario metadata's ``robot_profile``, else the built-in
    profile whose joints the recording's joint states name."""
    for attrs in metadata.values():
        name = attrs.get("robot_profile") if isinstance(attrs, Mapping) else None
        if name:
            return str(name)
    if joint_names:
        try:
            from robots.profiles import get_profile, profile_names

            best, overlap = None, 0
            for name in profile_names():
                prof = get_profile(name)
                n = len(set(prof.arm_joints) & set(joint_names))
                if n > overlap:
                    best, overlap = name, n
            return best
        except Exception:
            return None
    return None


def with_urdf(name: str, callback: Callable[[tuple[Any, Any, threading.Lock] | None], None]) -> None:
    """Call ``callback((profile, urdf, lock))`` once profile ``name``'s URDF is loaded (``None`` if it fails)."""
    with _GLOBAL:
        if name in _LOADED:
            item: tuple[Any, Any, threading.Lock] | None = _LOADED[name]
        elif name in _FAILED:
            item = None
        else:
            waiting = _LOADING.setdefault(name, [])
            waiting.append(callback)
            if len(waiting) > 1:
                return
            threading.Thread(target=_load, args=(name,), name=f"urdf-{name}", daemon=True).start()
            return
    callback(item)


def _load(name: str) -> None:
    item: tuple[Any, Any, threading.Lock] | None = None
    try:
        from robots.profiles import get_profile
        from robots.urdf import load_urdf

        profile = get_profile(name)
        urdf = load_urdf(profile, browser_meshes=True)
        item = (profile, urdf, threading.Lock())
    except Exception as e:
        log.warning("robot %s unavailable in the 3D view: %s", name, e)
        with _GLOBAL:
            _FAILED[name] = str(e)
    with _GLOBAL:
        if item is not None:
            _LOADED[name] = item
        waiting = _LOADING.pop(name, [])
    for cb in waiting:
        try:
            cb(item)
        except Exception:
            log.exception("robot callback failed")


class RobotPair:
    """The recorded robot and the predicted (translucent) one for one tab."""

    def __init__(
        self, client: viser.ClientHandle, name: str, on_ready: Callable[[], None] | None = None
    ) -> None:
        self.client = client
        self.name = name
        self.ready = False
        self.profile: Any = None
        self._urdf: Any = None
        self._lock: threading.Lock | None = None
        self.recorded: Any = None
        self.predicted: Any = None
        self.base: Any = None
        self.base_pred: Any = None
        self._last: dict[str, Any] = {}
        self.removed = False
        self.on_ready = on_ready
        with_urdf(name, self._on_loaded)

    def _on_loaded(self, item: tuple[Any, Any, threading.Lock] | None) -> None:
        if item is None or self.removed:
            return
        import viser.transforms as vtf
        from viser.extras import ViserUrdf

        self.profile, self._urdf, self._lock = item
        T = np.asarray(self.profile.T_world_base, dtype=np.float64)
        wxyz = vtf.SO3.from_matrix(T[:3, :3]).wxyz
        scene = self.client.scene
        self.base = scene.add_frame("/world/robot", show_axes=False, wxyz=wxyz, position=T[:3, 3])
        self.base_pred = scene.add_frame(
            "/world/robot_pred", show_axes=False, wxyz=wxyz, position=T[:3, 3] + PRED_OFFSET_M, visible=False
        )
        with self._lock:
            self.recorded = ViserUrdf(self.client, self._urdf, root_node_name="/world/robot")
            self.predicted = ViserUrdf(
                self.client, self._urdf, root_node_name="/world/robot_pred", mesh_color_override=PRED_COLOR
            )
        self.ready = True
        if self.on_ready is not None:
            self.on_ready()

    def _cfg(self, q: Mapping[str, float]) -> np.ndarray:
        from robots.profiles import cfg_vector

        known = set(self._urdf.actuated_joint_names)
        return cfg_vector(
            self.profile, {k: float(v) for k, v in q.items() if k in known}, self._urdf.actuated_joint_names
        )

    @property
    def root_link(self) -> str | None:
        return str(self._urdf.base_link) if self._urdf is not None else None

    def update(
        self,
        recorded_q: Mapping[str, float] | None,
        predicted_q: Mapping[str, float] | None,
        show: Mapping[str, bool],
        T_world_root: np.ndarray | None = None,
    ) -> None:
        """Pose both robots; ``T_world_root`` (from the recording's TF, for a robot that moves) places the
        URDF root link, else the profile's fixed ``T_world_base`` does."""
        if not self.ready or self._lock is None:
            return
        if T_world_root is not None:
            import viser.transforms as vtf

            wxyz = vtf.SO3.from_matrix(T_world_root[:3, :3]).wxyz
            self.base.wxyz = wxyz
            self.base.position = T_world_root[:3, 3]
            self.base_pred.wxyz = wxyz
            self.base_pred.position = T_world_root[:3, 3] + PRED_OFFSET_M
        self.base.visible = bool(show.get("robot", True))
        self.base_pred.visible = bool(show.get("robot_pred", True)) and predicted_q is not None
        for key, viz, q in (("rec", self.recorded, recorded_q), ("pred", self.predicted, predicted_q)):
            if q is None:
                continue
            sig = tuple(sorted((k, round(float(v), 4)) for k, v in q.items()))
            if self._last.get(key) == sig:
                continue
            self._last[key] = sig
            with self._lock:
                viz.update_cfg(self._cfg(q))

    def remove(self) -> None:
        self.removed = True
        for h in (self.base, self.base_pred):
            if h is not None:
                h.remove()
