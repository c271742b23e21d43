"""Geometric depth segmentation (pipelines/fast_tracking/depth_segmentation.py) on generated depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipelines.common.types import CameraModel
from pipelines.fast_tracking.depth_segmentation import (
    DepthSegment,
    DepthSegmenter,
    boundary_mask,
    box_distance,
    box_point,
    image_size,
    metric_size,
    roi_padding_px,
    segment_object,
)
from pipelines.metrics import iou

W, H = 320, 240
K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
CAM = CameraModel(W, H, K)


def _scene(obj_xywh: tuple[int, int, int, int], rng: np.random.Generator) -> np.ndarray:
    """A tilted wall at ~1.5 m, a forearm (a half-cylinder) reaching in behind the held box, and the
    box's front face at 0.6 m, slightly slanted, with 2 mm depth noise."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    depth = 1.5 + 0.001 * (v - 120)
    x, y, w, h = obj_xywh
    # forearm: a half-cylinder along x (axis at 0.70 m, radius 6 cm) ending at the box's left side
    arm_rows = (v >= y + h * 0.3) & (v < y + h * 0.7) & (u < x) & (u > x - 90)
    r_px = h * 0.2
    dy = (v - (y + h * 0.5)) / r_px
    arm_z = 0.70 - 0.06 * np.sqrt(np.clip(1 - dy**2, 0, 1))
    depth = np.where(arm_rows, np.minimum(depth, arm_z), depth)
    # the box: a front face at 0.6 m, slightly slanted
    box = (u >= x) & (u < x + w) & (v >= y) & (v < y + h)
    depth = np.where(box, 0.6 + 0.0005 * (u - x), depth)
    depth = depth + rng.normal(0, 0.002, depth.shape)
    return depth.astype(np.float32)


def test_depth_segmentation_finds_the_object_box() -> None:
    rng = np.random.default_rng(0)
    seg = DepthSegmenter()
    truth = (150, 90, 50, 70)
    depth = _scene(truth, rng)
    noisy_prior = np.array([158.0, 84.0, 46.0, 66.0])  # the filter's estimate, a little off
    out = seg.step(depth, CAM, noisy_prior, 1 / 30)
    assert out is not None
    assert float(iou(out.box_xywh, np.array(truth, float))) > 0.8
    assert abs(out.distance_m - 0.61) < 0.03
    assert out.points_m.shape[1] == 3 and len(out.points_m) >= 1500  # subsampled to 2000 at most
    # next frame: the object moved; the ROI (previous box + padding) still holds it
    truth2 = (160, 95, 50, 70)
    out2 = seg.step(_scene(truth2, rng), CAM, np.array([155.0, 92, 50, 70]), 1 / 30)
    assert out2 is not None and float(iou(out2.box_xywh, np.array(truth2, float))) > 0.8


def test_roi_resets_when_it_diverges_from_the_filter() -> None:
    rng = np.random.default_rng(1)
    seg = DepthSegmenter()
    seg.reset(np.array([0.0, 0.0, 20.0, 20.0]))  # stale ROI far from the object
    out = seg.step(_scene((150, 90, 50, 70), rng), CAM, np.array([150.0, 90, 50, 70]), 1 / 30)
    assert seg.resets == 1 and out is not None
    assert float(iou(out.box_xywh, np.array([150.0, 90, 50, 70]))) > 0.8


def test_boundaries_and_padding() -> None:
    flat = np.full((40, 40), 1.0, np.float32)
    assert not boundary_mask(flat, K, (140, 100))[5:-5, 5:-5].any()
    step = flat.copy()
    step[:, 20:] = 0.5
    e = boundary_mask(step, K, (140, 100))
    # the jump is a boundary; the near side stays clean (the far side's foot may read as a fold)
    assert e[:, 19:21].all() and not e[5:-5, 23:35].any() and not e[5:-5, 2:10].any()
    assert roi_padding_px(600.0, 0.5, 1 / 30) == 40.0
    # a valley (concave fold, no depth jump) is a boundary; a ridge (convex fold) is not
    u = np.arange(40, dtype=np.float32)[None, :].repeat(40, axis=0)
    valley = (1.0 - 0.01 * np.abs(u - 20)).astype(np.float32)
    ridge = (0.8 + 0.01 * np.abs(u - 20)).astype(np.float32)
    assert boundary_mask(valley, K, (140, 100))[5:-5, 19:22].any(axis=1).all()
    assert not boundary_mask(ridge, K, (140, 100))[5:-5, 8:32].any()


def test_iou_pair_is_metrics_iou_for_one_pair() -> None:
    from pipelines.common.boxes import iou_pair

    rng = np.random.default_rng(5)
    for _ in range(500):
        a, b = rng.normal(100, 50, 4), rng.normal(100, 50, 4)
        assert iou_pair(a, b) == float(iou(a, b))
    assert iou_pair(np.array([0, 0, 10, 10]), np.array([5, 0, 10, 10])) == 50 / 150
    assert iou_pair(np.array([np.nan, 0, 10, 10]), np.array([5, 0, 10, 10])) == 0.0


def test_on_the_choc_frame_the_segment_is_the_held_cup_with_the_fingers(shared_dir: Path) -> None:
    """CHOC (rendered hand and cup over a real background, 16-bit depth): from the cup's box the
    segment is the held object at its depth; it takes in the fingers around the cup (the paper's
    limitation for grasped objects), so its box overlaps the cup's by ~0.6, not more."""
    import cv2

    choc = shared_dir / "data" / "choc"
    depth = cv2.imread(str(choc / "depth.png"), cv2.IMREAD_UNCHANGED)[..., 0].astype(np.float32) / 1000.0
    labels = cv2.imread(str(choc / "mask.png"), cv2.IMREAD_GRAYSCALE)
    ys, xs = np.nonzero(labels == 100)  # the cup (200: the hand)
    cup = np.array([xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)
    f = 320 / np.tan(np.radians(30))
    cam = CameraModel(640, 480, np.array([[f, 0, 320], [0, f, 240], [0, 0, 1]]))
    ds = DepthSegmenter()
    ds.reset(cup)
    seg = ds.step(depth, cam, cup, 1 / 30)
    assert seg is not None
    assert abs(seg.distance_m - float(np.median(depth[labels == 100]))) < 0.03
    assert 0.5 < iou(seg.box_xywh[None], cup[None])[0] < 0.75
    x, y, w, h = seg.box_xywh.astype(int)
    inside = labels[y : y + h, x : x + w]
    assert (inside == 100).sum() >= 0.9 * (labels == 100).sum()  # the whole cup, and part of the hand
    assert (inside == 200).sum() > 0.2 * (inside == 100).sum()


def test_a_surface_that_spans_the_roi_is_not_the_object() -> None:
    """After a blurred swing the filter's box sits half on the body behind the held object: the body's
    segment overlaps the prediction best, but it spans the ROI (the last box padded by the farthest the
    object can move), so it is skipped and the object is chosen. The image border is not a side of the
    ROI: an object as wide as the image is kept."""
    rng = np.random.default_rng(2)
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    obj = (150, 90, 30, 30)
    depth = np.full((H, W), 1.5, np.float32)
    depth[40:, 60:260] = 0.75  # the torso, down to the image's bottom
    depth[obj[1] : obj[1] + obj[3], obj[0] : obj[0] + obj[2]] = 0.6
    depth = (depth + rng.normal(0, 0.002, depth.shape)).astype(np.float32)
    prior = np.array([140.0, 110, 50, 50])  # IoU 0.1 with the object, on the torso

    def segment(skip_roi_spanning: bool) -> np.ndarray:
        seg = DepthSegmenter(skip_roi_spanning=skip_roi_spanning)
        seg.reset(prior)
        out = seg.step(depth, CAM, prior, 1 / 30)
        assert out is not None
        return out.box_xywh

    assert float(iou(segment(False), np.array(obj, float))) < 0.2  # any segment: the torso
    assert float(iou(segment(True), np.array(obj, float))) > 0.8
    # a near object as wide as the image reaches the ROI's left and right sides, which are the image's
    wide = np.full((H, W), 1.5, np.float32)
    wide[100:150, :] = 0.4
    wide = (wide + rng.normal(0, 0.002, wide.shape)).astype(np.float32)
    seg = DepthSegmenter()
    seg.reset(np.array([0.0, 100, W, 50]))
    out = seg.step(wide, CAM, np.array([0.0, 100, W, 50]), 1 / 30)
    assert out is not None and float(iou(out.box_xywh, np.array([0.0, 100, W, 50]))) > 0.8


def test_the_roi_holds_the_prediction_when_the_last_segment_was_a_part() -> None:
    """The hand covered the object's top and bottom last frame, so its segment was the middle third; this
    frame the object is whole and the filter predicts its box. The ROI holds the prediction too, so the
    whole object is inside it (it does not span it) and is found."""
    rng = np.random.default_rng(3)
    truth = (150, 90, 50, 70)
    seg = DepthSegmenter()
    seg.reset(np.array([150.0, 113, 50, 24]))
    out = seg.step(_scene(truth, rng), CAM, np.array(truth, float), 1 / 30)
    assert out is not None and float(iou(out.box_xywh, np.array(truth, float))) > 0.8


def _joystick(rng: np.random.Generator) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """An object of two parts on a wall at 1.5 m: a base (the lower 60 %, 0.60 m) and a stick on it (a
    column a fifth as wide, 3 cm further: the depth jump cuts the two apart), and, just above the box,
    a second object at 1.0 m. Returns the depth and the object's box."""
    x, y, w, h = truth = (130, 80, 60, 70)
    depth = np.full((H, W), 1.5, np.float32)
    depth[y + 28 : y + h, x : x + w] = 0.60  # base
    depth[y : y + 28, x + 24 : x + 36] = 0.63  # stick
    depth[y - 16 : y - 2, x : x + w] = 1.0  # something behind, above the box
    return (depth + rng.normal(0, 0.001, depth.shape)).astype(np.float32), truth


def test_an_object_of_parts_is_merged_within_its_depth() -> None:
    """The depth jump between a joystick's base and its stick cuts them into two segments; the best one
    alone (the base) is a part. With ``merge_parts`` the segments that raise the union's overlap with
    the prediction are added, at the object's depth only: when the prediction reaches above the object,
    the surface behind it there would raise the overlap too, but lies 0.4 m further."""
    rng = np.random.default_rng(4)
    depth, truth = _joystick(rng)
    x, y, w, h = truth
    prior = np.array(truth, float) + np.array([3.0, -2.0, -4.0, 3.0])  # the filter's box, a little off

    def segment(prior: np.ndarray = prior, **kw: object) -> DepthSegment:
        seg = DepthSegmenter(**kw)  # type: ignore[arg-type]
        seg.reset(prior)
        out = seg.step(depth, CAM, prior, 1 / 30)
        assert out is not None
        return out

    part = segment()
    assert float(iou(part.box_xywh, np.array(truth, float))) < 0.65  # the base
    whole = segment(merge_parts=True)
    assert float(iou(whole.box_xywh, np.array(truth, float))) > 0.9
    assert abs(whole.distance_m - 0.60) < 0.02
    assert whole.mask_roi.sum() == pytest.approx(28 * 12 + 42 * 60, rel=0.15)  # base and stick pixels
    # a prediction that reaches above the object: the surface there is left out, unless the depth
    # condition is lifted (at full resolution: at a stride the pixels far from the median are dropped;
    # the object's depth known from the last frame, so that the wall seen around the stick is not it)
    tall = np.array([x, y - 16, w, h + 16], float)
    roi = np.array([x - 20, y - 36, w + 40, h + 56], float)

    def top(merge_depth_m: float) -> float:
        out = segment_object(
            depth,
            CAM,
            roi,
            tall,
            merge_parts=True,
            merge_depth_m=merge_depth_m,
            max_side_px=200,
            expected_distance_m=0.6,
        )
        assert out is not None
        return float(out.box_xywh[1])

    assert top(0.1) == pytest.approx(y, abs=2)
    assert top(1.0) < y - 12


def test_metric_and_image_size_follow_the_pinhole_camera() -> None:
    # a 10 x 20 cm object at 1 m with fx = fy = 500 px is 50 x 100 px; at 0.5 m twice that
    size_m = metric_size(np.array([50.0, 100.0]), 1.0, 500.0, 500.0)
    np.testing.assert_allclose(size_m, [0.1, 0.2])
    np.testing.assert_allclose(image_size(size_m, 0.5, 500.0, 500.0), [100.0, 200.0])
    np.testing.assert_allclose(image_size(size_m, 2.0, 600.0, 400.0), [30.0, 40.0])


def test_box_distance_is_the_near_depth_in_the_box_centre() -> None:
    # a 0.6 m object in front of a 1.5 m wall, its box 20 % larger than the object on each side: the
    # central half of the box is all object; a gap in the middle (the wall seen through it) and a few
    # invalid returns do not move the 25th percentile off the object
    rng = np.random.default_rng(0)
    depth = np.full((H, W), 1.5, np.float32)
    depth[100:140, 140:180] = 0.6 + rng.normal(0, 0.002, (40, 40))
    box = np.array([132.0, 92, 56, 56])
    near = box_distance(depth, box)
    assert near is not None and abs(near - 0.6) < 0.005
    depth[115:125, 155:165] = 1.5  # a gap
    depth[105:108, 145:150] = np.nan
    depth[130:132, 160:170] = 0.0
    near = box_distance(depth, box)
    assert near is not None and abs(near - 0.6) < 0.005
    # the median of the whole box would be the wall's
    whole = box_distance(depth, np.array([100.0, 60, 120, 120]), central=1.0, percentile=50)
    assert whole is not None and abs(whole - 1.5) < 1e-6
    # off the image, or nothing valid there: no distance
    assert box_distance(depth, np.array([400.0, 10, 20, 20])) is None
    depth[:] = np.nan
    assert box_distance(depth, box) is None


def test_box_point_back_projects_the_box_centre_at_its_distance() -> None:
    # the object's position without a segment: the box centre (160 + 60, 120 - 30) at the near depth
    depth = np.full((H, W), 2.0, np.float32)
    depth[70:110, 200:240] = 0.75
    box = np.array([196.0, 66, 48, 48])
    d = box_distance(depth, box)
    assert d is not None
    np.testing.assert_allclose(box_point(box, K, d), [60 * 0.75 / 300, -30 * 0.75 / 300, 0.75], atol=1e-6)
