"""Segmenters: the default graph segmenter on a built scene and on a real frame; fastsam's error."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipelines.common.errors import MissingDependencyError
from pipelines.common.segmenters import SEGMENTERS


def _scene(depth: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    rng = np.random.default_rng(0)
    rgb = np.full((240, 320, 3), (200, 200, 190), np.uint8)
    rgb[60:200, 100:220] = (30, 40, 120)  # a dark-blue shirt
    rgb[120:170, 140:180] = (200, 40, 30)  # a red box held in front
    rgb[20:50, 20:60] = (40, 160, 40)  # a green object on the wall
    rgb = np.clip(rgb.astype(int) + rng.integers(-6, 7, rgb.shape), 0, 255).astype(np.uint8)
    d = None
    if depth:
        d = np.full((240, 320), 3.0, np.float32)
        d[60:200, 100:220] = 1.5
        d[120:170, 140:180] = 1.2
    return rgb, d


def _best_iou(masks: np.ndarray, target: np.ndarray) -> float:
    inter = (masks & target).sum(axis=(1, 2))
    union = (masks | target).sum(axis=(1, 2))
    return float((inter / np.maximum(union, 1)).max())


def test_default_finds_the_objects_and_drops_background() -> None:
    rgb, _ = _scene()
    s = SEGMENTERS.create("default")(rgb)
    assert s.image_shape == (240, 320) and s.shape == (120, 160) and s.scale == pytest.approx(0.5)
    s = SEGMENTERS.create("default", work_width=320)(rgb)  # full resolution: exact edges
    assert s.shape == (240, 320) and s.scale == 1.0
    red = np.zeros((240, 320), bool)
    red[120:170, 140:180] = True
    assert _best_iou(s.masks, red) > 0.8
    assert (
        _best_iou(s.masks, np.ones((240, 320), bool)) < 0.3
    )  # the wall touches every border: not a candidate


def test_border_rule_only_counts_image_borders() -> None:
    rgb = np.full((120, 160, 3), 200, np.uint8)
    rgb[60:, 40:120] = (200, 40, 30)  # touches the bottom edge only
    rgb[:, :20] = (30, 30, 30)  # a strip touching top, bottom and left
    seg = SEGMENTERS.create("default", work_width=160)
    strip = np.zeros((120, 160), bool)
    strip[:, :20] = True
    assert _best_iou(seg(rgb).masks, strip) < 0.5  # 3 image borders: background
    # the same pixels as a crop whose top/left sides are inside the image: a candidate
    assert _best_iou(seg(rgb, image_borders=(False, True, False, True)).masks, strip) > 0.8


def test_depth_channel_splits_same_colour_regions() -> None:
    rgb = np.full((240, 320, 3), 128, np.uint8)
    depth = np.full((240, 320), 3.0, np.float32)
    depth[80:160, 100:200] = 1.0  # same colour, nearer: only depth tells it apart
    seg = SEGMENTERS.create("default")
    target = cv2.resize((depth < 2).astype(np.uint8), (160, 120), interpolation=cv2.INTER_NEAREST).astype(
        bool
    )
    assert len(seg(rgb)) == 0
    assert _best_iou(seg(rgb, depth_m=depth).masks, target) > 0.9


def test_a_depth_ramp_is_no_region_of_its_own() -> None:
    """A depth edge spread over several pixels (a rectified or resampled depth image) marks a seam wider
    than one ring of pixels; the seam joins its neighbours instead of becoming a thin "segment" that
    traces every depth edge (it was picked as the held object on ``make run``'s sample)."""
    rgb = np.full((240, 320, 3), 128, np.uint8)
    depth = np.full((240, 320), 3.0, np.float32)
    depth[80:160, 100:200] = 1.0
    ramp = np.linspace(1.0, 3.0, 8, dtype=np.float32)  # 8 px of ramp on each side of the near block
    depth[80:160, 92:100] = ramp[::-1]
    depth[80:160, 200:208] = ramp
    ramps = np.zeros((240, 320), bool)
    ramps[80:160, 92:100] = ramps[80:160, 200:208] = True
    s = SEGMENTERS.create("default", work_width=320)(rgb, depth_m=depth)
    on_ramps = [int(m.sum()) for m in s.masks if (m & ramps).sum() > 0.5 * m.sum()]
    assert not on_ramps, on_ramps
    assert _best_iou(s.masks, depth < 1.05) > 0.85


def test_grabcut_refine_grows_a_partial_seed() -> None:
    rgb, _ = _scene()
    seg = SEGMENTERS.create("default")
    seed = np.zeros((240, 320), bool)
    seed[125:165, 145:165] = True  # the middle of the red box (graph regions split shiny objects)
    out = seg.refine(rgb, seed)
    red = np.zeros((240, 320), bool)
    red[120:170, 140:180] = True
    assert (out & red).sum() / red.sum() > 0.85
    assert (out & ~red).sum() / red.sum() < 0.15


def test_fastsam_needs_weights(tmp_path: Path) -> None:
    with pytest.raises(MissingDependencyError, match="FastSAM weights"):
        SEGMENTERS.create("fastsam")
    with pytest.raises(MissingDependencyError, match="segmenter-weights"):
        SEGMENTERS.create("fastsam", weights=tmp_path / "FastSAM-s.pt")
    try:
        import ultralytics  # noqa: F401
    except ImportError:
        (tmp_path / "FastSAM-s.pt").write_bytes(b"")
        with pytest.raises(MissingDependencyError, match="pip install ultralytics"):
            SEGMENTERS.create("fastsam", weights=tmp_path / "FastSAM-s.pt")


@pytest.mark.shared
def test_default_on_real_choc_frame(shared_dir: Path) -> None:
    """CHOC RGB-D frame: a hand holding a translucent cup over a real street (mask: 100 cup, 200 hand)."""
    from pipelines.occlusion_pose.mask_refinement import upsample_mask

    choc = shared_dir / "data" / "choc"
    rgb = cv2.cvtColor(cv2.imread(str(choc / "rgb.png")), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(str(choc / "depth.png"), cv2.IMREAD_UNCHANGED)[..., 0].astype(np.float32) / 1000.0
    gt = cv2.imread(str(choc / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    seg = SEGMENTERS.create("default")
    s = seg(rgb, depth_m=depth)
    assert len(s) >= 5
    target = cv2.resize(gt.astype(np.uint8), (s.shape[1], s.shape[0]), interpolation=cv2.INTER_NEAREST) > 0
    ious = (s.masks & target).sum(axis=(1, 2)) / np.maximum((s.masks | target).sum(axis=(1, 2)), 1)
    best = int(np.argmax(ious))
    assert ious[best] > 0.2  # graph regions split the hand; the best one is a real part of it
    gt_h, gt_w = gt.shape
    full = upsample_mask(s.masks[best], (gt_h, gt_w))
    refined = seg.refine(rgb, full)
    before = (full & gt).sum() / (full | gt).sum()
    after = (refined & gt).sum() / (refined | gt).sum()
    assert after > before  # GrabCut grows the region towards the whole hand + cup
