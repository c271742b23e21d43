"""Per-pixel viewing rays for the renderer, and the cameras the generator renders with.

Geometry comes from :mod:`pipelines.common.camera` so that the rendered pixels, the projected keypoints
and every consumer agree: ``K`` follows ROS / OpenCV (the centre of pixel column ``j``, row ``i`` is at
``(u, v) = (j, i)``), so the ray of pixel ``(i, j)`` passes through ``(j, i)``.
"""

from __future__ import annotations

import numpy as np

from pipelines.common.camera import fisheye_camera, pinhole_camera, pixel_rays, project
from pipelines.common.types import CameraModel

__all__ = ["camera_rays", "fisheye_camera", "pinhole_camera", "project_points"]


def camera_rays(camera: CameraModel) -> np.ndarray:
    """``(H, W, 3) float32`` unit ray directions in the optical frame (x right, y down, z forward).

    Pixels outside a lens model's valid domain get a ray pointing backwards, which hits nothing.
    """
    jj, ii = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
    rays = pixel_rays(camera, np.stack([jj, ii], axis=-1).reshape(-1, 2)).reshape(
        camera.height, camera.width, 3
    )
    bad = ~np.all(np.isfinite(rays), axis=-1)
    rays[bad] = (0.0, 0.0, -1.0)
    return rays.astype(np.float32)


def project_points(camera: CameraModel, points_cam: np.ndarray) -> np.ndarray:
    """``(N, 3)`` optical-frame points (m) -> ``(N, 2)`` pixels (NaN where the model cannot see them)."""
    return project(camera, np.asarray(points_cam, dtype=float).reshape(-1, 3))
