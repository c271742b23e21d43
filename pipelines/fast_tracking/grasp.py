"""6-DoF grasp from the object's point cloud (fast-perception paper, section 3.3).

- ``fit_cuboid``: the best-fitting box of a point cloud: principal axes, then a search over the
  rotation about the most compact axis for the smallest enclosing box of the robust (2..98 %)
  extent; its score ``s`` is the share of points within a tolerance of the box surface.
- ``CuboidParticleFilter``: particles over ``x = [p(3), q(4), d(3), v(3), w(3), s]`` (17), constant
  velocity, ``p += v dT`` and ``q += 1/2 [w]x q dT`` (eq. 12, scalar-first quaternion), measurement
  ``y = [p, q, d, s]``; the estimate is the most likely particle.
- ``grasp_from_cuboid``: the gripper frame matched to the box axes (approach along the box axis that
  points most towards the camera), its position on the object's lower half.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q_wxyz, float) / np.linalg.norm(q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quats_to_matrices(q_wxyz: np.ndarray) -> np.ndarray:
    """``(N, 4)`` scalar-first quaternions to ``(N, 3, 3)`` rotation matrices."""
    q = np.asarray(q_wxyz, float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=1,
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternion of a rotation matrix (w >= 0)."""
    m = np.asarray(R, float)
    t = np.trace(m)
    if t > 0:
        s = 2 * np.sqrt(t + 1)
        q = np.array([s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * np.sqrt(1 + m[i, i] - m[j, j] - m[k, k])
        q = np.zeros(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = s / 4
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def omega_matrix(w: np.ndarray) -> np.ndarray:
    """``[w]x`` of eq. 12 (4x4): ``q_dot = 1/2 [w]x q`` for a scalar-first quaternion."""
    wx, wy, wz = w
    return np.array([[0, -wx, -wy, -wz], [wx, 0, -wz, wy], [wy, wz, 0, -wx], [wz, -wy, wx, 0]], float)


def integrate_quaternion(q: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """eq. 12's first-order step, renormalised. Works on one ``(4,)`` or many ``(N, 4)`` quaternions."""
    q = np.asarray(q, float)
    w = np.asarray(w, float)
    if q.ndim == 1:
        out = q + 0.5 * (omega_matrix(w) @ q) * dt
        return out / np.linalg.norm(out)
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    q0, q1, q2, q3 = q.T
    dq = 0.5 * np.stack(
        [
            -wx * q1 - wy * q2 - wz * q3,
            wx * q0 - wz * q2 + wy * q3,
            wy * q0 + wz * q1 - wx * q3,
            wz * q0 - wy * q1 + wx * q2,
        ],
        axis=1,
    )
    out = q + dq * dt
    return out / np.linalg.norm(out, axis=1, keepdims=True)


@dataclass(frozen=True)
class Cuboid:
    """A box: centre ``position_m`` (3,), ``rotation`` (3x3, columns = box axes), ``size_m`` (3,), ``score``."""

    position_m: np.ndarray
    rotation: np.ndarray
    size_m: np.ndarray
    score: float

    @property
    def quat_wxyz(self) -> np.ndarray:
        return matrix_to_quat(self.rotation)


def _surface_score(local: np.ndarray, half: np.ndarray, tol: float) -> float:
    """Share of points (box frame) within ``tol`` of the box surface."""
    d_in = np.min(half[None, :] - np.abs(local), axis=1)  # >0 inside: distance to nearest face
    outside = np.linalg.norm(np.clip(np.abs(local) - half[None, :], 0, None), axis=1)
    dist = np.where(d_in >= 0, d_in, outside)
    return float(np.mean(dist <= tol))


def _percentiles_axis1(a: np.ndarray, qs: tuple[float, ...]) -> np.ndarray:
    """``np.percentile(a, qs, axis=1)`` (linear interpolation) for a 3-D array, from one partition."""
    n = a.shape[1]
    ranks = []
    for q in qs:
        pos = (n - 1) * q / 100.0
        i = int(np.floor(pos))
        ranks.append((i, min(i + 1, n - 1), pos - i))
    s = np.partition(a, sorted({r for i, j, _ in ranks for r in (i, j)}), axis=1)
    return np.stack([s[:, i] * (1 - f) + s[:, j] * f for i, j, f in ranks])


def fit_cuboid(points_m: np.ndarray, *, tol_m: float = 0.01, n_angles: int = 12) -> Cuboid | None:
    """Best-fitting cuboid of ``(N, 3)`` points (None below 10 points). See the module docstring."""
    pts = np.asarray(points_m, float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 10:
        return None
    c0 = np.median(pts, axis=0)
    X = pts - c0
    # principal axes: eigenvectors of the 3x3 scatter, largest first (cv2.eigen, not numpy's LAPACK,
    # whose threaded calls cost far more than the arithmetic on a loaded machine)
    Xc = X - X.mean(axis=0)
    _ok, _vals, vecs = cv2.eigen(Xc.T @ Xc)
    R0 = np.ascontiguousarray(vecs.T, dtype=np.float64)
    if np.dot(np.cross(R0[:, 0], R0[:, 1]), R0[:, 2]) < 0:
        R0[:, 2] *= -1
    # the third PCA axis is the least spread (the view direction for a seen face): search about it,
    # all angles at once
    angles = np.linspace(0, np.pi / 2, n_angles, endpoint=False)
    ca, sa = np.cos(angles), np.sin(angles)
    Rz = np.zeros((n_angles, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = ca, -sa, sa, ca, 1.0
    Rs = np.einsum("ij,ajk->aik", R0, Rz)
    local = np.matmul(X[None], Rs)  # (A, N, 3)
    lo_hi = _percentiles_axis1(local, (2.0, 98.0))  # (2, A, 3)
    vols = np.prod(np.maximum(lo_hi[1] - lo_hi[0], 1e-4), axis=1)
    i = int(np.argmin(vols))
    R, lo, hi = Rs[i], lo_hi[0, i], lo_hi[1, i]
    centre = c0 + R @ ((lo + hi) / 2)
    size = hi - lo
    local = (pts - centre) @ R
    score = _surface_score(local, size / 2, tol_m)
    return Cuboid(centre, R, size, score)


class CuboidParticleFilter:
    """Particle filter over the cuboid ``[p, q, d, v, w, s]`` (17-dim) with eq. 12 kinematics."""

    def __init__(
        self,
        *,
        n_particles: int = 150,
        pos_std_m: float = 0.01,
        vel_std_m_s: float = 0.3,
        ang_vel_std: float = 0.5,
        size_std_m: float = 0.003,
        meas_pos_std_m: float = 0.015,
        meas_rot_std: float = 0.2,
        meas_size_std_m: float = 0.01,
        seed: int = 0,
    ) -> None:
        self.n = n_particles
        self.pos_std_m = pos_std_m
        self.vel_std_m_s = vel_std_m_s
        self.ang_vel_std = ang_vel_std
        self.size_std_m = size_std_m
        self.meas_pos_std_m = meas_pos_std_m
        self.meas_rot_std = meas_rot_std
        self.meas_size_std_m = meas_size_std_m
        self.rng = np.random.default_rng(seed)
        self.x: np.ndarray | None = None  # (N, 17)
        self.w = np.full(n_particles, 1.0 / n_particles)

    def reset(self, c: Cuboid) -> None:
        x = np.zeros((self.n, 17))
        x[:, 0:3] = c.position_m + self.rng.normal(0, self.pos_std_m, (self.n, 3))
        x[:, 3:7] = c.quat_wxyz
        x[:, 7:10] = c.size_m + self.rng.normal(0, self.size_std_m, (self.n, 3))
        x[:, 10:13] = self.rng.normal(0, self.vel_std_m_s, (self.n, 3))
        x[:, 13:16] = self.rng.normal(0, self.ang_vel_std, (self.n, 3))
        x[:, 16] = c.score
        self.x = x
        self.w = np.full(self.n, 1.0 / self.n)

    def predict(self, dt: float) -> None:
        """Constant velocity: ``p += v dT``, ``q += 1/2 [w]x q dT`` (eq. 12), plus process noise."""
        if self.x is None:
            return
        x = self.x
        x[:, 10:13] += self.rng.normal(0, self.vel_std_m_s * np.sqrt(dt), (self.n, 3))
        x[:, 13:16] += self.rng.normal(0, self.ang_vel_std * np.sqrt(dt), (self.n, 3))
        x[:, 0:3] += x[:, 10:13] * dt + self.rng.normal(0, self.pos_std_m * np.sqrt(dt), (self.n, 3))
        x[:, 3:7] = integrate_quaternion(x[:, 3:7], x[:, 13:16], dt)
        x[:, 7:10] = np.maximum(
            x[:, 7:10] + self.rng.normal(0, self.size_std_m * np.sqrt(dt), (self.n, 3)), 0.005
        )

    def update(self, c: Cuboid) -> None:
        """Weight by the likelihood of the measured cuboid ``y = [p, q, d, s]``, then resample."""
        if self.x is None:
            self.reset(c)
            return
        x = self.x
        dp = np.linalg.norm(x[:, 0:3] - c.position_m, axis=1)
        # a box is symmetric under 180-degree turns about its axes: compare the axis lines
        Rs = quats_to_matrices(x[:, 3:7])  # (N, 3, 3)
        M = np.abs(np.einsum("nji,jk->nik", Rs, c.rotation))  # |R_i^T R|
        ang = np.arccos(np.clip(M.max(axis=1).mean(axis=1), -1, 1))
        dd = np.linalg.norm(np.sort(x[:, 7:10], axis=1) - np.sort(c.size_m), axis=1)
        logw = (
            -0.5 * (dp / self.meas_pos_std_m) ** 2
            - 0.5 * (ang / self.meas_rot_std) ** 2
            - 0.5 * (dd / self.meas_size_std_m) ** 2
        )
        w = self.w * np.exp(logw - logw.max())
        w /= w.sum()
        x[:, 16] = 0.8 * x[:, 16] + 0.2 * c.score
        self.w = w
        if 1.0 / np.sum(w * w) < self.n / 2:  # systematic resampling when the weights degenerate
            u = (self.rng.random() + np.arange(self.n)) / self.n
            idx = np.minimum(np.searchsorted(np.cumsum(w), u), self.n - 1)
            self.x = x[idx].copy()
            self.w = np.full(self.n, 1.0 / self.n)

    def estimate(self) -> Cuboid | None:
        """The most likely particle (the paper's "most likely predicted box")."""
        if self.x is None:
            return None
        b = self.x[int(np.argmax(self.w))]
        return Cuboid(b[0:3].copy(), quat_to_matrix(b[3:7]), b[7:10].copy(), float(b[16]))


@dataclass(frozen=True)
class Grasp:
    """A grasp candidate in the camera frame: gripper ``rotation`` (columns: closing x, y, approach z)."""

    position_m: np.ndarray
    rotation: np.ndarray
    width_m: float


def grasp_from_cuboid(c: Cuboid, *, up_cam: np.ndarray | None = None) -> Grasp:
    """Gripper axes matched to the box: approach along the box axis facing the camera, fingers closing
    across the narrower remaining side, position on the lower half of the object (a quarter of its
    height below the centre) so neither the gripper hides the object nor it grasps the fingers."""
    up = np.array([0.0, -1.0, 0.0]) if up_cam is None else np.asarray(up_cam, float)  # camera y points down
    R, d = c.rotation, c.size_m
    view = c.position_m / max(np.linalg.norm(c.position_m), 1e-9)
    i_app = int(np.argmax(np.abs(R.T @ view)))
    approach = R[:, i_app] * np.sign(R[:, i_app] @ view)  # from the camera into the object
    others = [i for i in range(3) if i != i_app]
    i_up = max(others, key=lambda i: abs(R[:, i] @ up))
    i_close = [i for i in others if i != i_up][0]
    close = R[:, i_close]
    y = np.cross(approach, close)
    rot = np.stack([close, y, approach], axis=1)
    vertical = R[:, i_up] * np.sign(R[:, i_up] @ up)
    pos = c.position_m - vertical * d[i_up] / 4
    return Grasp(pos, rot, float(d[i_close]))
