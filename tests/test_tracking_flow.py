"""Lucas-Kanade box tracker (pipelines/fast_tracking/flow.py)."""

from __future__ import annotations

import cv2
import numpy as np

from pipelines.fast_tracking.flow import FlowTracker, anms, select_features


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


def test_flow_recovers_a_known_translation() -> None:
    img = _texture()
    box = np.array([100.0, 80.0, 60.0, 50.0])
    ft = FlowTracker()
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
