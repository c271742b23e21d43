"""The box geometry module: conversions, IoU in both layouts, and the image-bound helpers, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.common.boxes import (
    centre,
    clip_to_image,
    crop,
    cxcywh_to_xywh,
    cxcywh_to_xyxy,
    iou,
    iou_pair,
    iou_xyxy,
    keep_on_image,
    pixel_rect,
    union_box,
    xywh_to_cxcywh,
    xywh_to_xyxy,
    xyxy_to_xywh,
)


def test_conversions_by_hand_and_round_trip() -> None:
    b = np.array([10.0, 20.0, 30.0, 40.0])
    np.testing.assert_array_equal(xywh_to_cxcywh(b), [25, 40, 30, 40])
    np.testing.assert_array_equal(xywh_to_xyxy(b), [10, 20, 40, 60])
    np.testing.assert_array_equal(cxcywh_to_xyxy([25, 40, 30, 40]), [10, 20, 40, 60])
    np.testing.assert_array_equal(centre(b), [25, 40])
    rng = np.random.default_rng(3)
    many = rng.uniform(1, 200, (50, 4))
    np.testing.assert_allclose(cxcywh_to_xywh(xywh_to_cxcywh(many)), many, rtol=0, atol=1e-12)
    np.testing.assert_allclose(xyxy_to_xywh(xywh_to_xyxy(many)), many, rtol=0, atol=1e-12)
    assert xywh_to_cxcywh([1, 2, 3, 4]).dtype == np.float64  # integers become float64
    assert xywh_to_cxcywh(many).shape == (50, 4)


def test_iou_layouts_agree_and_one_pair_is_the_same_arithmetic() -> None:
    a = np.array([0.0, 0.0, 10.0, 10.0])
    assert iou(a, [5.0, 0.0, 10.0, 10.0]) == pytest.approx(50 / 150)
    assert iou_xyxy(xywh_to_xyxy(a), [5.0, 0.0, 15.0, 10.0]) == pytest.approx(50 / 150)
    assert iou_xyxy([0, 0, 0, 0], [0, 0, 0, 0]) == 0.0  # an empty union is no overlap, not NaN
    rng = np.random.default_rng(7)
    A, B = rng.uniform(0, 100, (200, 4)), rng.uniform(0, 100, (200, 4))
    np.testing.assert_allclose(iou_xyxy(xywh_to_xyxy(A), xywh_to_xyxy(B)), iou(A, B), atol=1e-12)
    vec = iou(A, B)
    assert all(iou_pair(x, y) == v for x, y, v in zip(A, B, vec, strict=True))
    assert iou_pair((0, 0, 10, 10), (5, 0, 10, 10)) == 50 / 150  # a tuple of ints is a box too
    # one box against many (broadcast)
    np.testing.assert_allclose(iou(a, np.array([[0, 0, 10, 10], [5, 5, 10, 10]], float)), [1.0, 25 / 175])


def test_image_bounds() -> None:
    np.testing.assert_array_equal(clip_to_image(np.array([-5.0, -10, 20, 30]), 100, 80), [0, 0, 15, 20])
    # the filter's box keeps 2 px on the image and a side of at least 2 px
    np.testing.assert_array_equal(keep_on_image(np.array([-50.0, 90, 1, 30]), 100, 80), [1, 78, 2, 30])
    assert pixel_rect(np.array([2.5, 3.5, 10.0, 4.0]), 100, 80) == (2, 3, 13, 8)
    assert pixel_rect(np.array([2.5, 3.5, 10.0, 4.0]), 10, 80, pad=3.0) == (0, 0, 10, 11)
    x0, y0, x1, y1 = pixel_rect(np.array([200.0, 10, 5, 5]), 100, 80)
    assert x1 <= x0  # outside: empty
    img = np.arange(100 * 80).reshape(80, 100)
    assert crop(img, np.array([200.0, 10, 5, 5])).shape == (5, 1)  # never empty: the border column
    assert crop(img, np.array([2.5, 3.5, 10.0, 4.0])).shape == (5, 11)
    np.testing.assert_array_equal(
        union_box(np.array([0.0, 0, 10, 10]), np.array([5.0, -5, 10, 10])), [0, -5, 15, 15]
    )
