"""Screen <-> image-pixel geometry of the labelling view: pure functions, no GUI.

The dashboard shows the frame on a plane in the 3D scene, with the camera fitted so the image fills the
canvas (letterboxed: bands on the sides or top and bottom, whatever the window's aspect). A pointer
at normalised canvas coordinates ``(sx, sy)`` (0..1, top-left origin, as viser's rect-select and drag
events report them) casts a pinhole ray from the camera; where it meets the image plane is a world
point, which the view maps to an image pixel. Doing this in closed form keeps box coordinates exact at
any window size (checked on a marked image in tests/test_labels_geometry.py).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.labels.boxes import BoxXYWH

Vec = Sequence[float] | np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if n == 0 or not np.isfinite(n):
        raise ValueError(f"degenerate vector {v}")
    return v / n


def camera_basis(position: Vec, look_at: Vec, up: Vec) -> np.ndarray:
    """Rows ``right, up, forward`` (3x3) of a look-at camera in world coordinates."""
    p, t, u = (np.asarray(a, dtype=np.float64) for a in (position, look_at, up))
    forward = _unit(t - p)
    right = _unit(np.cross(forward, u))
    true_up = np.cross(right, forward)
    return np.stack([right, true_up, forward])


def screen_ray(
    screen_xy: Vec,
    *,
    position: Vec,
    look_at: Vec,
    up: Vec,
    fov_y_rad: float,
    aspect: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Origin and unit direction of the ray through normalised canvas point ``screen_xy``.

    ``fov_y_rad`` is the vertical field of view, ``aspect`` the canvas width / height.
    """
    right, true_up, forward = camera_basis(position, look_at, up)
    half_h = np.tan(fov_y_rad / 2.0)
    half_w = half_h * aspect
    ndc_x = 2.0 * float(screen_xy[0]) - 1.0
    ndc_y = 1.0 - 2.0 * float(screen_xy[1])
    d = forward + ndc_x * half_w * right + ndc_y * half_h * true_up
    return np.asarray(position, dtype=np.float64), _unit(d)


def intersect_plane(
    origin: np.ndarray, direction: np.ndarray, plane_point: Vec, plane_normal: Vec
) -> np.ndarray | None:
    """Where a ray meets a plane; ``None`` when parallel or behind the camera."""
    n = np.asarray(plane_normal, dtype=np.float64)
    denom = float(direction @ n)
    if abs(denom) < 1e-12:
        return None
    t = float((np.asarray(plane_point, dtype=np.float64) - origin) @ n) / denom
    if t <= 0:
        return None
    return origin + t * direction


def world_to_screen(
    point: Vec,
    *,
    position: Vec,
    look_at: Vec,
    up: Vec,
    fov_y_rad: float,
    aspect: float,
) -> np.ndarray:
    """The inverse of :func:`screen_ray`: normalised canvas coordinates of a world point."""
    right, true_up, forward = camera_basis(position, look_at, up)
    rel = np.asarray(point, dtype=np.float64) - np.asarray(position, dtype=np.float64)
    z = float(rel @ forward)
    half_h = np.tan(fov_y_rad / 2.0)
    half_w = half_h * aspect
    ndc_x = float(rel @ right) / z / half_w
    ndc_y = float(rel @ true_up) / z / half_h
    return np.array([(ndc_x + 1.0) / 2.0, (1.0 - ndc_y) / 2.0])


def box_from_corners(p0: Vec, p1: Vec, image_size: tuple[int, int]) -> BoxXYWH | None:
    """The ``box_xywh`` spanned by two pixel points, clipped to the image; ``None`` if under 2 px."""
    w, h = image_size
    x0, x1 = sorted((float(p0[0]), float(p1[0])))
    y0, y1 = sorted((float(p0[1]), float(p1[1])))
    x0, x1 = min(max(x0, 0.0), w), min(max(x1, 0.0), w)
    y0, y1 = min(max(y0, 0.0), h), min(max(y1, 0.0), h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    return (x0, y0, x1 - x0, y1 - y0)


HANDLES = ("tl", "tr", "br", "bl", "center")


def handle_points(box: Vec) -> dict[str, tuple[float, float]]:
    x, y, w, h = (float(v) for v in box)
    return {
        "tl": (x, y),
        "tr": (x + w, y),
        "br": (x + w, y + h),
        "bl": (x, y + h),
        "center": (x + w / 2, y + h / 2),
    }


def drag_handle(
    box: Vec,
    handle: str,
    to_px: Vec,
    image_size: tuple[int, int],
    *,
    grab_offset: Vec = (0.0, 0.0),
) -> BoxXYWH | None:
    """The box after dragging ``handle`` (a corner resizes, the centre moves) to pixel ``to_px``.

    The opposite corner stays put; a moved box keeps its size and stays inside the image.
    """
    x, y, w, h = (float(v) for v in box)
    px, py = float(to_px[0]) - float(grab_offset[0]), float(to_px[1]) - float(grab_offset[1])
    W, H = image_size
    if handle == "center":
        nx = min(max(px - w / 2, 0.0), max(W - w, 0.0))
        ny = min(max(py - h / 2, 0.0), max(H - h, 0.0))
        return (nx, ny, w, h)
    opposite = {"tl": (x + w, y + h), "tr": (x, y + h), "br": (x, y), "bl": (x + w, y)}
    if handle not in opposite:
        raise ValueError(f"unknown handle {handle!r}; valid: {', '.join(HANDLES)}")
    return box_from_corners(opposite[handle], (px, py), image_size)
