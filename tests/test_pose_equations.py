"""Eqs. (1)-(13) of the occlusion paper against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.occlusion_pose.arm_correction import arm_angles, correct_arm, joint_angle
from pipelines.occlusion_pose.descriptors import (
    dft,
    fourier_descriptor,
    mask_contour,
    pose_vector,
    resample_contour,
)
from pipelines.occlusion_pose.mask_refinement import lower_chest_point


def test_correct_arm_distances_and_no_correction_within_tolerance() -> None:
    # shoulder (0,0), elbow (3,4) -> d_es = 5; wrist (3,10) -> d_ew = 6; |5-6| = 1
    r = correct_arm(np.array([0.0, 0.0]), np.array([3.0, 4.0]), np.array([3.0, 10.0]), tolerance=1.5)
    assert r.d_elbow_shoulder == pytest.approx(5.0)
    assert r.d_elbow_wrist == pytest.approx(6.0)
    assert not r.applied
    np.testing.assert_allclose(r.elbow_xy, [3.0, 4.0])


def test_correct_arm_fires_just_above_tolerance_not_at_it() -> None:
    s, e, w = np.array([0.0, 0.0]), np.array([3.0, 4.0]), np.array([3.0, 10.0])  # difference exactly 1
    assert not correct_arm(s, e, w, tolerance=1.0).applied  # eq. (3) is strict
    assert not correct_arm(s, e, w, tolerance=1.0 + 1e-9).applied
    r = correct_arm(s, e, w, tolerance=1.0 - 1e-9)
    assert r.applied
    np.testing.assert_allclose(r.elbow_xy, [1.5, 5.0])  # eq. (4): midpoint of shoulder and wrist


def test_correct_arm_misdetected_elbow_on_wrist() -> None:
    # elbow detected on the wrist: d_es = 20, d_ew = 0 -> moved to midpoint (10, 0)
    r = correct_arm(np.array([0.0, 0.0]), np.array([20.0, 0.0]), np.array([20.0, 0.0]), tolerance=5.0)
    assert r.applied
    np.testing.assert_allclose(r.elbow_xy, [10.0, 0.0])


@pytest.mark.parametrize(
    ("a", "c", "expected"),
    [
        ((1.0, 0.0), (1.0, 0.0), 0.0),
        ((1.0, 0.0), (0.0, 2.0), 90.0),
        ((1.0, 0.0), (-3.0, 0.0), 180.0),
        ((1.0, 0.0), (1.0, 1.0), 45.0),
        ((1.0, 0.0), (-1.0, np.sqrt(3.0)), 120.0),
    ],
)
def test_joint_angle_hand_values(a: tuple[float, float], c: tuple[float, float], expected: float) -> None:
    # the eps of eqs. (7)-(8) keeps 0 and 180 a hair inside (arccos of 1 - 2 eps / |v|)
    assert joint_angle(np.array(a), np.zeros(2), np.array(c)) == pytest.approx(expected, abs=1e-2)


def test_joint_angle_degenerate_zero_length_is_finite() -> None:
    # BA = 0: the numerator is 0 and the norms are eps, cos = 0 -> 90 degrees, no NaN
    assert joint_angle(np.zeros(2), np.zeros(2), np.array([1.0, 0.0])) == pytest.approx(90.0)
    assert joint_angle(np.zeros(2), np.zeros(2), np.zeros(2)) == pytest.approx(90.0)


def test_joint_angle_clip_keeps_collinear_in_range() -> None:
    # floating-point rounding can push the cosine past 1; the clip of eq. (9) keeps arccos defined
    ang = joint_angle(np.array([1e8, 1e8 + 1]), np.zeros(2), np.array([3e8, 3e8 + 3]))
    assert 0.0 <= ang < 1e-2


def test_arm_angles_t_pose_and_relaxed() -> None:
    pts = {
        "left_shoulder": np.array([120.0, 100.0]),
        "right_shoulder": np.array([80.0, 100.0]),
        "left_elbow": np.array([160.0, 100.0]),  # straight out sideways
        "left_wrist": np.array([200.0, 100.0]),
        "right_elbow": np.array([80.0, 140.0]),  # hanging down, forearm forward
        "right_wrist": np.array([40.0, 140.0]),
    }
    a = arm_angles(pts)
    assert a["left_elbow"] == pytest.approx(180.0, abs=1e-2)
    assert a["left_shoulder"] == pytest.approx(180.0, abs=1e-2)  # neck (100,100) - shoulder - elbow collinear
    assert a["right_elbow"] == pytest.approx(90.0, abs=1e-3)
    assert a["right_shoulder"] == pytest.approx(90.0, abs=1e-3)


def test_lower_chest_point_eq11() -> None:
    pts = {
        "left_shoulder": np.array([120.0, 100.0]),
        "right_shoulder": np.array([80.0, 100.0]),
        "left_elbow": np.array([130.0, 160.0]),
        "right_elbow": np.array([70.0, 150.0]),
    }
    np.testing.assert_allclose(lower_chest_point(pts, "left"), [95.0, 125.0])
    np.testing.assert_allclose(lower_chest_point(pts, "right"), [105.0, 130.0])
    np.testing.assert_allclose(lower_chest_point(pts, "mean"), [100.0, 127.5])


def test_dft_is_eq12() -> None:
    rng = np.random.default_rng(0)
    s = rng.normal(size=16) + 1j * rng.normal(size=16)
    np.testing.assert_allclose(dft(s), np.fft.fft(s), atol=1e-9)
    # F(1) of a unit circle sampled at N points is N (all energy at k = 1)
    n = 32
    circle = np.exp(2j * np.pi * np.arange(n) / n)
    f = dft(circle)
    assert abs(f[1]) == pytest.approx(n)
    assert np.abs(np.delete(f, 1)).max() < 1e-9


def _rect_mask(x: int, y: int, w: int, h: int, shape: tuple[int, int] = (200, 300)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[y : y + h, x : x + w] = True
    return m


def _ellipse_mask(
    cx: float, cy: float, a: float, b: float, shape: tuple[int, int] = (400, 400)
) -> np.ndarray:
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    return ((xx - cx) / a) ** 2 + ((yy - cy) / b) ** 2 <= 1.0


def test_fourier_descriptor_translation_and_scale_invariant() -> None:
    base = fourier_descriptor(mask_contour(_ellipse_mask(100, 120, 40, 20)), n_points=64, n_coefficients=8)
    moved = fourier_descriptor(mask_contour(_ellipse_mask(260, 300, 40, 20)), n_points=64, n_coefficients=8)
    scaled = fourier_descriptor(mask_contour(_ellipse_mask(200, 200, 120, 60)), n_points=64, n_coefficients=8)
    other = fourier_descriptor(mask_contour(_ellipse_mask(200, 200, 30, 30)), n_points=64, n_coefficients=8)
    assert base.shape == (32,) and base.dtype == np.float32
    assert np.linalg.norm(base) == pytest.approx(1.0, abs=1e-5)
    assert np.abs(base - moved).max() < 1e-6  # pure translation: same contour shifted
    assert np.abs(base - scaled).max() < 0.05  # x3 scale: equal up to pixel quantisation
    assert np.abs(base - other).max() > 0.1  # a circle is a different shape


def test_fourier_descriptor_empty_and_fixed_length() -> None:
    assert np.all(fourier_descriptor(None) == 0)
    assert fourier_descriptor(None, n_coefficients=4).shape == (16,)
    a = fourier_descriptor(mask_contour(_rect_mask(10, 10, 30, 80)))
    b = fourier_descriptor(mask_contour(_rect_mask(10, 10, 5, 6)))
    assert a.shape == b.shape == (32,)


def test_resample_contour_equal_spacing() -> None:
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    r = resample_contour(square, 8)
    np.testing.assert_allclose(r[:3], [[0, 0], [5, 0], [10, 0]])
    assert r.shape == (8, 2)


def test_pose_vector_eq13() -> None:
    pts = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])  # centroid (2, 1.5)
    np.testing.assert_allclose(pose_vector(pts), [2.5, 2.5, 2.5, 2.5])
    pts2 = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 0.0]])  # centroid (2, 0)
    np.testing.assert_allclose(pose_vector(pts2), [2.0, 4.0, 2.0])
