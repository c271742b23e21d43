"""The 3D view of one tab: the camera frustum with the current image, the depth point cloud, 3D
keypoints, the object's cuboid (ground truth and the tracker's) and grasp pose, and the robots.

Everything hangs under ``/world`` (viser's z-up world). The camera pose comes from the recording's
TF (the chain from the camera's frame up to the root), else from the robot profile's camera link.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from app.server.scene.robots import RobotPair, profile_for
from pipelines.common.rotations import matrix_from_quat_xyzw
from pipelines.common.types import Frame, Transform

if TYPE_CHECKING:
    import viser

    from app.server.library import SharedRecording
    from app.server.scene.drawers import DisplayImage
    from app.server.state import AppState
    from app.server.tabs import ClientState

log = logging.getLogger("handover_studio.server.scene3d")

FRUSTUM_IMAGE_WIDTH = 320  # the frustum's image is small: it is seen from afar


def _T(t: Transform) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat_xyzw(t.rotation_xyzw)
    T[:3, 3] = np.asarray(t.translation, dtype=np.float64)
    return T


def T_root_frame(transforms: tuple[Transform, ...], frame_id: str) -> np.ndarray | None:
    """Pose of ``frame_id`` in the root of its TF tree (``None`` if TF does not name it)."""
    parent_of = {t.child: t for t in transforms}
    if frame_id not in parent_of:
        return None
    T = np.eye(4)
    seen = set()
    f = frame_id
    while f in parent_of and f not in seen:
        seen.add(f)
        t = parent_of[f]
        T = _T(t) @ T
        f = t.parent
    return T


def _wxyz(R: np.ndarray) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(R).wxyz


SKELETON_3D: tuple[tuple[str, str], ...] = (
    ("left_shoulder", "right_shoulder"),
    ("left_shoulder", "left_elbow"),
    ("left_elbow", "left_wrist"),
    ("right_shoulder", "right_elbow"),
    ("right_elbow", "right_wrist"),
    ("left_shoulder", "left_hip"),
    ("right_shoulder", "right_hip"),
    ("left_hip", "right_hip"),
    ("nose", "left_shoulder"),
    ("nose", "right_shoulder"),
)


def keypoints_3d(
    frame: Frame, pose: Any = None, *, min_confidence: float = 0.3
) -> tuple[list[str], np.ndarray] | None:
    """Names and ``(N, 3)`` camera-frame positions (m) of the person's keypoints.

    Uses 3D keypoints when the pose result or the recording has them (in the camera frame), else lifts
    the 2D ones with the depth image: the median valid depth in a 5x5 window at each keypoint, unprojected
    through the (colour-aligned) depth camera.
    """
    cands = [
        getattr(pose, "keypoints_corrected", None),
        getattr(pose, "keypoints_raw", None),
        frame.keypoints,
    ]
    cam = frame.camera
    for kp in cands:
        if (
            kp is not None
            and getattr(kp, "xyz_m", None) is not None
            and kp.xyz_frame in ("", "camera", getattr(cam, "frame_id", ""))
        ):
            xyz = np.asarray(kp.xyz_m, dtype=np.float32)
            ok = np.all(np.isfinite(xyz), axis=1) & (np.asarray(kp.confidence) >= min_confidence)
            return [n for n, k in zip(kp.names, ok, strict=True) if k], xyz[ok]
    kp = next((k for k in cands if k is not None), None)
    depth, dcam = frame.depth_m, frame.depth_camera or cam
    if kp is None or depth is None or dcam is None or depth.shape != (dcam.height, dcam.width):
        return None
    from pipelines.common.camera import unproject

    names, uv, z = [], [], []
    h, w = depth.shape
    for name, p, c in zip(
        kp.names, np.asarray(kp.xy, dtype=np.float64), np.asarray(kp.confidence), strict=True
    ):
        if c < min_confidence or not np.all(np.isfinite(p)):
            continue
        u, v = int(round(p[0])), int(round(p[1]))
        if not (0 <= u < w and 0 <= v < h):
            continue
        win = depth[max(v - 2, 0) : v + 3, max(u - 2, 0) : u + 3]
        valid = win[np.isfinite(win) & (win > 0)]
        if valid.size == 0:
            continue
        names.append(name)
        uv.append(p)
        z.append(float(np.median(valid)))
    if not names:
        return None
    xyz = unproject(dcam, np.asarray(uv), np.asarray(z)).astype(np.float32)
    ok = np.all(np.isfinite(xyz), axis=1)
    return [n for n, k in zip(names, ok, strict=True) if k], xyz[ok]


def skeleton_segments(names: list[str], xyz: np.ndarray) -> np.ndarray:
    """``(M, 2, 3)`` line segments of the upper-body skeleton between the keypoints present."""
    at = dict(zip(names, xyz, strict=True))
    segs = [(at[a], at[b]) for a, b in SKELETON_3D if a in at and b in at]
    return np.asarray(segs, dtype=np.float32).reshape(-1, 2, 3)


class Scene3D:
    """Scene nodes of the 3D view for one tab, updated frame by frame."""

    def __init__(self, client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
        self.client = client
        self.app = app
        self.cs = cs
        scene = client.scene
        self.root = scene.add_frame("/world", show_axes=False, visible=False)
        self.grid = scene.add_grid("/world/grid", width=6.0, height=6.0, cell_size=0.25, section_size=1.0)
        self.camera_frame = scene.add_frame(
            "/world/camera", show_axes=True, axes_length=0.1, axes_radius=0.004
        )
        self.frustum: Any = None
        self.points: Any = None
        self.kp3d: Any = None
        self.kp3d_lines: Any = None
        self.gt_cuboid: Any = None
        self.trk_cuboid: Any = None
        self.grasp: Any = None
        self.robots: RobotPair | None = None
        self._robot_name: str | None = None
        self._metadata: Mapping[str, Mapping[str, str]] = {}
        self._T_wc: np.ndarray | None = None
        self._camera_fitted = False

    @property
    def visible(self) -> bool:
        return bool(self.root.visible)

    @visible.setter
    def visible(self, value: bool) -> None:
        self.root.visible = value

    def reset_camera(self) -> None:
        """A view from behind and above the recording's camera, looking where it looks."""
        cam = self.client.camera
        T = self._T_wc
        if T is None:
            position, look_at = np.array([1.9, -1.6, 1.6]), np.array([0.0, 0.5, 0.9])
        else:
            c, fwd = T[:3, 3], T[:3, 2]
            fwd_h = np.array([fwd[0], fwd[1], 0.0])
            fwd_h = (
                fwd_h / np.linalg.norm(fwd_h) if np.linalg.norm(fwd_h) > 1e-6 else np.array([0.0, 1.0, 0.0])
            )
            side = np.cross(fwd_h, [0.0, 0.0, 1.0])
            position = c - 1.6 * fwd_h + 0.9 * side + np.array([0.0, 0.0, 0.9])
            look_at = c + 1.4 * fwd_h - np.array([0.0, 0.0, 0.3])
        with self.client.atomic():
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = np.asarray(position, dtype=np.float64)
            cam.look_at = np.asarray(look_at, dtype=np.float64)

    def set_recording(self, rec: SharedRecording | None) -> None:
        self._metadata = dict(getattr(rec.recording, "metadata", {}) or {}) if rec is not None else {}
        self._robot_name = None
        self._camera_fitted = False
        if self.robots is not None:
            self.robots.remove()
            self.robots = None

    def _ensure_robot(self, frame: Frame) -> None:
        if self._robot_name is not None:
            return
        names = tuple(frame.joints.names) if frame.joints is not None else ()
        gt = frame.extras.get("gt_joints") if frame.extras else None
        if not names and gt is not None:
            names = tuple(gt.names)
        name = profile_for(self._metadata, names)
        self._robot_name = name or ""
        if name:
            self.robots = RobotPair(self.client, name, on_ready=self.cs.request_render)

    def camera_pose(self, frame: Frame) -> np.ndarray:
        cam = frame.camera
        if cam is not None and cam.frame_id and frame.transforms:
            T = T_root_frame(frame.transforms, cam.frame_id)
            if T is not None:
                return T
        if self.robots is not None and self.robots.profile is not None:
            try:
                from robots.urdf import T_world_camera

                q = frame.joints.as_dict() if frame.joints is not None else None
                return np.asarray(T_world_camera(self.robots.profile, q), dtype=np.float64)
            except Exception:
                pass
        T = np.eye(4)
        # no pose known: a camera 1.5 m up, looking along +Y (optical z forward, y down)
        T[:3, :3] = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
        T[:3, 3] = (0.0, -1.0, 1.5)
        return T

    def update(
        self, frame: Frame, results: dict[str, Any], layers: Mapping[str, bool], disp: DisplayImage | None
    ) -> None:
        scene = self.client.scene
        self._ensure_robot(frame)
        self.grid.visible = bool(layers.get("grid", True))
        T_wc = self.camera_pose(frame)
        self._T_wc = T_wc
        if not self._camera_fitted:
            self._camera_fitted = True
            self.reset_camera()
        self.camera_frame.wxyz = _wxyz(T_wc[:3, :3])
        self.camera_frame.position = T_wc[:3, 3]
        cam = frame.camera
        # frustum + image
        if cam is not None and layers.get("frustum", True):
            img = disp.image if disp is not None and disp.image.size else frame.color
            if img is not None:
                scale = FRUSTUM_IMAGE_WIDTH / img.shape[1]
                small = cv2.resize(
                    img,
                    (FRUSTUM_IMAGE_WIDTH, max(int(img.shape[0] * scale), 1)),
                    interpolation=cv2.INTER_AREA,
                )
                fov = 2.0 * np.arctan2(cam.height / 2.0, cam.fy)
                if self.frustum is None:
                    self.frustum = scene.add_camera_frustum(
                        "/world/camera/frustum",
                        fov=float(fov),
                        aspect=cam.width / cam.height,
                        scale=0.25,
                        color=(90, 170, 255),
                        image=small,
                        format="jpeg",
                    )
                else:
                    self.frustum.image = small
                self.frustum.visible = True
        elif self.frustum is not None:
            self.frustum.visible = False
        # depth point cloud, in the camera frame
        depth_cam = frame.depth_camera or cam
        if frame.depth_m is not None and depth_cam is not None and layers.get("points", True):
            try:
                from pipelines.common.camera import depth_to_points

                colors = None
                if frame.color is not None and frame.color.shape[:2] == frame.depth_m.shape[:2]:
                    colors = frame.color
                pts, cols = depth_to_points(frame.depth_m, depth_cam, stride=4, colors=colors)
                if cols is None:
                    cols = np.full((len(pts), 3), 180, np.uint8)
                self.points = scene.add_point_cloud(
                    "/world/camera/points", points=pts.astype(np.float32), colors=cols, point_size=0.005
                )
            except Exception as e:
                log.debug("point cloud failed: %s", e)
        elif self.points is not None:
            self.points.visible = False
        # 3D keypoints (camera frame): the pose pipeline's or the recording's, lifted with depth if 2D only
        pose = results.get("pose")
        lifted = keypoints_3d(frame, pose) if layers.get("keypoints3d", True) else None
        if lifted is not None:
            names, xyz = lifted
            self.kp3d = scene.add_point_cloud(
                "/world/camera/keypoints3d",
                points=xyz,
                colors=(255, 150, 30),
                point_size=0.03,
                point_shape="circle",
            )
            segs = skeleton_segments(names, xyz)
            if len(segs):
                self.kp3d_lines = scene.add_line_segments(
                    "/world/camera/skeleton3d", points=segs, colors=(235, 235, 235), thickness=0.008
                )
        else:
            for h in (self.kp3d, self.kp3d_lines):
                if h is not None:
                    h.visible = False
        # object: the ground-truth cuboid and the tracker's, and the grasp pose
        show_obj = bool(layers.get("object", True))
        gt = frame.extras.get("gt_object") if frame.extras else None
        if isinstance(gt, dict) and gt.get("size_m") is not None and show_obj:
            T_obj = np.eye(4)
            T_obj[:3, :3] = matrix_from_quat_xyzw(
                np.asarray(gt.get("rotation_xyzw", (0, 0, 0, 1)), dtype=np.float64)
            )
            T_obj[:3, 3] = np.asarray(gt.get("position_m", (0, 0, 0)), dtype=np.float64)
            fid = str(gt.get("frame_id", ""))
            T_parent = T_root_frame(frame.transforms, fid) if fid else None
            if fid and fid == getattr(cam, "frame_id", None):
                T_parent = T_wc
            T_w = (T_parent if T_parent is not None else np.eye(4)) @ T_obj
            self.gt_cuboid = scene.add_box(
                "/world/object_gt",
                color=(215, 255, 0),
                dimensions=np.asarray(gt["size_m"], dtype=np.float64).reshape(3),
                wireframe=True,
                wxyz=_wxyz(T_w[:3, :3]),
                position=T_w[:3, 3],
            )
        elif self.gt_cuboid is not None:
            self.gt_cuboid.visible = False
        trk = results.get("tracker")
        cub = getattr(trk, "cuboid", None) if trk is not None else None
        self._draw_tracker_cuboid(cub, T_wc, show_obj)
        grasp = getattr(trk, "grasp", None) if trk is not None else None
        self._draw_grasp(grasp, T_wc, show_obj)
        # robots
        if self.robots is not None:
            rec_q: dict[str, float] | None = None
            if frame.joints is not None:
                rec_q = frame.joints.as_dict()
            elif frame.extras and frame.extras.get("gt_joints") is not None:
                rec_q = frame.extras["gt_joints"].as_dict()
            pred_q = None
            jd = getattr(pose, "joints_deg", None) if pose is not None else None
            if jd:
                pred_q = {k: float(np.deg2rad(v)) for k, v in dict(jd).items()}
            root = self.robots.root_link
            T_root = T_root_frame(frame.transforms, root) if root and frame.transforms else None
            try:
                self.robots.update(rec_q, pred_q, layers, T_root)
            except Exception as e:
                log.debug("robot update failed: %s", e)

    def _pose_of(self, obj: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """(position, R) of a tracker cuboid/grasp in the camera frame, from whatever fields it has."""
        for name in ("T_camera_object", "T_camera_grasp", "T_cam", "pose"):
            T = getattr(obj, name, None)
            if T is not None and np.shape(T) == (4, 4):
                T = np.asarray(T, dtype=np.float64)
                return T[:3, 3], T[:3, :3]
        pos = None
        for name in ("center_m", "position_m", "centre_m"):
            pos = getattr(obj, name, None)
            if pos is not None:
                break
        if pos is None:
            return None
        R = getattr(obj, "rotation", None)
        if R is None or np.shape(R) != (3, 3):
            R = np.eye(3)
        return np.asarray(pos, dtype=np.float64).reshape(3), np.asarray(R, dtype=np.float64)

    def _draw_tracker_cuboid(self, cub: Any, T_wc: np.ndarray, show: bool) -> None:
        pose = self._pose_of(cub) if cub is not None else None
        size = getattr(cub, "size_m", None) if cub is not None else None
        if pose is None or size is None or not show:
            if self.trk_cuboid is not None:
                self.trk_cuboid.visible = False
            return
        p, R = pose
        Rw = T_wc[:3, :3] @ R
        pw = T_wc[:3, :3] @ p + T_wc[:3, 3]
        self.trk_cuboid = self.client.scene.add_box(
            "/world/object_tracker",
            color=(255, 255, 255),
            dimensions=np.asarray(size, dtype=np.float64).reshape(3),
            wireframe=True,
            wxyz=_wxyz(Rw),
            position=pw,
        )

    def _draw_grasp(self, grasp: Any, T_wc: np.ndarray, show: bool) -> None:
        pose = self._pose_of(grasp) if grasp is not None else None
        if pose is None or not show:
            if self.grasp is not None:
                self.grasp.visible = False
            return
        p, R = pose
        self.grasp = self.client.scene.add_frame(
            "/world/grasp",
            axes_length=0.12,
            axes_radius=0.006,
            wxyz=_wxyz(T_wc[:3, :3] @ R),
            position=T_wc[:3, :3] @ p + T_wc[:3, 3],
        )
