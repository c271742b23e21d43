"""The detector registry and the YOLOX backend (pipelines/common/detectors.py)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipelines.common.detectors import DETECTORS, yolox_decode
from pipelines.common.errors import MissingDependencyError, UnknownBackendError


def test_decode_hand_built_output() -> None:
    n = (416 // 8) ** 2 + (416 // 16) ** 2 + (416 // 32) ** 2
    raw = np.full((n, 85), -10.0, np.float32)
    raw[:, 4] = 0.0
    # one cell of the stride-8 grid at (x=10, y=5): centre (10.5+?): raw xy 0.5 -> (10.5 * 8, 5.5 * 8)
    i = 5 * 52 + 10
    raw[i, :4] = [0.5, 0.5, np.log(4.0), np.log(2.0)]  # w = 4 * 8 = 32, h = 16
    raw[i, 4] = 0.9
    raw[i, 5 + 41] = 0.8  # cup
    dets = yolox_decode(raw, 416, ratio=0.5, score_threshold=0.3)
    assert len(dets) == 1 and dets[0].label == "cup"
    assert dets[0].score == pytest.approx(0.72)
    # centre (84, 44), size (32, 16) in the 416 input; the image was scaled by 0.5
    np.testing.assert_allclose(dets[0].box_xywh, [(84 - 16) * 2, (44 - 8) * 2, 64, 32])


def test_unknown_backend_and_missing_weights(tmp_path: Path) -> None:
    with pytest.raises(UnknownBackendError, match="yolox"):
        DETECTORS.create("nope")
    with pytest.raises(MissingDependencyError, match="HANDOVER_STUDIO_MODELS"):
        DETECTORS.create("yolox", models_dir=tmp_path)


def test_yolox_finds_the_cup_in_the_real_clip(shared_dir: Path, models_dir: Path) -> None:
    cap = cv2.VideoCapture(str(shared_dir / "data/corsmal/handover_c1.mp4"))
    ok, bgr = cap.read()
    assert ok
    det = DETECTORS.create("yolox", models_dir=models_dir)
    dets = det(np.ascontiguousarray(bgr[..., ::-1]))
    cups = [d for d in dets if d.label == "cup"]
    assert cups and cups[0].score > 0.4
    x, y, w, h = cups[0].box_xywh
    assert 660 < x + w / 2 < 720 and 540 < y + h / 2 < 590  # the red cup on the table
