"""Cuboid fit, the eq. 12 particle filter and the grasp candidate (pipelines/fast_tracking/grasp.py)."""

from __future__ import annotations

import numpy as np

from pipelines.fast_tracking.grasp import (
    Cuboid,
    CuboidParticleFilter,
    fit_cuboid,
    grasp_from_cuboid,
    integrate_quaternion,
    matrix_to_quat,
    quat_to_matrix,
)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _box_surface(
    centre: np.ndarray, R: np.ndarray, size: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    u = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(0, 3, n)
    sign = rng.choice([-0.5, 0.5], n)
    u[np.arange(n), face] = sign * size[face]
    return centre + u @ R.T + rng.normal(0, 0.001, (n, 3))


def test_quaternion_kinematics_of_eq12() -> None:
    q = np.array([1.0, 0, 0, 0])
    dt = 1e-3
    for _ in range(1000):  # 1 rad/s about z for 1 s
        q = integrate_quaternion(q, np.array([0.0, 0, 1.0]), dt)
    np.testing.assert_allclose(quat_to_matrix(q), _rot(np.array([0, 0, 1.0]), 1.0), atol=1e-3)
    R = _rot(np.array([1.0, 2, 3]), 0.7)
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(R)), R, atol=1e-9)


def test_fit_cuboid_recovers_a_known_box() -> None:
    rng = np.random.default_rng(0)
    R = _rot(np.array([0.3, 1.0, 0.2]), 0.6)
    centre, size = np.array([0.1, -0.05, 0.8]), np.array([0.1, 0.06, 0.2])
    c = fit_cuboid(_box_surface(centre, R, size, 4000, rng))
    assert c is not None
    np.testing.assert_allclose(c.position_m, centre, atol=0.005)
    np.testing.assert_allclose(np.sort(c.size_m), np.sort(size), atol=0.008)
    align = np.abs(c.rotation.T @ R).max(axis=0)  # each true axis has a fitted axis along it
    assert np.all(align > 0.99)
    assert c.score > 0.9


def test_particle_filter_follows_a_moving_turning_box() -> None:
    rng = np.random.default_rng(1)
    size = np.array([0.08, 0.12, 0.05])
    v, w = np.array([0.0, 0.05, -0.4]), np.array([0.0, 0.0, 0.8])
    p, R = np.array([0.0, 0.0, 1.2]), np.eye(3)
    pf = CuboidParticleFilter(seed=0)
    dt = 1 / 30
    errs = []
    for _k in range(45):
        p = p + v * dt
        R = _rot(w, float(np.linalg.norm(w)) * dt) @ R
        meas = Cuboid(
            p + rng.normal(0, 0.01, 3),
            _rot(rng.normal(size=3), 0.05) @ R,
            size + rng.normal(0, 0.004, 3),
            0.9,
        )
        pf.predict(dt)
        pf.update(meas)
        est = pf.estimate()
        assert est is not None
        errs.append(np.linalg.norm(est.position_m - p))
    assert np.mean(errs[-15:]) < 0.025  # measurements are 1 cm noisy
    est = pf.estimate()
    assert est is not None
    assert np.abs(est.rotation.T @ R).max(axis=0).min() > 0.97
    np.testing.assert_allclose(np.sort(est.size_m), np.sort(size), atol=0.015)


def test_grasp_is_on_the_lower_half_and_aligned() -> None:
    c = Cuboid(np.array([0.0, 0.0, 0.6]), np.eye(3), np.array([0.07, 0.2, 0.07]), 1.0)
    g = grasp_from_cuboid(c)
    assert g.position_m[1] > 0.0  # image y points down: lower half = larger y
    np.testing.assert_allclose(g.position_m, [0, 0.05, 0.6])
    np.testing.assert_allclose(g.rotation[:, 2], [0, 0, 1])  # approach along the camera axis
    assert abs(np.linalg.det(g.rotation) - 1) < 1e-9
    assert g.width_m == 0.07


def test_percentiles_axis1_equal_numpy_percentile() -> None:
    from pipelines.fast_tracking.grasp import _percentiles_axis1

    rng = np.random.default_rng(2)
    for n in (10, 17, 300, 2001):
        a = rng.normal(size=(12, n, 3))
        np.testing.assert_allclose(
            _percentiles_axis1(a, (2.0, 98.0)), np.percentile(a, [2, 98], axis=1), rtol=0, atol=1e-12
        )
