"""De-fisheye (section III): every frame is rectified to a pinhole image before keypoints and masks.

A thin, caching wrapper over :class:`pipelines.common.undistort.Undistorter`: colour is remapped bilinearly,
depth (aligned with colour) by nearest neighbour, and results found in the rectified image (keypoints,
polygons, masks) are mapped back to the frame's own pixels so every output of the pipeline is in frame
pixels. A frame without a camera model, or with a pinhole one, passes through unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipelines.common.camera import is_pinhole
from pipelines.common.types import CameraModel
from pipelines.common.undistort import Undistorter


@dataclass(frozen=True)
class Rectified:
    """A rectified frame: images in the pinhole ``camera`` (``None`` when no camera model was known)."""

    rgb: np.ndarray
    depth_m: np.ndarray | None
    camera: CameraModel | None
    applied: bool


class DeFisheye:
    """Rectify frames of one (or a few) cameras; map rectified-image results back to frame pixels."""

    def __init__(self, *, balance: float = 0.0, fov_scale: float = 1.0, enabled: bool = True) -> None:
        self.balance = balance
        self.fov_scale = fov_scale
        self.enabled = enabled
        self._key: tuple[object, ...] | None = None
        self._color: Undistorter | None = None
        self._depth: Undistorter | None = None
        self._back: tuple[np.ndarray, np.ndarray] | None = None

    def _setup(self, camera: CameraModel) -> Undistorter:
        key = (camera.width, camera.height, camera.distortion_model, camera.K.tobytes(), camera.D.tobytes())
        if key != self._key or self._color is None:
            self._color = Undistorter(camera, balance=self.balance, fov_scale=self.fov_scale)
            self._depth = None
            self._back = None
            self._key = key
        return self._color

    def active(self, camera: CameraModel | None) -> bool:
        return self.enabled and camera is not None and not is_pinhole(camera)

    def rectify(self, rgb: np.ndarray, depth_m: np.ndarray | None, camera: CameraModel | None) -> Rectified:
        """The de-fisheyed colour (and depth of the same size) and the rectified pinhole camera."""
        if camera is None or not self.active(camera):
            return Rectified(rgb, depth_m, camera, False)
        und = self._setup(camera)
        out_rgb = und(rgb)
        out_depth = None
        if depth_m is not None and depth_m.shape[:2] == rgb.shape[:2]:
            if self._depth is None:
                self._depth = Undistorter(
                    camera, balance=self.balance, fov_scale=self.fov_scale, interpolation=cv2.INTER_NEAREST
                )
            out_depth = self._depth(depth_m)
        return Rectified(out_rgb, out_depth, und.camera_out, True)

    def to_rectified(self, camera: CameraModel | None, xy: np.ndarray) -> np.ndarray:
        """Frame pixels ``(N, 2)`` -> rectified-image pixels (identity when inactive)."""
        if camera is None or not self.active(camera):
            return np.asarray(xy, float)
        return self._setup(camera).undistort_points(np.asarray(xy, float))

    def to_frame(self, camera: CameraModel | None, xy: np.ndarray) -> np.ndarray:
        """Rectified-image pixels ``(N, 2)`` -> frame pixels (identity when inactive)."""
        if camera is None or not self.active(camera):
            return np.asarray(xy, float)
        return self._setup(camera).distort_points(np.asarray(xy, float))

    def mask_to_frame(self, camera: CameraModel | None, mask: np.ndarray) -> np.ndarray:
        """A rectified-image bool mask -> frame pixels (nearest neighbour through a cached inverse map)."""
        if camera is None or not self.active(camera):
            return mask
        und = self._setup(camera)
        if self._back is None:
            w, h = camera.width, camera.height
            jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            dst = und.undistort_points(np.stack([jj.ravel(), ii.ravel()], axis=1)).astype(np.float32)
            dst[~np.all(np.isfinite(dst), axis=1)] = -1.0e4
            self._back = (
                np.ascontiguousarray(dst[:, 0].reshape(h, w)),
                np.ascontiguousarray(dst[:, 1].reshape(h, w)),
            )
        mx, my = self._back
        out = cv2.remap(mask.astype(np.uint8), mx, my, cv2.INTER_NEAREST, borderValue=(0,))
        return np.asarray(out).astype(bool)
