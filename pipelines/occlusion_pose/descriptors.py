"""Branch 3 of the occlusion paper (section III-C): the object's intrinsic attributes.

``fourier_descriptor`` is eq. (12) over the mask contour written as complex numbers ``S(n) = x + j y``,
resampled to a fixed number of points so every mask gives the same length. The DC term (the contour's
centroid) is dropped, which makes it translation invariant; the kept low-frequency coefficients are split
into real and imaginary parts (real-valued, "for model compatibility") and divided by their L2 norm (the
normalisation of III-C.3), which makes it scale invariant. ``pose_vector`` is eq. (13).
"""

from __future__ import annotations

import cv2
import numpy as np

#: The arm keypoints whose distances from their centroid form the pose vector (eq. 13).
POSE_VECTOR_KEYPOINTS: tuple[str, ...] = (
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)


def mask_contour(mask: np.ndarray) -> np.ndarray | None:
    """The largest outer contour of a binary mask as ``(N, 2)`` float pixels (x, y), or ``None`` if empty."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea)
    return c.reshape(-1, 2).astype(np.float64)


def resample_contour(contour_xy: np.ndarray, n_points: int) -> np.ndarray:
    """Resample a closed ``(N, 2)`` contour to ``n_points`` points equally spaced by arc length."""
    c = np.asarray(contour_xy, dtype=np.float64)
    closed = np.vstack([c, c[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(c[:1], n_points, axis=0)
    t = np.linspace(0.0, s[-1], n_points, endpoint=False)
    return np.stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])], axis=1)


def dft(signal: np.ndarray) -> np.ndarray:
    """Eq. (12) literally: ``F(k) = sum_n S(n) exp(-j 2 pi k n / N)`` for k = 0..N-1 (equals ``np.fft.fft``)."""
    s = np.asarray(signal, dtype=np.complex128)
    n = s.shape[0]
    k = np.arange(n)
    return (s[None, :] * np.exp(-2j * np.pi * np.outer(k, k) / n)).sum(axis=1)


def fourier_descriptor(
    contour_xy: np.ndarray | None, *, n_points: int = 64, n_coefficients: int = 8
) -> np.ndarray:
    """Real-valued, normalised Fourier descriptor of a contour: ``(4 * n_coefficients,)`` float32.

    Keeps frequencies ``1..K`` and ``-1..-K`` (K = ``n_coefficients``) of eq. (12) over the contour
    resampled to ``n_points``; returns ``[Re F(1..K), Re F(-1..-K), Im F(1..K), Im F(-1..-K)] / ||.||``.
    An empty or degenerate contour gives zeros.
    """
    if 2 * n_coefficients >= n_points:
        raise ValueError(f"n_coefficients={n_coefficients} needs n_points > {2 * n_coefficients}")
    size = 4 * n_coefficients
    if contour_xy is None or len(contour_xy) < 3:
        return np.zeros(size, dtype=np.float32)
    pts = resample_contour(contour_xy, n_points)
    f = np.fft.fft(pts[:, 0] + 1j * pts[:, 1])  # eq. (12), O(N log N)
    kept = np.concatenate([f[1 : n_coefficients + 1], f[n_points - n_coefficients :][::-1]])
    vec = np.concatenate([kept.real, kept.imag])
    norm = float(np.linalg.norm(vec))
    if norm < 1e-9:
        return np.zeros(size, dtype=np.float32)
    return (vec / norm).astype(np.float32)


def pose_vector(points_xy: np.ndarray) -> np.ndarray:
    """Eq. (13): distances ``d_i`` of the ``(K, 2)`` keypoints from their centroid Q, ``(K,)`` float32."""
    k = np.asarray(points_xy, dtype=np.float64)
    q = k.mean(axis=0)
    return np.sqrt((k[:, 0] - q[0]) ** 2 + (k[:, 1] - q[1]) ** 2).astype(np.float32)


def combined_descriptor(fd: np.ndarray, pose_vec: np.ndarray) -> np.ndarray:
    """III-C.3: the normalised Fourier descriptor concatenated with the pose vector."""
    return np.concatenate([np.asarray(fd, np.float32), np.asarray(pose_vec, np.float32)])
