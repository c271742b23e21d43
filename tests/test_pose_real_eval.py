"""app.eval.pose_real: the clip table, the in-hand ranges, box IoU and the printed tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.eval.pose_real import CLIPS, IN_HAND, LABELS, ClipResult, box_iou, load_boxes, main, tables


def test_box_iou() -> None:
    assert box_iou(None, np.array([0, 0, 10, 10])) == 0.0
    assert box_iou(np.array([0, 0, 10, 10]), np.array([0, 0, 10, 10])) == 1.0
    assert box_iou(np.array([0, 0, 10, 10]), np.array([5, 0, 10, 10])) == pytest.approx(50 / 150)
    assert box_iou(np.array([0, 0, 10, 10]), np.array([20, 20, 5, 5])) == 0.0


def test_every_clip_has_labels_and_an_in_hand_range_inside_them() -> None:
    assert set(IN_HAND) == set(CLIPS)
    for name, (_, labels) in CLIPS.items():
        boxes = load_boxes(LABELS / labels)
        lo, hi = IN_HAND[name]
        assert 0 < lo < hi < len(boxes), name
        assert (boxes[:, 2:] > 0).all(), name


def test_tables_count_and_total() -> None:
    rows = [{"iou": 0.7, "in_hand": 1}, {"iou": 0.2, "in_hand": 1}, {"iou": 0.0, "in_hand": 0}]
    r = ClipResult("a", frames=3, found=2, found_by_retry=1, in_hand=2, mask_found=2, mask_ok=1,
                   mean_iou=0.45, rows=rows)  # fmt: skip
    text = tables([r, r])
    assert "| a | 3 | 2 | 66.7 | 1 | 0 |" in text
    assert "| **all** | 6 | 4 | **66.7** | 2 | 0 |" in text
    on_region = ClipResult("b", frames=3, found=2, found_by_retry=2, in_hand=2, mask_found=2, mask_ok=1,
                           mean_iou=0.45, rows=rows, found_by_region=1)  # fmt: skip
    assert "| **all** | 6 | 4 | **66.7** | 3 | 1 |" in tables([r, on_region])
    assert "| a | 2 | 2 | 1 | 50.0 | 0.450 |" in text
    assert "| **all** | 4 | 4 | 2 | **50.0** | 0.450 |" in text


def test_unknown_clip_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--clips", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown clip(s) nope" in err


@pytest.mark.shared
def test_labels_have_one_box_per_video_frame(shared_dir: Path) -> None:
    import cv2

    for name, (video, labels) in CLIPS.items():
        cap = cv2.VideoCapture(str(shared_dir / "data" / video))
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.release()
        assert len(load_boxes(LABELS / labels)) == n, name


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--tracker", "--tracker-set", "nope=1"], "TrackerConfig has no such field"),
        (["--tracker", "--tracker-set", "siamese_mode=thread"], "siamese_mode: set by this command"),
        (["--set", "nope=1"], "PoseConfig has no such field"),
    ],
)
def test_a_bad_set_is_one_line(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    assert main(["--clips", "handover_c1", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
