"""Camera geometry: projection, unprojection, depth to points.

De-fisheye (the rectified camera and the remap) is :mod:`pipelines.common.undistort`; conversion to and
from ROS ``CameraInfo`` / Foxglove ``CameraCalibration`` messages is :mod:`app.recording.camera_msgs`
(recordings are the app's business).

Models (``CameraModel.distortion_model``):

- ``"none"``: ideal pinhole;
- ``"plumb_bob"`` / ``"rational_polynomial"``: OpenCV radial-tangential, ``D = (k1, k2, p1, p2[, k3[, k4,
  k5, k6[, s1, s2, s3, s4]]])`` exactly as ``cv2.projectPoints``;
- ``"equidistant"``: Kannala-Brandt fisheye exactly as ``cv2.fisheye``, ``D = (k1, k2, k3, k4)``,
  ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``. The incidence angle is
  computed with ``atan2``, so rays beyond 90 degrees (lenses wider than 180 degrees) project too.

Pixel convention: ``K`` follows ROS / OpenCV, so the centre of the pixel in column ``j``, row ``i`` is at
``(u, v) = (j, i)``. Camera frame: x right, y down, z forward (optical frame).

The forward models are written in numpy (vectorised, tested against ``cv2.projectPoints`` and
``cv2.fisheye.projectPoints``); the inverses are Newton iterations on those same forward models, so a
round trip is exact to ~1e-9 px instead of the ~1e-3 px of OpenCV's five fixed-point iterations.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np

from pipelines.common.errors import HandoverStudioError
from pipelines.common.types import CameraModel

RADTAN_MODELS = ("plumb_bob", "rational_polynomial")
FISHEYE_MODELS = ("equidistant",)
# Spellings seen in the wild for the same models.
_MODEL_ALIASES = {
    "": "none",
    "none": "none",
    "pinhole": "none",
    "plumb_bob": "plumb_bob",
    "radtan": "plumb_bob",
    "rational_polynomial": "rational_polynomial",
    "equidistant": "equidistant",
    "fisheye": "equidistant",
    "kannala_brandt": "equidistant",
    "kannala-brandt": "equidistant",
}
# A mild Kannala-Brandt lens (monotonic well past 100 degrees off-axis), the default of fisheye_camera().
DEFAULT_FISHEYE_D: tuple[float, float, float, float] = (-0.02, 0.004, -0.0005, 0.0)


class CameraError(HandoverStudioError):
    """A camera model or camera message that cannot be used (the message says which field and why)."""


# --------------------------------------------------------------------------------------------------
# construction helpers


def _normalise_model(name: str, D: np.ndarray) -> str:
    key = str(name).strip().lower()
    if key not in _MODEL_ALIASES:
        raise CameraError(
            f"unsupported distortion_model {name!r}; valid: plumb_bob, rational_polynomial, equidistant, none"
        )
    model = _MODEL_ALIASES[key]
    if model == "none" and D.size and np.any(D != 0):
        model = "plumb_bob" if D.size <= 5 else "rational_polynomial"
    return model


def make_camera(
    width: int,
    height: int,
    K: np.ndarray | Sequence[float],
    D: np.ndarray | Sequence[float] = (),
    distortion_model: str = "none",
    frame_id: str = "",
) -> CameraModel:
    """A validated :class:`CameraModel` (``K`` 3x3 or 9 values; ``D`` checked against the model)."""
    K_arr = np.asarray(K, dtype=np.float64)
    if K_arr.size != 9:
        raise CameraError(f"camera K must have 9 values, got {K_arr.size}")
    K_arr = K_arr.reshape(3, 3).copy()
    D_arr = np.asarray(D, dtype=np.float64).reshape(-1).copy()
    model = _normalise_model(distortion_model, D_arr)
    if not (np.all(np.isfinite(K_arr)) and np.all(np.isfinite(D_arr))):
        raise CameraError("camera K or D holds NaN or infinity")
    if K_arr[0, 0] <= 0 or K_arr[1, 1] <= 0:
        raise CameraError(
            f"camera K has non-positive focal lengths fx={K_arr[0, 0]}, fy={K_arr[1, 1]} (uncalibrated?)"
        )
    if int(width) <= 0 or int(height) <= 0:
        raise CameraError(f"camera size must be positive, got {width}x{height}")
    if model in FISHEYE_MODELS:
        if D_arr.size < 4:
            D_arr = np.concatenate([D_arr, np.zeros(4 - D_arr.size)])
        elif D_arr.size > 4:
            if np.any(D_arr[4:] != 0):
                raise CameraError(f"equidistant distortion takes 4 coefficients, got {D_arr.size}")
            D_arr = D_arr[:4].copy()
    elif model in RADTAN_MODELS:
        if D_arr.size > 14:
            raise CameraError(f"{model} distortion takes at most 14 coefficients, got {D_arr.size}")
        # Missing trailing coefficients are zeros (drivers publish plumb_bob with D = [] or 4 values).
        full = next(n for n in (5, 8, 12, 14) if n >= D_arr.size)
        D_arr = np.concatenate([D_arr, np.zeros(full - D_arr.size)])
        if D_arr.size == 14:
            if np.any(D_arr[12:] != 0):
                raise CameraError("tilted-sensor distortion (D[12:14] != 0) is not supported")
            D_arr = D_arr[:12].copy()
    else:
        D_arr = np.zeros(0)
    return CameraModel(
        width=int(width),
        height=int(height),
        K=K_arr,
        D=D_arr,
        distortion_model=model,
        frame_id=str(frame_id),
    )


def normalised_camera(camera: CameraModel) -> CameraModel:
    """``camera`` with its model name and ``D`` normalised (cheap when already normalised)."""
    if not (
        isinstance(camera.K, np.ndarray) and camera.K.shape == (3, 3) and isinstance(camera.D, np.ndarray)
    ):
        pass
    elif (
        camera.distortion_model in RADTAN_MODELS
        and camera.D.size in (4, 5, 8, 12)
        or camera.distortion_model in FISHEYE_MODELS
        and camera.D.size == 4
        or camera.distortion_model == "none"
    ):
        return camera
    return make_camera(
        camera.width, camera.height, camera.K, camera.D, camera.distortion_model, camera.frame_id
    )


def is_pinhole(camera: CameraModel) -> bool:
    """True when ``camera`` has no distortion (model ``"none"``, or radial-tangential with all-zero ``D``)."""
    return camera.distortion_model == "none" or (
        camera.distortion_model in RADTAN_MODELS and not np.any(np.asarray(camera.D))
    )


def pinhole_camera(width: int, height: int, fov_deg: float, *, frame_id: str = "camera") -> CameraModel:
    """An ideal pinhole camera with horizontal field of view ``fov_deg``, square pixels, centred principal point."""
    if not 0.0 < fov_deg < 180.0:
        raise CameraError(f"pinhole field of view must be in (0, 180) degrees, got {fov_deg}")
    f = (width / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return make_camera(width, height, K, (), "none", frame_id)


def fisheye_camera(
    width: int,
    height: int,
    fov_deg: float,
    D: Sequence[float] = DEFAULT_FISHEYE_D,
    *,
    frame_id: str = "camera",
) -> CameraModel:
    """A Kannala-Brandt (``cv2.fisheye``) camera whose horizontal field of view is ``fov_deg``.

    The focal length is chosen so that the left and right image edges (through the principal point) see
    rays at ``fov_deg / 2`` off-axis. Raises :class:`CameraError` if the lens polynomial folds back
    (is not monotonic) anywhere inside the image, which would make unprojection ambiguous.
    """
    if not 0.0 < fov_deg < 330.0:
        raise CameraError(f"fisheye field of view must be in (0, 330) degrees, got {fov_deg}")
    D_arr = np.asarray(D, dtype=np.float64).reshape(-1)
    if D_arr.size != 4:
        raise CameraError(f"fisheye D takes 4 coefficients, got {D_arr.size}")
    half = math.radians(fov_deg) / 2.0
    f = (width / 2.0) / float(_theta_d(np.array([half]), D_arr)[0])
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    cam = make_camera(width, height, K, D_arr, "equidistant", frame_id)
    # Monotonic up to the image corner: d theta_d / d theta > 0.
    corner_td = math.hypot(width / 2.0, height / 2.0) / f
    theta = np.linspace(0.0, max(corner_td, half) * 1.2, 2000)
    if np.any(np.diff(_theta_d(theta, D_arr)) <= 0):
        raise CameraError(
            f"fisheye D={tuple(D_arr)} is not monotonic inside a {width}x{height} image at {fov_deg} deg"
        )
    return cam


# --------------------------------------------------------------------------------------------------
# forward models on normalised coordinates


def _theta_d(theta: np.ndarray, D: np.ndarray) -> np.ndarray:
    t2 = theta * theta
    return theta * (1.0 + t2 * (D[0] + t2 * (D[1] + t2 * (D[2] + t2 * D[3]))))


def _radtan(xy: np.ndarray, D: np.ndarray) -> np.ndarray:
    """OpenCV's distortion of normalised coordinates ``(N, 2)`` (same formula as ``cv2.projectPoints``)."""
    d = np.zeros(12)
    d[: D.size] = D
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4
    return np.stack([xd, yd], axis=1)


def _to_pixels(camera: CameraModel, xy: np.ndarray) -> np.ndarray:
    K = camera.K
    u = K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2]
    v = K[1, 1] * xy[:, 1] + K[1, 2]
    return np.stack([u, v], axis=1)


def _from_pixels(camera: CameraModel, uv: np.ndarray) -> np.ndarray:
    K = camera.K
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y], axis=1)


def _as_points(points: np.ndarray, ncols: int, what: str) -> tuple[np.ndarray, tuple[int, ...]]:
    arr = np.asarray(points, dtype=np.float64)
    if arr.shape[-1:] != (ncols,):
        raise CameraError(f"{what} must have shape (..., {ncols}), got {arr.shape}")
    lead = arr.shape[:-1]
    return arr.reshape(-1, ncols), lead


def project(camera: CameraModel, points_cam: np.ndarray) -> np.ndarray:
    """Pixels ``(N, 2)`` of 3D points ``(N, 3)`` in metres in the camera's optical frame, with distortion.

    Points that the model cannot see (``z <= 0`` for pinhole and radial-tangential models, the optical
    centre itself) come back as NaN. Any leading shape ``(..., 3)`` is kept: ``(..., 2)`` comes out.
    """
    camera = normalised_camera(camera)
    P, lead = _as_points(points_cam, 3, "points_cam")
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        if camera.distortion_model in FISHEYE_MODELS:
            rho = np.hypot(x, y)
            theta = np.arctan2(rho, z)
            td = _theta_d(theta, camera.D)
            scale = np.where(rho > 0, td / np.where(rho > 0, rho, 1.0), 0.0)
            xy = np.stack([x * scale, y * scale], axis=1)
            xy[(rho == 0) & (z <= 0)] = np.nan
        else:
            xy = np.stack([x / z, y / z], axis=1)
            xy[z <= 0] = np.nan
            if camera.distortion_model in RADTAN_MODELS:
                xy = _radtan(xy, camera.D)
    return _to_pixels(camera, xy).reshape(*lead, 2)


# --------------------------------------------------------------------------------------------------
# inverse models


def _undistort_radtan(xy_d: np.ndarray, D: np.ndarray, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``_radtan(xy) = xy_d`` by Newton's method (numerical 2x2 Jacobian), damped on overshoot."""
    xy = xy_d.copy()
    h = 1e-7
    ex = np.array([h, 0.0])
    ey = np.array([0.0, h])
    res = _radtan(xy, D) - xy_d
    for _ in range(iterations):
        err = np.abs(res).max(axis=1)
        active = err > 1e-14
        if not np.any(active):
            break
        a = xy[active]
        r = res[active]
        jx = (_radtan(a + ex, D) - _radtan(a - ex, D)) / (2 * h)
        jy = (_radtan(a + ey, D) - _radtan(a - ey, D)) / (2 * h)
        det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        dx = (jy[:, 1] * r[:, 0] - jy[:, 0] * r[:, 1]) / det
        dy = (-jx[:, 1] * r[:, 0] + jx[:, 0] * r[:, 1]) / det
        step = np.stack([dx, dy], axis=1)
        new = a - step
        new_res = _radtan(new, D) - xy_d[active]
        worse = np.abs(new_res).max(axis=1) > np.abs(r).max(axis=1)
        if np.any(worse):  # halve the step where Newton overshot
            new[worse] = a[worse] - 0.5 * step[worse]
            new_res[worse] = _radtan(new[worse], D) - xy_d[active][worse]
        xy[active] = new
        res[active] = new_res
    return xy, np.abs(res).max(axis=1)


def _undistort_fisheye_theta(
    theta_d: np.ndarray, D: np.ndarray, iterations: int = 30
) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``_theta_d(theta) = theta_d`` for ``theta >= 0`` by Newton's method."""
    theta = theta_d.copy()
    for _ in range(iterations):
        t2 = theta * theta
        f = _theta_d(theta, D) - theta_d
        if np.all(np.abs(f) < 1e-14):
            break
        df = 1.0 + t2 * (3 * D[0] + t2 * (5 * D[1] + t2 * (7 * D[2] + t2 * 9 * D[3])))
        df = np.where(np.abs(df) < 1e-9, 1e-9, df)
        theta = np.clip(theta - f / df, 0.0, math.pi * 1.5)
    return theta, np.abs(_theta_d(theta, D) - theta_d)


def pixel_rays(camera: CameraModel, uv: np.ndarray) -> np.ndarray:
    """Unit-length viewing rays ``(N, 3)`` in the optical frame for pixels ``(N, 2)`` (distortion inverted).

    Works for any incidence angle, including fisheye rays beyond 90 degrees (``z < 0``). Pixels where the
    inverse does not converge to 1e-4 px (outside the lens polynomial's valid domain) are NaN.
    """
    camera = normalised_camera(camera)
    UV, lead = _as_points(uv, 2, "uv")
    xy_d = _from_pixels(camera, UV)
    f = max(camera.fx, camera.fy)
    if camera.distortion_model in FISHEYE_MODELS:
        theta_d = np.hypot(xy_d[:, 0], xy_d[:, 1])
        theta, res = _undistort_fisheye_theta(theta_d, camera.D)
        with np.errstate(divide="ignore", invalid="ignore"):
            direction = np.where(theta_d[:, None] > 0, xy_d / theta_d[:, None], 0.0)
        s = np.sin(theta)
        rays = np.stack([direction[:, 0] * s, direction[:, 1] * s, np.cos(theta)], axis=1)
        bad = res * f > 1e-4
    else:
        if camera.distortion_model in RADTAN_MODELS:
            xy, res = _undistort_radtan(xy_d, camera.D)
            bad = res * f > 1e-4
        else:
            xy = xy_d
            bad = np.zeros(len(xy), dtype=bool)
        rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    rays[bad | ~np.all(np.isfinite(UV), axis=1)] = np.nan
    return rays.reshape(*lead, 3)


def unproject(camera: CameraModel, uv: np.ndarray, depth_m: np.ndarray | float = 1.0) -> np.ndarray:
    """3D points ``(N, 3)`` in the optical frame of pixels ``(N, 2)`` at z-depth ``depth_m`` (scalar or ``(N,)``).

    ``depth_m`` is the z coordinate (what a depth camera measures), not the distance along the ray.
    Fisheye pixels whose ray looks sideways or backwards (90 degrees or more off-axis) have no z-depth
    and come back NaN; use :func:`pixel_rays` for those.
    """
    rays = pixel_rays(camera, uv)
    lead = rays.shape[:-1]
    R = rays.reshape(-1, 3)
    d = np.broadcast_to(np.asarray(depth_m, dtype=np.float64), lead).reshape(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = R[:, 2]
        pts = R * (d / np.where(z > 1e-12, z, np.nan))[:, None]
    return pts.reshape(*lead, 3)


# --------------------------------------------------------------------------------------------------
# caches of per-camera grids


def camera_key(camera: CameraModel) -> tuple[Any, ...]:
    """A hashable key of everything that shapes the camera's rays (for caches of per-camera grids)."""
    return (
        camera.width,
        camera.height,
        camera.distortion_model,
        np.asarray(camera.K, dtype=np.float64).tobytes(),
        np.asarray(camera.D, dtype=np.float64).tobytes(),
    )


# --------------------------------------------------------------------------------------------------
# depth images

T = TypeVar("T")


def cached_per_camera(cache: OrderedDict[Any, T], key: Any, make: Callable[[], T], maxsize: int = 8) -> T:
    """``cache[key]``, built by ``make()`` on a miss; beyond ``maxsize`` the least recently used go.

    For per-camera grids (rays, remap tables): a handful of cameras, each entry costly to build."""
    value = cache.get(key)
    if value is None:
        value = make()
        cache[key] = value
        while len(cache) > maxsize:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return value


_RAY_GRIDS: OrderedDict[tuple[Any, ...], tuple[np.ndarray, np.ndarray]] = OrderedDict()


def _ray_grid(camera: CameraModel, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel ``(h, w, 3)`` float32 rays scaled to ``z = 1`` and where they exist (``(h, w)`` bool), cached."""

    def make() -> tuple[np.ndarray, np.ndarray]:
        cols = np.arange(0, camera.width, stride, dtype=np.float64)
        rows = np.arange(0, camera.height, stride, dtype=np.float64)
        jj, ii = np.meshgrid(cols, rows)
        uv = np.stack([jj.ravel(), ii.ravel()], axis=1)
        grid = unproject(camera, uv, 1.0).reshape(len(rows), len(cols), 3).astype(np.float32)
        return grid, np.all(np.isfinite(grid), axis=2)

    return cached_per_camera(_RAY_GRIDS, (*camera_key(camera), stride), make)


def depth_to_points(
    depth_m: np.ndarray,
    camera: CameraModel,
    *,
    stride: int = 1,
    colors: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Point cloud of a depth image: ``(N, 3)`` float32 metres in the camera's optical frame.

    ``depth_m`` is ``HxW`` z-depth in metres (0, negative or non-finite = no measurement); every
    ``stride``-th row and column is used. ``colors`` (``HxWx3 uint8``, same size) gives the matching
    ``(N, 3)`` colours, else ``None``. Distortion is inverted per pixel (the ray grid is cached per camera).
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise CameraError(f"depth image must be HxW, got shape {depth.shape}")
    if depth.shape != (camera.height, camera.width):
        raise CameraError(
            f"depth image is {depth.shape[1]}x{depth.shape[0]} but its camera is {camera.width}x{camera.height}"
        )
    if stride < 1:
        raise CameraError(f"stride must be >= 1, got {stride}")
    if colors is not None and (colors.shape[:2] != depth.shape or colors.ndim != 3 or colors.shape[2] < 3):
        raise CameraError(f"colors must be HxWx3 of the depth image's size {depth.shape}, got {colors.shape}")
    camera = normalised_camera(camera)
    d = depth[::stride, ::stride].astype(np.float32, copy=False)
    grid, grid_ok = _ray_grid(camera, stride)
    with np.errstate(invalid="ignore"):
        valid = (d > 0) & grid_ok  # NaN > 0 is False
    valid &= np.isfinite(d)
    # np.compress on flat rows is ~5x faster than boolean indexing of an (h, w, 3) array
    flat = valid.ravel()
    pts = np.compress(flat, grid.reshape(-1, 3), axis=0)
    pts *= np.compress(flat, d.ravel())[:, None]
    cols = None
    if colors is not None:
        c = np.ascontiguousarray(colors[::stride, ::stride, :3]).reshape(-1, 3)
        cols = np.compress(flat, c, axis=0).astype(np.uint8, copy=False)
    return pts, cols


def horizontal_fov_deg(camera: CameraModel) -> float:
    """The angle between the rays of the left and right image edges through the principal point, in degrees."""
    rays = pixel_rays(camera, np.array([[-0.5, camera.cy], [camera.width - 0.5, camera.cy]]))
    # Sum of the two off-axis angles, so that fields of view beyond 180 degrees come out right.
    return float(np.degrees(np.sum(np.arccos(np.clip(rays[:, 2], -1.0, 1.0)))))
