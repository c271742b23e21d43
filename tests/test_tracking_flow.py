"""Lucas-Kanade box tracker (pipelines/fast_tracking/flow.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipelines.fast_tracking.flow import (
    MIN_GOOD_FLOOR,
    MOTIONS,
    FlowTracker,
    anms,
    box_motion,
    interior_fraction,
    needed_features,
    select_features,
    similarity_motion,
)


def _texture(h: int = 240, w: int = 320, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.resize(
        (rng.random((h // 4, w // 4)) * 255).astype(np.uint8), (w, h), interpolation=cv2.INTER_CUBIC
    )
    return cv2.GaussianBlur(img, (0, 0), 1.0)


def _shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    M = np.array([[1, 0, dx], [0, 1, dy]], np.float64)
    return cv2.warpAffine(
        img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT
    )


@pytest.mark.parametrize("window", [{}, {"window": 9, "levels": 2}, {"window": 21}])
def test_flow_recovers_a_known_translation(window: dict) -> None:
    img = _texture()
    box = np.array([100.0, 80.0, 60.0, 50.0])
    ft = FlowTracker(**window)
    ft.reset(img, box)
    total = np.zeros(2)
    cur = img
    for dx, dy in [(3.3, -2.1), (-1.7, 4.6), (5.2, 0.4)]:
        cur = _shift(cur, dx, dy)
        total += (dx, dy)
        r = ft.step(cur, box)
        assert r.box_xywh is not None, r.reason
        assert r.n_good >= 8
    assert r.box_xywh is not None
    np.testing.assert_allclose(r.box_xywh[:2] - box[:2], total, atol=0.5)
    np.testing.assert_allclose(r.box_xywh[2:], box[2:], atol=0.5)


def test_flow_withholds_on_a_textureless_image_and_reseeds_on_the_filter_box() -> None:
    img = _texture()
    ft = FlowTracker()
    ft.reset(img, np.array([100.0, 80.0, 60.0, 50.0]))
    flat = np.full_like(img, 128)
    r = ft.step(flat, np.array([10.0, 10.0, 30.0, 30.0]))
    assert r.box_xywh is None and r.reason
    assert ft.box_xywh is not None and ft.box_xywh[0] == 10.0


def _dots(centres: list[tuple[int, int]], h: int = 120, w: int = 160) -> np.ndarray:
    img = np.full((h, w), 60, np.uint8)
    for x, y in centres:
        cv2.circle(img, (x, y), 2, (220,), -1)
    return cv2.GaussianBlur(img, (0, 0), 0.8)


def test_needed_features_is_min_good_or_half_of_a_small_box_s_features() -> None:
    assert needed_features(40, 8) == 8  # a failed track: most of 40 features lost
    assert needed_features(12, 8) == 6
    assert needed_features(5, 8) == MIN_GOOD_FLOOR == 4
    assert needed_features(3, 8) == 4
    assert needed_features(40, 4) == 4


def test_a_small_box_with_few_corners_is_measured() -> None:
    """A far object's box holds only a few corners: five dots in 30 x 24 px (a fixed 8 gave nothing)."""
    box = np.array([60.0, 40.0, 30.0, 24.0])
    centres = [(66, 45), (84, 46), (75, 52), (65, 59), (85, 60)]
    ft = FlowTracker()
    ft.reset(_dots(centres), box)
    r = ft.step(_dots([(x + 2, y + 1) for x, y in centres]), box)
    assert r.box_xywh is not None and r.n_good == 5, r.reason
    np.testing.assert_allclose(r.box_xywh[:2] - box[:2], [2.0, 1.0], atol=0.5)
    # the same box, all five lost (a blank frame): nothing
    ft = FlowTracker()
    ft.reset(_dots(centres), box)
    blank = ft.step(np.full((120, 160), 60, np.uint8), box)
    assert blank.box_xywh is None and blank.reason == "0 good features"


def test_anms_spreads_points() -> None:
    # a dense strong cluster and weaker points far away: ANMS keeps one of the cluster and the far ones
    pts = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [50, 50], [90, 10]], float)
    resp = np.array([10, 9.5, 9.4, 9.3, 1.0, 2.0])
    keep = set(anms(pts, resp, 3, robustness=1.0).tolist())
    assert keep == {0, 4, 5}


def test_select_features_stay_in_the_box() -> None:
    img = _texture()
    box = np.array([50.0, 40.0, 80.0, 60.0])
    pts = select_features(img, box, 30)
    assert 10 <= len(pts) <= 30
    assert np.all((pts[:, 0] >= 50) & (pts[:, 0] <= 130) & (pts[:, 1] >= 40) & (pts[:, 1] <= 100))


def _two_motions(n_obj: int = 30, n_left: int = 12, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Features of an object lifted 4 px (and moved 2 px left) and, on the box's lower edge, features
    of the table left behind: the CORSMAL cup as it leaves the table."""
    rng = np.random.default_rng(seed)
    obj = np.column_stack([rng.uniform(100, 160, n_obj), rng.uniform(80, 150, n_obj)])
    table = np.column_stack([rng.uniform(100, 160, n_left), rng.uniform(152, 160, n_left)])
    old = np.vstack([obj, table]).astype(np.float32)
    new = np.vstack([obj + (-2.0, -4.0), table]).astype(np.float32)
    return old, new


def test_the_similarity_moves_the_box_with_the_object_where_the_homography_stretches_it() -> None:
    old, new = _two_motions()
    box = np.array([100.0, 80.0, 60.0, 80.0])
    sim, inl = similarity_motion(old, new, box)
    assert sim is not None
    np.testing.assert_allclose(sim, box + (-2.0, -4.0, 0.0, 0.0), atol=0.3)
    assert inl[:30].all() and not inl[30:].any()  # the table's features are the outliers
    hom, _ = box_motion(old, new, box)
    assert hom is not None and hom[3] > box[3] + 1.5  # the homography takes both groups: taller


def test_median_flow_motion_and_motion_names() -> None:
    rng = np.random.default_rng(1)
    old = rng.uniform(0, 100, (40, 2)).astype(np.float32)
    c = np.array([50.0, 50.0])
    new = ((old - c) * 1.1 + c + (3.0, -1.0)).astype(np.float32)  # scaled 10 % about the centre, moved
    box = np.array([20.0, 30.0, 60.0, 40.0])
    mb, inl = MOTIONS["median"](old, new, box)
    assert mb is not None
    np.testing.assert_allclose(mb[2:], box[2:] * 1.1, rtol=1e-3)
    assert set(MOTIONS) == {"similarity", "homography", "median"}
    with pytest.raises(ValueError, match="unknown flow motion model 'affine'"):
        FlowTracker(motion="affine")


def test_interior_fraction_tells_a_textured_object_from_a_plain_one() -> None:
    pts = np.array([[50.0, 50.0], [40.0, 40.0], [21.0, 50.0], [50.0, 79.0]])  # 2 inside the inner half
    assert interior_fraction(pts, np.array([20.0, 20.0, 60.0, 60.0])) == 0.5
    assert interior_fraction(np.zeros((0, 2)), np.array([0.0, 0, 10, 10])) == 0.0
    # a textured square and a plain one (one grey, as a textureless cup) on a textured background,
    # both moved: the plain square's features are on its outline and the background around it
    bg = _texture(seed=1) // 2
    box = np.array([114.0, 74.0, 92.0, 92.0])  # the square and a 6 px margin
    fractions, moved = {}, {}
    for name, patch in (("textured", _texture(80, 80, seed=2)), ("plain", np.full((80, 80), 230, np.uint8))):
        frames = []
        for dx in (0, 2, 4, 6):
            img = bg.copy()
            img[80:160, 120 + dx : 200 + dx] = patch
            frames.append(img)
        ft = FlowTracker()
        ft.reset(frames[0], box)
        results = [ft.step(f, box + (dx, 0, 0, 0)) for f, dx in zip(frames[1:], (2, 4, 6), strict=True)]
        assert all(r.box_xywh is not None for r in results)
        fractions[name] = np.mean([r.interior for r in results])
        moved[name] = float(results[-1].box_xywh[0] - box[0])  # type: ignore[index]
    assert fractions["plain"] < 0.05 < 0.2 < fractions["textured"], fractions
    # and the plain square's box lags behind it (its features half on the still background)
    assert abs(moved["textured"] - 6.0) < 0.5 and moved["plain"] < 4.5, moved
