"""What a real camera adds: sensor noise and vignetting, JPEG, depth noise and holes, motion blur.

Colour: ``v = 255 * gain * vignette * c``; each channel gets Gaussian noise of standard deviation
``read_noise + shot_noise * v`` (a linear stand-in for photon noise), then clipping to ``uint8``.
Depth (a RealSense-like active stereo sensor): valid between ``min_range_m`` and ``max_range_m``;
noise and quantisation live in disparity ``d = stereo_fb / z`` (``stereo_fb`` = focal length x
baseline, px m): Gaussian ``disparity_sigma_px`` per 2x2 block (stereo matching correlates
neighbours), rounded to ``disparity_step_px`` sub-pixel steps, so the depth error grows with ``z^2``
(about 2 mm at 1 m, 20 mm at 3 m); holes at depth edges
(probability ``edge_hole_p``), in the occlusion shadow left of near surfaces (``shadow_px`` wide),
random speckle holes (``speckle_p``) and more holes far away. Noise comes from a counter-based hash of
(seed, frame, pixel), so the same seed gives the same bytes. Motion blur averages along the image-space
motion of each entity over the exposure: kernel length = speed (px / frame) x ``exposure_fraction``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit


@dataclass(frozen=True)
class SensorParams:
    read_noise: float = 2.0
    shot_noise: float = 0.02
    gain: float = 1.0
    vignette: float = 0.28
    jpeg_quality: int = 88
    stereo_fb: float = 30.0  # 600 px x 0.05 m
    disparity_sigma_px: float = 0.08
    disparity_step_px: float = 1.0 / 16.0
    min_range_m: float = 0.2
    max_range_m: float = 6.0
    edge_jump_m: float = 0.06
    edge_hole_p: float = 0.55
    shadow_px: int = 4
    speckle_p: float = 0.003
    exposure_fraction: float = 0.5


@njit(cache=True, inline="always")
def _hash(a: np.uint64) -> np.uint64:
    a ^= a >> np.uint64(33)
    a *= np.uint64(0xFF51AFD7ED558CCD)
    a ^= a >> np.uint64(33)
    a *= np.uint64(0xC4CEB9FE1A85EC53)
    a ^= a >> np.uint64(33)
    return a


@njit(cache=True, inline="always")
def _gauss(h: np.uint64) -> float:
    # sum of four 16-bit uniforms: mean 2, variance 4/12 -> standardised (close to Gaussian)
    s = 0.0
    for k in range(4):
        s += float((h >> np.uint64(16 * k)) & np.uint64(0xFFFF)) / 65535.0
    return (s - 2.0) * 1.7320508


@njit(cache=True, inline="always")
def _tri(h: np.uint64, k: int) -> float:
    # the k-th (0..2) of three unit-variance triangular variates packed in one 64-bit hash (2 x 10 bits each)
    a = float((h >> np.uint64(20 * k)) & np.uint64(0x3FF))
    b = float((h >> np.uint64(20 * k + 10)) & np.uint64(0x3FF))
    return (a + b - 1023.0) / 1023.0 * 2.4494897


@njit(cache=True, fastmath=True)
def _color_kernel(
    img: np.ndarray, vig: np.ndarray, seed: np.uint64, read: float, shot: float, gain: float, out: np.ndarray
) -> None:
    H, W = img.shape[0], img.shape[1]
    for i in range(H):
        for j in range(W):
            g = 255.0 * gain * vig[i, j]
            h = _hash(seed ^ (np.uint64(i * W + j) * np.uint64(0x9E3779B97F4A7C15)))
            for c in range(3):
                v = img[i, j, c] * g
                v += (read + shot * v) * _tri(h, c)
                if v < 0.0:
                    v = 0.0
                elif v > 255.0:
                    v = 255.0
                out[i, j, c] = np.uint8(v + 0.5)


@njit(cache=True, fastmath=True)
def _depth_kernel(
    z: np.ndarray,
    seed: np.uint64,
    fb: float,
    sd: float,
    step: float,
    zmin: float,
    zmax: float,
    jump: float,
    edge_p: float,
    shadow: int,
    speckle: float,
    out: np.ndarray,
) -> None:
    H, W = z.shape
    # stereo depth noise is correlated over neighbouring pixels: one disparity draw per 2x2 block
    Hb, Wb = (H + 1) // 2, (W + 1) // 2
    block = np.empty((Hb, Wb), np.float32)
    for bi in range(Hb):
        for bj in range(Wb):
            block[bi, bj] = sd * _gauss(
                _hash(seed ^ (np.uint64(bi * Wb + bj) * np.uint64(0xA24BAED4963EE407)))
            )
    for i in range(H):
        near_run = 0  # pixels since the last near surface to the left (projector shadow)
        near_z = 0.0
        for j in range(W):
            d = z[i, j]
            if d < zmin or d > zmax:
                out[i, j] = 0.0
                continue
            h = _hash(seed ^ (np.uint64(i * W + j) * np.uint64(0xD1B54A32D192ED03)))
            u = float(h & np.uint64(0xFFFFFF)) * (1.0 / 16777216.0)
            far = (d - 0.6 * zmax) / (0.4 * zmax)
            if u < speckle or (far > 0.0 and u < speckle + 0.3 * far):
                out[i, j] = 0.0
                continue
            lim = jump * max(1.0, d)
            edge = (
                (j + 1 < W and abs(z[i, j + 1] - d) > lim)
                or (j > 0 and abs(z[i, j - 1] - d) > lim)
                or (i + 1 < H and abs(z[i + 1, j] - d) > lim)
                or (i > 0 and abs(z[i - 1, j] - d) > lim)
            )
            if edge and float((h >> np.uint64(24)) & np.uint64(0xFFFFFF)) * (1.0 / 16777216.0) < edge_p:
                out[i, j] = 0.0
                continue
            if j > 0:
                zl = z[i, j - 1]
                if 0.0 < zl < d - 0.15:
                    near_run, near_z = 1, zl
                elif near_run > 0:
                    near_run += 1
            if 0 < near_run <= shadow and near_z < d - 0.15:
                out[i, j] = 0.0
                continue
            disp = fb / d + block[i >> 1, j >> 1]
            disp = max(step, math.floor(disp / step + 0.5) * step)
            out[i, j] = fb / disp


@njit(cache=True)
def _to_mm(depth_m: np.ndarray, out: np.ndarray) -> None:
    H, W = depth_m.shape
    for i in range(H):
        for j in range(W):
            d = depth_m[i, j]
            if not (d > 0.0):  # also NaN
                out[i, j] = 0
            elif d >= 65.535:
                out[i, j] = 65535
            else:
                out[i, j] = np.uint16(math.floor(d * 1000.0 + 0.5))


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """``(H, W)`` metres (0 / NaN = none) -> ``uint16`` millimetres, as a 16UC1 depth image stores them."""
    out = np.empty(depth_m.shape, np.uint16)
    _to_mm(np.ascontiguousarray(depth_m, np.float32), out)
    return out


def _frame_seed(seed: int, frame: int, stream: int) -> np.uint64:
    return np.uint64((seed * 1_000_003 + frame * 7919 + stream * 104_729) & 0xFFFFFFFFFFFFFFFF)


class Sensor:
    """Turns rendered float colour / z depth into what the camera would record, frame by frame."""

    def __init__(self, width: int, height: int, seed: int, params: SensorParams | None = None) -> None:
        self.params = params or SensorParams()
        self.seed = int(seed)
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        r2 = ((xx - width / 2) ** 2 + (yy - height / 2) ** 2) / ((width / 2) ** 2 + (height / 2) ** 2)
        self.vignette = (1.0 - self.params.vignette * r2).astype(np.float32)

    def color(self, img: np.ndarray, frame: int) -> np.ndarray:
        """``(H,W,3) float32`` 0..1 -> noisy ``uint8`` RGB."""
        p = self.params
        out = np.empty(img.shape, np.uint8)
        _color_kernel(
            np.ascontiguousarray(img, np.float32),
            self.vignette,
            _frame_seed(self.seed, frame, 1),
            p.read_noise,
            p.shot_noise,
            p.gain,
            out,
        )
        return out

    def jpeg(self, rgb: np.ndarray) -> bytes:
        """Fixed-settings JPEG (baseline, 4:2:0, no restart markers): deterministic bytes."""
        ok, buf = cv2.imencode(
            ".jpg",
            cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, self.params.jpeg_quality, cv2.IMWRITE_JPEG_OPTIMIZE, 0],
        )
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()

    def depth(self, z: np.ndarray, frame: int) -> np.ndarray:
        """``(H,W) float32`` true z (m, 0 = none) -> measured depth with noise and holes (0 = invalid)."""
        p = self.params
        out = np.empty(z.shape, np.float32)
        _depth_kernel(
            np.ascontiguousarray(z, np.float32),
            _frame_seed(self.seed, frame, 2),
            p.stereo_fb,
            p.disparity_sigma_px,
            p.disparity_step_px,
            p.min_range_m,
            p.max_range_m,
            p.edge_jump_m,
            p.edge_hole_p,
            p.shadow_px,
            p.speckle_p,
            out,
        )
        return out


def line_kernel(dx_px: float, dy_px: float) -> np.ndarray | None:
    """A normalised line kernel for a blur of ``(dx, dy)`` pixels (None when shorter than a pixel)."""
    length = math.hypot(dx_px, dy_px)
    if length < 1.0:
        return None
    size = int(math.ceil(length)) | 1
    k = np.zeros((size, size), np.float32)
    c = (size - 1) / 2.0
    ux, uy = dx_px / length, dy_px / length
    n = max(2, int(math.ceil(length * 2)))
    for s in np.linspace(-length / 2, length / 2, n):
        x, y = c + s * ux, c + s * uy
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        for yy, xx, w in (
            (y0, x0, (1 - fx) * (1 - fy)),
            (y0, x0 + 1, fx * (1 - fy)),
            (y0 + 1, x0, (1 - fx) * fy),
            (y0 + 1, x0 + 1, fx * fy),
        ):
            if 0 <= yy < size and 0 <= xx < size:
                k[yy, xx] += w
    return k / k.sum()


def blur_entity(color: np.ndarray, mask: np.ndarray, behind: np.ndarray, dx_px: float, dy_px: float) -> None:
    """Smear the pixels of ``mask`` along ``(dx, dy)`` over ``behind`` (what the entity covers), in place.

    out = blur(color * m) + (1 - blur(m)) * behind, evaluated only in the entity's (grown) window.
    """
    k = line_kernel(dx_px, dy_px)
    if k is None:
        return
    rows = np.flatnonzero(mask.any(axis=1))
    if len(rows) == 0:
        return
    cols = np.flatnonzero(mask[rows[0] : rows[-1] + 1].any(axis=0))
    pad = k.shape[0]
    H, W = mask.shape
    y0, y1 = max(0, rows[0] - pad), min(H, rows[-1] + pad + 1)
    x0, x1 = max(0, cols[0] - pad), min(W, cols[-1] + pad + 1)
    m = mask[y0:y1, x0:x1].astype(np.float32)
    c = color[y0:y1, x0:x1]
    b = np.where(m[..., None] > 0, behind[y0:y1, x0:x1], c)
    fm = cv2.filter2D(m, -1, k, borderType=cv2.BORDER_REPLICATE)
    fc = cv2.filter2D(c * m[..., None], -1, k, borderType=cv2.BORDER_REPLICATE)
    color[y0:y1, x0:x1] = fc + (1.0 - fm)[..., None] * b


def blur_frame(color: np.ndarray, dx_px: float, dy_px: float) -> np.ndarray:
    """Whole-image blur for camera motion (shake while trotting)."""
    k = line_kernel(dx_px, dy_px)
    if k is None:
        return color
    return cv2.filter2D(color, -1, k, borderType=cv2.BORDER_REPLICATE)
