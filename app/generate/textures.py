"""Small procedural textures (multiplicative, ``(h, w, 3) float32`` around 1.0), made from a seeded rng."""

from __future__ import annotations

import cv2
import numpy as np


def _smooth_noise(rng: np.random.Generator, h: int, w: int, cell: int) -> np.ndarray:
    small = rng.standard_normal((max(2, h // cell), max(2, w // cell))).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def _rgb(gray: np.ndarray, tint: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    return np.clip(gray[..., None] * np.asarray(tint, np.float32), 0.0, 2.0).astype(np.float32)


def plain(rng: np.random.Generator, amount: float = 0.05, size: int = 64) -> np.ndarray:
    return _rgb(1.0 + amount * _smooth_noise(rng, size, size, 4))


def cardboard(rng: np.random.Generator, size: int = 128) -> np.ndarray:
    """Fibrous cardboard with a lighter tape band through the middle."""
    g = (
        1.0
        + 0.05 * _smooth_noise(rng, size, size, 3)
        + 0.03 * rng.standard_normal((size, size)).astype(np.float32)
    )
    tex = _rgb(g)
    band = slice(size // 2 - size // 10, size // 2 + size // 10)
    tex[:, band] *= np.array([1.25, 1.2, 1.1], np.float32)
    return tex


def wicker(rng: np.random.Generator, size: int = 128, period: int = 16) -> np.ndarray:
    """A basket weave: alternating raised strands."""
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    phase = ((x // period + y // period) % 2).astype(np.float32)
    strand = np.where(phase > 0, np.sin(np.pi * (x % period) / period), np.sin(np.pi * (y % period) / period))
    g = 0.6 + 0.5 * strand + 0.05 * _smooth_noise(rng, size, size, 8)
    return _rgb(g)


def fabric(rng: np.random.Generator, size: int = 128, stripes: bool = True) -> np.ndarray:
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    g = 1.0 + 0.04 * rng.standard_normal((size, size)).astype(np.float32)
    if stripes:
        g *= 0.85 + 0.15 * (np.sin(2 * np.pi * x / 32.0) > 0)
    return _rgb(g)


def wood(rng: np.random.Generator, size: int = 128, rings: float = 9.0) -> np.ndarray:
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    warp = 0.15 * _smooth_noise(rng, size, size, 16)
    g = 0.85 + 0.15 * np.sin(2 * np.pi * (rings * y + warp * 3.0))
    return _rgb(g, (1.0, 0.97, 0.92))


def holes(base: np.ndarray, n: int = 3, radius_frac: float = 0.12) -> np.ndarray:
    """Dark round holes (the wooden block of the tracking paper has holes in its structure)."""
    tex = base.copy()
    s = tex.shape[0]
    for i in range(n):
        cx = int(s * (i + 0.5) / n)
        cv2.circle(tex, (cx, s // 2), int(s * radius_frac), (0.25, 0.22, 0.2), -1, lineType=cv2.LINE_AA)
    return tex


def label(rng: np.random.Generator, color: np.ndarray, size: int = 128) -> np.ndarray:
    """A bottle label: a coloured band with text-like dark marks (relative to a white base colour)."""
    tex = np.ones((size, size, 3), np.float32)
    lo, hi = int(size * 0.3), int(size * 0.7)
    tex[lo:hi] = np.asarray(color, np.float32)
    for _ in range(6):
        x0 = int(rng.integers(0, size - 20))
        y0 = int(rng.integers(lo + 4, hi - 8))
        tex[y0 : y0 + 4, x0 : x0 + int(rng.integers(8, 20))] *= 0.3
    return tex


def floor_planks(rng: np.random.Generator, size: int = 256, planks: int = 4) -> np.ndarray:
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    pw = size // planks
    idx = (y // pw).astype(int)
    shade = 0.9 + 0.2 * rng.random(planks + 1).astype(np.float32)
    g = shade[idx] * (
        0.93 + 0.07 * np.sin(2 * np.pi * (x / size * 3 + 0.3 * _smooth_noise(rng, size, size, 32)))
    )
    g[(y % pw) < 2] *= 0.6
    return _rgb(g, (1.0, 0.95, 0.88))


def wall(rng: np.random.Generator, size: int = 128) -> np.ndarray:
    return _rgb(
        1.0
        + 0.025 * _smooth_noise(rng, size, size, 8)
        + 0.015 * rng.standard_normal((size, size)).astype(np.float32)
    )
