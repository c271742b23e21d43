"""The object mask from real-scene cues (hand, silhouette, tracker box, depth): a scene drawn in code,
and real CORSMAL frames (the red cup held out to the robot)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipelines.occlusion_pose.mask_refinement import ObjectCues, grasp_point, object_from_cues

H, W = 240, 320
CUP = (150, 70, 40, 60)  # x, y, w, h


def _hand_landmarks() -> np.ndarray:
    """21 landmarks of a hand below the cup, fingers pointing up at it (mediapipe's order)."""
    wrist = np.array([170.0, 175.0])
    pts = [wrist]
    for f, dx in enumerate((-18, -9, 0, 9, 18)):  # thumb .. pinky, four joints each
        for j in range(1, 5):
            pts.append(wrist + np.array([dx * (0.6 + 0.1 * j), -9.0 * j - (4 if f else 0)]))
    return np.array(pts)


def _scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    rgb = np.clip(rng.normal(200, 4, (H, W, 3)), 0, 255).astype(np.uint8)  # a pale wall
    person = np.zeros((H, W), np.float32)
    cv2.rectangle(rgb, (20, 20), (110, 239), (40, 40, 60), -1)  # the person's dark clothes
    person[20:, 20:111] = 1.0
    hand = _hand_landmarks()
    cv2.line(rgb, (110, 200), (170, 180), (200, 160, 140), 22)  # the forearm, skin
    person_arm = np.zeros((H, W), np.uint8)
    cv2.line(person_arm, (110, 200), (170, 180), (1,), 22)
    hull = cv2.convexHull(np.round(hand).astype(np.int32).reshape(-1, 1, 2))
    cv2.fillConvexPoly(rgb, hull, (205, 165, 145))
    cv2.fillConvexPoly(person_arm, hull, (1,))
    person[person_arm > 0] = 1.0
    x, y, w, h = CUP
    rgb[y : y + h, x : x + w] = (200, 30, 30)  # the red cup, held above the hand
    return rgb, person, hand


def _box(mask: np.ndarray) -> tuple[int, int, int, int]:
    x, y, w, h = cv2.boundingRect(mask.astype(np.uint8))
    return x, y, w, h


def _iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    ix = max(0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)


def test_grasp_point_lies_beyond_the_fingers() -> None:
    hand = _hand_landmarks()
    gp, length = grasp_point(hand)
    assert gp[1] < hand[[5, 9, 13, 17]].mean(axis=0)[1]  # fingers point up: the point is above them
    assert 30 < length < 60


def test_hand_and_silhouette_find_the_cup() -> None:
    rgb, person, hand = _scene()
    m = object_from_cues(rgb, ObjectCues(hands=(hand,), person=person))
    assert m is not None
    assert _iou(_box(m), CUP) > 0.6, _box(m)
    assert not (m & (person > 0.5)).any() or (m & (person > 0.5)).sum() < 0.05 * m.sum()  # not the person


def test_the_tracker_box_gives_the_object_where_colour_cannot() -> None:
    """A clear cup (wall-coloured): colour separates nothing, the box less the hand is the object."""
    rgb, person, hand = _scene()
    x, y, w, h = CUP
    rgb[y : y + h, x : x + w] = rgb[5, 300]
    m = object_from_cues(rgb, ObjectCues(hands=(hand,), person=person, box_xywh=np.array(CUP, float)))
    assert m is not None and _iou(_box(m), CUP) > 0.7
    assert object_from_cues(rgb, ObjectCues()) is None  # no hand, no box: nothing to say where it is


def test_depth_removes_what_lies_behind_the_hand() -> None:
    rgb, person, hand = _scene()
    x, y, w, h = CUP
    depth = np.full((H, W), 2.5, np.float32)  # the wall
    depth[y : y + h, x : x + w] = 0.9  # the cup, at the hand's depth
    depth[person > 0.5] = 0.9
    # a red poster on the wall touching the cup in the image: same colour, 1.6 m behind it
    rgb[y : y + h, x + w : x + w + 40] = (200, 30, 30)
    without = object_from_cues(rgb, ObjectCues(hands=(hand,), person=person))
    assert without is not None and _iou(_box(without), CUP) < 0.6  # colour alone takes the poster too
    m = object_from_cues(rgb, ObjectCues(hands=(hand,), person=person, depth_m=depth))
    assert m is not None
    assert _iou(_box(m), CUP) > 0.85, _box(m)


@pytest.mark.shared
def test_real_frames_mask_on_the_cup(shared_dir: Path, models_dir: Path) -> None:
    """cup2_middle_cut frame 89 (the red cup held out, the gripper near): the mask box overlaps the
    labelled cup, from the hand alone and with a tracker's box (the label shifted by 8 px)."""
    from app.recording.sources import open_source
    from pipelines.occlusion_pose.runner import PoseConfig, PosePipeline

    repo = Path(__file__).resolve().parents[1]
    gt = np.loadtxt(
        repo / "recordings/labels/corsmal_benchmark/cup2_middle_cut/groundtruth.txt", delimiter=","
    )
    with open_source(shared_dir / "data" / "corsmal_benchmark" / "cup2_middle_cut.mp4") as rec:
        frame = rec.frame(89)
    pipe = PosePipeline(PoseConfig(), models_dir=models_dir)
    label = tuple(float(v) for v in gt[89])
    alone = pipe.step(frame)
    assert alone.mask_box_xywh is not None
    assert _iou(tuple(alone.mask_box_xywh), label) >= 0.5, (alone.mask_box_xywh, label)
    tracked = np.array(label) + [8, -8, 0, 0]
    with_box = pipe.step(frame, object_box=tracked)
    assert with_box.mask_box_xywh is not None
    assert _iou(tuple(with_box.mask_box_xywh), label) >= 0.5, (with_box.mask_box_xywh, label)


def test_the_trackers_box_gives_a_mask_when_the_person_is_not_found() -> None:
    """No keypoints (the person's head above the image, say): the frame is filtered, but with the tracker's
    box the object mask is still sought there; without a box there is none."""
    pytest.importorskip("mediapipe")
    from pipelines.common.types import Frame
    from pipelines.occlusion_pose.runner import PoseConfig, PosePipeline

    rgb, _person, _hand = _scene()
    pipe = PosePipeline(PoseConfig(keypoints="topic"), load_model=False)
    frame = Frame(index=0, t_ns=0, color=rgb)  # no keypoint topic: "no person detected by topic"
    bare = pipe.step(frame)
    assert bare.filtered and bare.reason.startswith("no person detected") and bare.mask is None
    x, y, w, h = CUP
    r = pipe.step(frame, object_box=np.array([x - 4, y + 3, w + 6, h - 2], float))
    assert r.filtered and r.joints_deg is None and r.mask is not None
    assert r.mask_box_xywh is not None and _iou(tuple(r.mask_box_xywh), CUP) > 0.7, r.mask_box_xywh
    assert r.extras["object_box"] == (x - 4.0, y + 3.0, w + 6.0, h - 2.0)


@pytest.mark.shared
def test_a_translucent_cup_whose_rim_alone_stands_out_is_the_box_less_the_hand(
    shared_dir: Path, models_dir: Path
) -> None:
    """cup1_left_cut frames 75 and 144 (the white translucent cup in the hand, its labelled box as the
    tracker's box): its rim stands out above the fingers, its body takes the cabinet's colour, and GrabCut
    keeps the rim alone, under half of the box (a mask box IoU of 0.35-0.41 with the label). Colour did not
    separate the object: the box less the hand and the person is the mask."""
    from app.recording.sources import open_source
    from pipelines.occlusion_pose.runner import PoseConfig, PosePipeline

    repo = Path(__file__).resolve().parents[1]
    gt = np.loadtxt(repo / "recordings/labels/corsmal_benchmark/cup1_left_cut/groundtruth.txt", delimiter=",")
    pipe = PosePipeline(PoseConfig(), models_dir=models_dir)
    with open_source(shared_dir / "data" / "corsmal_benchmark" / "cup1_left_cut.mp4") as rec:
        for i in (75, 144):
            label = tuple(float(v) for v in gt[i])
            r = pipe.step(rec.frame(i), object_box=np.array(label))
            assert r.mask_box_xywh is not None, (i, r.reason)
            assert _iou(tuple(r.mask_box_xywh), label) >= 0.8, (i, r.mask_box_xywh, label)
