"""The default start's pure core (pipelines/fast_tracking/initialisation.py): which hands a detection must
be near, and how large a hand is."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipelines.common.detectors import Detection
from pipelines.common.types import Frame
from pipelines.fast_tracking.initialisation import (
    Initialiser,
    box_gap,
    hand_crops,
    hand_model_box,
    merge_hands,
    near_hand,
    pick_near_hand,
    tracked_hand,
)
from pipelines.metrics import iou


def _hand(wrist: tuple[float, float], palm_px: float, curl: float) -> np.ndarray:
    """21 landmarks of an upright hand: the wrist, the middle knuckle ``palm_px`` above it, and the
    fingertips ``curl`` x a palm beyond the knuckles (0: a fist)."""
    xy = np.zeros((21, 2))
    wx, wy = wrist
    for finger in range(5):  # landmarks 1-4 thumb, 5-8 index, 9-12 middle, 13-16 ring, 17-20 pinky
        x = wx + (finger - 2) * 0.25 * palm_px
        for j in range(4):
            xy[1 + 4 * finger + j] = (x, wy - palm_px - j / 3 * curl * palm_px)
    xy[9] = (wx, wy - palm_px)  # the middle knuckle
    xy[0] = (wx, wy)
    return xy


def test_the_hand_models_box_is_sized_by_the_palm_not_by_how_the_fingers_curl() -> None:
    open_hand = hand_model_box(_hand((400, 400), 50, 1.0), 1280, 720)
    fist = hand_model_box(_hand((400, 400), 50, 0.0), 1280, 720)
    assert open_hand[2] == open_hand[3] == fist[2] == fist[3] == 100.0  # 2 palms, square
    # on the landmarks' centre: the fist's spans the wrist to the knuckles
    np.testing.assert_allclose(fist[:2] + fist[2:] / 2, [400, 375])
    # landmarks wider than two palms (a spread hand) set the side themselves
    spread = _hand((400, 400), 50, 1.0)
    spread[4] = (250, 380)
    assert hand_model_box(spread, 1280, 720)[2] == 175.0
    # kept in the image
    x, y, w, h = hand_model_box(_hand((10, 700), 50, 1.0), 1280, 720)
    assert x >= 0 and y >= 0 and x + w <= 1280 and y + h <= 720


def test_the_hands_are_the_measured_ones_then_the_skeletons_each_at_its_own_size() -> None:
    measured = [np.array([100.0, 100, 200, 200])]
    wrist = np.array([250.0, 250, 27, 27])
    out = merge_hands(measured, [wrist])
    assert len(out) == 2
    np.testing.assert_array_equal(out[0], measured[0])
    np.testing.assert_array_equal(out[1], wrist)
    assert len(merge_hands([], [wrist])) == 1 and len(merge_hands(measured, [])) == 1


def test_an_object_on_the_table_is_reached_at_the_forearms_scale() -> None:
    # redcup_subject1_grasp1, frame 0: the person stands behind the table, hands down; the red cup is on
    # the table 160 px from the right hand's centre. The hand model's hand (a 77 px square) is too small a
    # unit for that reach; the skeleton's wrist box (0.9 forearm, 127 px) is the arm's
    cup = Detection(np.array([644.0, 434, 63, 80]), 0.87, 41, "cup")
    board = Detection(np.array([644.0, 490, 398, 227]), 0.32, 66, "keyboard")  # the chessboard
    measured = [np.array([513.0, 330, 77, 77])]
    wrist = np.array([485.0, 325, 127, 127])
    assert pick_near_hand([cup, board], measured, reach=2.0) is None
    assert pick_near_hand([cup, board], merge_hands(measured, [wrist]), reach=2.0) is cup
    assert pick_near_hand([cup, board], merge_hands(measured, [wrist])) is None  # neither touches a hand


def test_the_tracked_box_takes_the_hands_last_measured_size() -> None:
    box = np.array([558.0, 502, 26, 31])
    grown = tracked_hand(box, 196.0)
    np.testing.assert_allclose(grown[2:], [196, 196])
    np.testing.assert_allclose(grown[:2] + grown[2:] / 2, [571, 517.5])  # on the box's centre
    np.testing.assert_allclose(tracked_hand(box, None), [571 - 15.5, 517.5 - 15.5, 31, 31])
    np.testing.assert_allclose(tracked_hand(box, 10.0)[2:], [31, 31])  # never smaller than the box


def test_a_large_object_held_by_a_hand_the_skeleton_sized_small() -> None:
    # rgbd_mug, frame 29: the wrist start's box (the skeleton placed on an arm alone, a 27 px hand) is
    # inside the mug YOLOX finds (145x215); the hand model measured the hand at 196 px ten frames earlier
    box = np.array([558.0, 502, 26, 31])
    mug = Detection(np.array([476.0, 371, 145, 215]), 0.67, 41, "cup")
    assert pick_near_hand([mug], [box]) is None  # more than two 31 px hand sides across
    assert pick_near_hand([mug], [tracked_hand(box, 196.0)]) is mug
    # cup1_left_cut, frame 10: a chessboard (a YOLOX 'keyboard') far below the hand, the size the hand
    # model measures there (79 px): neither near nor small enough
    hand = tracked_hand(np.array([635.0, 306, 53, 53]), 79.0)
    board = Detection(np.array([645.0, 487, 397, 231]), 0.33, 66, "keyboard")
    assert not near_hand(board.box_xywh, hand, reach=2.0)
    assert pick_near_hand([board], [hand]) is None and pick_near_hand([board], [hand], reach=2.0) is None
    # touching the hand but larger than two of its sides: still not what it holds
    touching = Detection(np.array([600.0, 300, 397, 231]), 0.33, 66, "keyboard")
    assert box_gap(touching.box_xywh, hand) == 0.0 and pick_near_hand([touching], [hand]) is None


def test_near_a_hand_ranks_by_score_and_distance_and_skips_other_classes() -> None:
    hand = np.array([100.0, 100, 50, 50])
    touching = Detection(np.array([140.0, 110, 30, 40]), 0.3, 41, "cup")
    closer_better = Detection(np.array([110.0, 110, 30, 30]), 0.5, 39, "bottle")
    person = Detection(np.array([90.0, 90, 60, 60]), 0.9, 0, "person")
    weak = Detection(np.array([110.0, 110, 30, 30]), 0.1, 41, "cup")
    assert pick_near_hand([touching, closer_better, person, weak], [hand]) is closer_better
    assert pick_near_hand([person, weak], [hand]) is None
    reached = Detection(np.array([200.0, 100, 30, 30]), 0.4, 41, "cup")  # 90 px from the hand's centre
    assert pick_near_hand([reached], [hand]) is None
    assert pick_near_hand([reached], [hand], reach=2.0) is reached


def test_crops_around_the_hands_at_the_images_resolution() -> None:
    hands = [np.array([600.0, 300, 50, 50]), np.array([620.0, 320, 20, 20]), np.array([1200.0, 650, 60, 60])]
    crops = hand_crops(hands, 1280, 720, 416)
    assert crops == [(417, 117, 833, 533), (864, 304, 1280, 720)]  # the second hand is in the first crop
    assert hand_crops(hands, 416, 416, 416) == []  # the detector sees it whole already


def _rgbd_mug_frame(shared_dir: Path, k: int) -> Frame:
    """Frame ``k`` of ``rgbd_mug`` (its files are numbered from 21), colour only."""
    bgr = cv2.imread(str(shared_dir / f"data/rgbd_mug/rgb/frame_{k + 21:05d}.jpg"))
    assert bgr is not None
    return Frame(index=k, t_ns=k * 33_333_333, color=np.ascontiguousarray(bgr[..., ::-1]))


def _truth(path: Path, k: int) -> np.ndarray:
    return np.array([float(v) for v in path.read_text().splitlines()[k].split(",")])


@pytest.mark.slow
def test_a_mug_held_by_an_arm_alone_is_taken_at_the_hands_measured_size(
    shared_dir: Path, models_dir: Path
) -> None:
    # rgbd_mug: no body in view. The start came from a skeleton wrist mediapipe's pose drew on the arm,
    # a 26x31 box on the mug's lower edge, and the tracker kept it there. At frame 29 YOLOX finds the mug
    # (145x215); no wrist is seen. Measured by the hand model at frame 19, the hand makes the mug one it
    # can hold; the tracked box's own size does not.
    from app.eval.tracking_bench.real_registry import LABELS_ROOT

    tracked = np.array([558.0, 502, 26, 31])
    measured = Initialiser(models_dir=models_dir)
    measured(_rgbd_mug_frame(shared_dir, 19), hand_xywh=tracked)
    assert measured.hand_side_px is not None and measured.hand_side_px > 150, measured.hand_side_px
    res = measured(_rgbd_mug_frame(shared_dir, 29), hand_xywh=tracked)
    assert res.source == "detector" and res.box_xywh is not None, res
    assert float(iou(res.box_xywh, _truth(LABELS_ROOT / "rgbd_mug/groundtruth.txt", 29))) > 0.7
    unmeasured = Initialiser(models_dir=models_dir)
    assert unmeasured(_rgbd_mug_frame(shared_dir, 29), hand_xywh=tracked).source != "detector"
    measured.close()
    unmeasured.close()


@pytest.mark.slow
def test_with_no_skeleton_the_start_takes_the_best_detection_rather_than_none(
    shared_dir: Path, models_dir: Path
) -> None:
    # cup2_left_cut, frame 0: mediapipe's pose finds no person, the hand model one hand 180 px left of
    # the red cup on the table; no detection is near it, and without a wrist there is no box to start
    # from, so the best detection (the cup) is taken, as when no hand is seen at all
    from app.eval.tracking_bench.real_registry import LABELS_ROOT

    cap = cv2.VideoCapture(str(shared_dir / "data/corsmal_benchmark/cup2_left_cut.mp4"))
    ok, bgr = cap.read()
    cap.release()
    assert ok
    init = Initialiser(models_dir=models_dir)
    res = init(Frame(index=0, t_ns=0, color=np.ascontiguousarray(bgr[..., ::-1])))
    init.close()
    assert res.source == "detector" and res.label == "cup" and res.box_xywh is not None, res
    truth = _truth(LABELS_ROOT / "corsmal_benchmark/cup2_left_cut/groundtruth.txt", 0)
    assert float(iou(res.box_xywh, truth)) > 0.8
