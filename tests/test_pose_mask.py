"""Object-mask refinement (III-B) on a scene built in code: a person segment and two objects."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipelines.common.segmenters import SegmentSet
from pipelines.occlusion_pose.mask_refinement import (
    finalize_mask,
    limbs_mask,
    lower_chest_point,
    person_colors,
    polygon_mask,
    rgb_to_lab,
    select_object_segment,
    upper_body_polygon,
)

H, W = 240, 320
PTS = {
    "left_shoulder": np.array([200.0, 60.0]),
    "right_shoulder": np.array([120.0, 60.0]),
    "left_elbow": np.array([215.0, 120.0]),
    "right_elbow": np.array([105.0, 120.0]),
    "left_wrist": np.array([185.0, 150.0]),
    "right_wrist": np.array([135.0, 150.0]),
    "left_hip": np.array([190.0, 200.0]),
    "right_hip": np.array([130.0, 200.0]),
}


def _box(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


def _scene() -> tuple[SegmentSet, np.ndarray, np.ndarray, np.ndarray]:
    poly = upper_body_polygon(PTS)
    torso = polygon_mask(poly, (H, W))
    person = torso.copy()  # the person's shirt: fills the torso polygon
    held = _box(140, 115, 180, 165)  # the held box in front of the lower chest
    far = _box(20, 20, 60, 60)  # a second object on a shelf, far from the chest
    segs = SegmentSet(np.stack([person, far, held]), 1.0, (H, W))
    return segs, torso, poly, held


def test_polygon_mask_and_chest_point() -> None:
    _, torso, poly, _ = _scene()
    assert 4 <= len(poly) <= 6
    assert torso[130, 160] and not torso[10, 10]
    # hull of the 6 points: area of the hexagon (shoelace) within a pixel border
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
    assert abs(torso.sum() - area) / area < 0.05
    np.testing.assert_allclose(lower_chest_point(PTS, "left"), [152.5, 90.0])


def test_selection_discards_person_and_picks_nearest_object() -> None:
    segs, torso, _, held = _scene()
    chest = lower_chest_point(PTS)
    sel = select_object_segment(segs, chest_xy=chest, torso_mask=torso, limb_mask=limbs_mask(PTS, (H, W)))
    assert sel.discarded_person == (0,)
    assert sel.index == 2
    assert sel.distance_px == np.float64(115 - 90)  # chest y = 90, the box starts at row 115


def test_selection_uses_person_mask_share() -> None:
    segs, torso, _, held = _scene()
    chest = lower_chest_point(PTS)
    person_mask = held.copy()  # a person mask covering the held segment (e.g. the hands) drops it
    sel = select_object_segment(segs, chest_xy=chest, torso_mask=torso, person_mask=person_mask)
    assert sel.index == 1 and set(sel.discarded_person) == {0, 2}


def test_selection_at_working_scale() -> None:
    segs, torso, _, _ = _scene()
    half = SegmentSet(segs.masks[:, ::2, ::2], 0.5, (H, W))
    chest = lower_chest_point(PTS)
    sel = select_object_segment(half, chest_xy=chest, torso_mask=torso[::2, ::2])
    assert sel.index == 2
    assert abs(sel.distance_px - 25.0) <= 2.0


def test_over_segmented_person_dropped_by_colour() -> None:
    """A weights-free segmenter splits the shirt; pieces with the shirt's or the skin's colour go."""
    rgb = np.full((H, W, 3), 220, np.uint8)
    torso = polygon_mask(upper_body_polygon(PTS), (H, W))
    rgb[torso] = (30, 40, 120)  # blue shirt
    pts = dict(PTS, nose=np.array([160.0, 30.0]))
    rgb[20:40, 150:170] = (200, 150, 120)  # face
    hand = _box(150, 140, 170, 160)
    rgb[hand] = (205, 152, 118)  # a hand (skin) right at the chest point's height
    held = _box(140, 100, 180, 135)
    rgb[held] = (200, 30, 30)  # red box held in front of the chest
    shirt_a, shirt_b = torso & _box(0, 0, W, 100), torso & _box(0, 165, W, H)  # shirt in two pieces
    segs = SegmentSet(np.stack([shirt_a, hand, held, shirt_b]), 1.0, (H, W))
    lab = rgb_to_lab(rgb)
    colors = person_colors(lab, pts)
    assert colors.shape == (2, 3)
    chest = np.array([160.0, 150.0])  # inside the hand: without colours the hand would win
    kw: dict[str, Any] = dict(chest_xy=chest, torso_mask=torso, limb_mask=limbs_mask(pts, (H, W)))
    plain = select_object_segment(segs, **kw)
    assert plain.index == 1  # nothing tells the hand from an object
    sel = select_object_segment(segs, **kw, image_lab=lab, person_lab=colors)
    assert set(sel.discarded_person) == {0, 1, 3}
    assert sel.index == 2


def test_no_candidate_left() -> None:
    segs, torso, _, _ = _scene()
    only_person = SegmentSet(segs.masks[:1], 1.0, (H, W))
    sel = select_object_segment(only_person, chest_xy=np.array([160.0, 100.0]), torso_mask=torso)
    assert sel.index is None and sel.discarded_person == (0,)


def test_finalize_mask_border_crop_resize() -> None:
    m = _box(100, 50, 140, 70)  # 40 x 20
    f = finalize_mask(m, border_px=5, size=32)
    assert f is not None
    np.testing.assert_allclose(
        f.box_xywh, [95, 45, 50, 30]
    )  # dilated by 5 on each side (ellipse corners cut)
    assert f.crop.shape == (32, 32) and f.crop.dtype == np.float32
    assert f.crop[16, 16] == 1.0 and 0.8 < f.crop.mean() < 1.0
    assert finalize_mask(np.zeros((10, 10), bool)) is None
