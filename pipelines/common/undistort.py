"""De-fisheye: remap an image (and its pixels) from a distorted camera to an ideal pinhole one.

:class:`Undistorter` builds the rectified camera (``balance`` between all pixels valid and every source
pixel kept, ``fov_scale`` to widen it; fisheyes beyond 160 degrees keep to 80 degrees off axis) and
the remap tables once, from the forward and inverse models of :mod:`pipelines.common.camera`;
:func:`cached_undistorter` shares one per camera and settings.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any

import cv2
import numpy as np

from pipelines.common.camera import (
    FISHEYE_MODELS,
    RADTAN_MODELS,
    CameraError,
    cached_per_camera,
    camera_key,
    is_pinhole,
    make_camera,
    normalised_camera,
    pixel_rays,
    project,
)
from pipelines.common.types import CameraModel


def _plausible_new_matrix(P: np.ndarray, out_size: tuple[int, int]) -> bool:
    w, h = out_size
    return bool(
        np.all(np.isfinite(P))
        and P[0, 0] > 0
        and P[1, 1] > 0
        and -w <= P[0, 2] <= 2 * w
        and -h <= P[1, 2] <= 2 * h
    )


_WIDE_MAX_ANGLE_RAD = math.radians(80.0)  # a pinhole image cannot show rays at 90 degrees; keep to 80


def _wide_fisheye_new_matrix(
    camera: CameraModel, balance: float, fov_scale: float, out_size: tuple[int, int]
) -> np.ndarray:
    """A pinhole output matrix for a fisheye whose edges see rays at or past 90 degrees.

    Rays through the image edges are clamped to 80 degrees off-axis before they are put on the z = 1
    plane; ``balance`` 0 fits the largest view inside every edge, 1 the smallest view holding them all.
    """
    w, h = camera.width, camera.height
    t = np.linspace(0.0, 1.0, 33)
    edges = {
        "left": np.stack([np.zeros_like(t), t * (h - 1)], 1),
        "right": np.stack([np.full_like(t, w - 1.0), t * (h - 1)], 1),
        "top": np.stack([t * (w - 1), np.zeros_like(t)], 1),
        "bottom": np.stack([t * (w - 1), np.full_like(t, h - 1.0)], 1),
    }
    xy: dict[str, np.ndarray] = {}
    for name, uv in edges.items():
        rays = pixel_rays(camera, uv)
        rays = rays[np.all(np.isfinite(rays), axis=1)]
        angle = np.arccos(np.clip(rays[:, 2], -1.0, 1.0))
        scale = np.tan(np.minimum(angle, _WIDE_MAX_ANGLE_RAD)) / np.maximum(
            np.linalg.norm(rays[:, :2], axis=1), 1e-12
        )
        xy[name] = rays[:, :2] * scale[:, None]
    inner = (xy["left"][:, 0].max(), xy["right"][:, 0].min(), xy["top"][:, 1].max(), xy["bottom"][:, 1].min())
    allxy = np.concatenate(list(xy.values()))
    outer = (allxy[:, 0].min(), allxy[:, 0].max(), allxy[:, 1].min(), allxy[:, 1].max())
    left, right, top, bottom = (a + balance * (b - a) for a, b in zip(inner, outer, strict=True))
    ow, oh = out_size
    f_in = max(ow / (inner[1] - inner[0]), oh / (inner[3] - inner[2]))
    f_out = min(ow / (outer[1] - outer[0]), oh / (outer[3] - outer[2]))
    f = (f_in + balance * (f_out - f_in)) / fov_scale
    cx = (ow - 1) / 2.0 - f * (left + right) / 2.0
    cy = (oh - 1) / 2.0 - f * (top + bottom) / 2.0
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def _new_camera_matrix(
    camera: CameraModel, balance: float, fov_scale: float, out_size: tuple[int, int]
) -> np.ndarray:
    size = (camera.width, camera.height)
    if camera.distortion_model in FISHEYE_MODELS:
        P = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
            camera.K,
            camera.D.reshape(4, 1),
            size,
            np.eye(3),
            balance=float(balance),
            new_size=out_size,
            fov_scale=float(fov_scale),
        )
        P = np.asarray(P, dtype=np.float64)
        if not _plausible_new_matrix(P, out_size):
            # OpenCV's estimate breaks down when the image edges see rays at or beyond 90 degrees.
            P = _wide_fisheye_new_matrix(camera, balance, fov_scale, out_size)
        return P
    if camera.distortion_model in RADTAN_MODELS and not is_pinhole(camera):
        P, _ = cv2.getOptimalNewCameraMatrix(camera.K, camera.D, size, float(balance), out_size)
        P = np.asarray(P, dtype=np.float64)
    else:
        sx, sy = out_size[0] / camera.width, out_size[1] / camera.height
        P = np.diag([sx, sy, 1.0]) @ camera.K
    # Same meaning as cv2.fisheye's fov_scale: a divisor of the new focal length, about the centre.
    c = np.array([(out_size[0] - 1) / 2.0, (out_size[1] - 1) / 2.0])
    P[0, 0] /= fov_scale
    P[1, 1] /= fov_scale
    P[0, 1] /= fov_scale
    P[:2, 2] = c + (P[:2, 2] - c) / fov_scale
    return P


class Undistorter:
    """The de-fisheye remap of the occlusion paper: a distorted image in, a pinhole image out.

    The remap tables are computed once here (from this module's own forward model, so they agree with
    :func:`project` to the pixel) and reused by every call. ``balance`` in [0, 1] trades cropping for
    black borders (0: only valid pixels, as ``cv2.fisheye``'s ``balance`` and ``cv2.getOptimalNewCameraMatrix``'s
    ``alpha``); ``fov_scale`` > 1 widens the output field of view by dividing the new focal length.
    ``camera_out`` is the pinhole :class:`CameraModel` of the output image. Use
    ``interpolation=cv2.INTER_NEAREST`` for depth images.
    """

    def __init__(
        self,
        camera: CameraModel,
        *,
        balance: float = 0.0,
        fov_scale: float = 1.0,
        out_size: tuple[int, int] | None = None,
        interpolation: int = cv2.INTER_LINEAR,
    ) -> None:
        if not 0.0 <= balance <= 1.0:
            raise CameraError(f"balance must be in [0, 1], got {balance}")
        if fov_scale <= 0:
            raise CameraError(f"fov_scale must be positive, got {fov_scale}")
        self.camera = normalised_camera(camera)
        self.balance = float(balance)
        self.fov_scale = float(fov_scale)
        w, h = out_size or (self.camera.width, self.camera.height)
        self.interpolation = interpolation
        P = _new_camera_matrix(self.camera, balance, fov_scale, (int(w), int(h)))
        self.camera_out: CameraModel = make_camera(w, h, P, (), "none", self.camera.frame_id)
        jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        uv_out = np.stack([jj.ravel(), ii.ravel()], axis=1)
        rays = pixel_rays(self.camera_out, uv_out)
        src = project(self.camera, rays).astype(np.float32)
        src[~np.all(np.isfinite(src), axis=1)] = -1.0e4  # outside the source: border value
        map_x = np.ascontiguousarray(src[:, 0].reshape(h, w))
        map_y = np.ascontiguousarray(src[:, 1].reshape(h, w))
        self.map_x, self.map_y = map_x, map_y
        # Fixed-point maps remap about twice as fast as float maps.
        self._map1, self._map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """The rectified image (``camera_out`` size), same dtype and channels as ``image``."""
        if image.shape[:2] != (self.camera.height, self.camera.width):
            raise CameraError(
                f"image is {image.shape[1]}x{image.shape[0]} but the camera is {self.camera.width}x{self.camera.height}"
            )
        if is_pinhole(self.camera) and self.camera_out.K.tobytes() == self.camera.K.tobytes():
            return image
        if image.dtype == bool:  # masks: nearest neighbour on uint8
            out = cv2.remap(image.astype(np.uint8), self._map1, self._map2, cv2.INTER_NEAREST)
            return np.asarray(out).astype(bool)
        out = cv2.remap(
            image,
            self._map1,
            self._map2,
            self.interpolation,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0.0, 0.0, 0.0, 0.0),
        )
        return np.asarray(out)

    def undistort_points(self, uv: np.ndarray) -> np.ndarray:
        """Source (distorted) pixels ``(N, 2)`` -> pixels of the rectified image."""
        return project(self.camera_out, pixel_rays(self.camera, uv))

    def distort_points(self, uv_out: np.ndarray) -> np.ndarray:
        """Pixels of the rectified image ``(N, 2)`` -> source (distorted) pixels."""
        return project(self.camera, pixel_rays(self.camera_out, uv_out))


_UNDISTORTERS: OrderedDict[tuple[Any, ...], Undistorter] = OrderedDict()


def cached_undistorter(camera: CameraModel, *, balance: float = 0.0, fov_scale: float = 1.0) -> Undistorter:
    """An :class:`Undistorter` shared by every caller with the same camera and settings (8 kept, LRU)."""
    key = (*camera_key(camera), float(balance), float(fov_scale))
    return cached_per_camera(
        _UNDISTORTERS, key, lambda: Undistorter(camera, balance=balance, fov_scale=fov_scale)
    )
