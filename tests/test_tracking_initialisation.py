"""The default start's pure core (pipelines/fast_tracking/initialisation.py): which hands a detection must
be near, and how large a hand is."""

from __future__ import annotations

import numpy as np

from pipelines.common.detectors import Detection
from pipelines.fast_tracking.initialisation import (
    box_gap,
    hand_crops,
    hand_model_box,
    merge_hands,
    near_hand,
    pick_near_hand,
    tracked_hand,
)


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
