"""The project's labels of the real CORSMAL clips (recordings/labels/corsmal): well-formed, and on the cup."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from app.eval.tracking_bench.real_registry import LABELS_ROOT, find_real_clips
from app.labels.formats import RecordingInfo
from app.labels.formats.got10k import import_got10k

CLIPS = ("handover_c1", "handover_c2")
REAL_LABELS = LABELS_ROOT / "corsmal"


@pytest.mark.parametrize("clip", CLIPS)
def test_the_labels_are_complete_got10k_sequences(clip: str) -> None:
    folder = REAL_LABELS / clip
    (track,) = import_got10k(folder, RecordingInfo(clip, 77, 1280, 720))
    labels = track.frames(77)
    assert all(lab is not None and not lab.absent and lab.box_xywh is not None for lab in labels)
    boxes = np.array([lab.box_xywh for lab in labels if lab is not None])
    assert np.all(boxes[:, 2:] > 40) and np.all(boxes[:, :2] >= 0)
    assert np.all(boxes[:, 0] + boxes[:, 2] <= 1280) and np.all(boxes[:, 1] + boxes[:, 3] <= 720)
    # one rigid cup: its size changes slowly (no jump of more than 8 px a frame)
    assert np.abs(np.diff(boxes[:, 2:], axis=0)).max() <= 8


@pytest.mark.parametrize("clip", CLIPS)
def test_each_box_holds_the_cup_and_little_else(shared_dir: Path, clip: str) -> None:
    boxes = np.loadtxt(REAL_LABELS / clip / "groundtruth.txt", delimiter=",")
    cap = cv2.VideoCapture(str(shared_dir / "data/corsmal" / f"{clip}.mp4"))
    n = 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
        red: np.ndarray = ((hsv[..., 0] < 6) | (hsv[..., 0] > 174)) & (hsv[..., 1] > 150) & (hsv[..., 2] > 60)
        # opened wide: the fingers' skin, lit red by the cup, goes; the cup's solid body stays
        red = cv2.morphologyEx(red.astype(np.uint8), cv2.MORPH_OPEN, np.ones((9, 9), np.uint8))
        _, lab, st, _ = cv2.connectedComponentsWithStats(red)
        cup = lab == 1 + int(np.argmax(st[1:, 4]))  # the cup's red body
        x, y, w, h = boxes[n].astype(int)
        inside = cup[y : y + h, x : x + w].sum()
        assert inside >= 0.97 * cup.sum(), f"frame {n}: the box cuts the cup"
        assert inside >= 0.4 * w * h, f"frame {n}: the box is mostly not the cup"  # rim and fingers
        n += 1
    assert n == len(boxes) == 77


def test_the_bench_finds_the_labelled_clips(shared_dir: Path, tmp_path: Path) -> None:
    found = [c for c in find_real_clips(shared_dir / "data") if c.set == "corsmal"]
    assert [c.source.name for c in found] == [f"{c}.mp4" for c in CLIPS]
    assert all(c.labels == REAL_LABELS / c.source.stem for c in found)
    assert find_real_clips(tmp_path / "missing") == []
