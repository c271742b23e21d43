"""Keypoint backends: registry, topic, COCO mapping, ONNX decoders on synthetic tensors, mediapipe on a real frame."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipelines.common.errors import MissingDependencyError, UnknownBackendError
from pipelines.common.keypoints import COCO_17, KEYPOINT_BACKENDS, coco17_to_blazepose
from pipelines.common.keypoints.onnx_pose import box_affine, decode_simcc, decode_yolo_pose, letterbox
from pipelines.common.types import BLAZEPOSE_33, Frame, Keypoints


def test_registry_names_and_wrong_name() -> None:
    assert {"mediapipe", "topic", "onnx-pose", "ultralytics"} <= set(KEYPOINT_BACKENDS.names())
    with pytest.raises(UnknownBackendError, match="valid: .*mediapipe"):
        KEYPOINT_BACKENDS.create("openpose")


def test_topic_backend() -> None:
    kp = Keypoints(names=("left_shoulder",), xy=np.array([[1.0, 2.0]]), confidence=np.array([0.9]))
    backend = KEYPOINT_BACKENDS.create("topic")
    rgb = np.zeros((4, 4, 3), np.uint8)
    assert backend(rgb, Frame(index=0, t_ns=0, keypoints=kp)) is kp
    assert backend(rgb, Frame(index=0, t_ns=0)) is None
    assert backend(rgb, None) is None


def test_coco17_mapping() -> None:
    xy = np.arange(34, dtype=float).reshape(17, 2)
    conf = np.linspace(0.1, 0.9, 17)
    kp = coco17_to_blazepose(xy, conf)
    assert kp.names == BLAZEPOSE_33
    left_shoulder, right_wrist = kp.get("left_shoulder"), kp.get("right_wrist")
    assert left_shoulder is not None and right_wrist is not None
    np.testing.assert_allclose(left_shoulder, xy[5])
    np.testing.assert_allclose(right_wrist, xy[10])
    assert kp.confidence[kp.index("right_hip")] == pytest.approx(conf[12])
    assert kp.get("left_pinky") is None  # not in COCO: NaN, confidence 0
    assert len(COCO_17) == 17
    with pytest.raises(ValueError):
        coco17_to_blazepose(np.zeros((16, 2)), np.zeros(16))


def test_letterbox_and_yolo_decode_round_trip() -> None:
    rgb = np.zeros((480, 640, 3), np.uint8)
    img, s, pad = letterbox(rgb, (640, 640))
    assert img.shape == (640, 640, 3) and s == pytest.approx(1.0) and pad == (0.0, 80.0)
    # a synthetic YOLO-pose output: 3 anchors, the second is the person
    n = 3
    out = np.zeros((1, 56, n), np.float32)
    out[0, 4] = [0.1, 0.9, 0.3]
    out[0, :4, 1] = [320, 320, 100, 200]  # cx, cy, w, h in letterboxed px
    kp_img = np.stack([np.linspace(100, 500, 17), np.linspace(50, 400, 17)], axis=1)
    kp_in = kp_img * s + np.array(pad)
    out[0, 5:, 1] = np.column_stack([kp_in, np.full(17, 0.8)]).ravel()
    dec = decode_yolo_pose(out, scale=s, pad=pad)
    assert dec is not None
    xy, conf, box, score = dec
    np.testing.assert_allclose(xy, kp_img, atol=1e-3)
    np.testing.assert_allclose(conf, 0.8, atol=1e-6)
    np.testing.assert_allclose(box, [270, 140, 370, 340], atol=1e-3)
    assert score == pytest.approx(0.9)
    # transposed layout (1, N, 56) decodes the same; below min_score gives None
    dec_t = decode_yolo_pose(out.transpose(0, 2, 1), scale=s, pad=pad)
    assert dec_t is not None
    np.testing.assert_allclose(dec_t[0], kp_img, atol=1e-3)
    assert decode_yolo_pose(out, scale=s, pad=pad, min_score=0.95) is None


def test_simcc_decode_and_affine() -> None:
    k, wx, hy = 17, 384, 512
    sx = np.zeros((1, k, wx), np.float32)
    sy = np.zeros((1, k, hy), np.float32)
    for i in range(k):
        sx[0, i, 10 + 20 * i] = 0.9
        sy[0, i, 500 - 25 * i] = 0.7
    xy, conf = decode_simcc(sx, sy, split_ratio=2.0)
    np.testing.assert_allclose(xy[3], [(10 + 60) / 2, (500 - 75) / 2])
    np.testing.assert_allclose(conf, 0.7, atol=1e-6)
    a = box_affine(np.array([100, 100, 292, 356]), (192, 256), padding=1.0)
    np.testing.assert_allclose(a @ np.array([196, 228, 1.0]), [96, 128])  # box centre -> input centre


def test_user_weight_backends_say_how_to_supply_weights(tmp_path: Path) -> None:
    with pytest.raises(MissingDependencyError, match="weights=PATH"):
        KEYPOINT_BACKENDS.create("onnx-pose")
    with pytest.raises(MissingDependencyError, match="nothing is downloaded"):
        KEYPOINT_BACKENDS.create("onnx-pose", weights=tmp_path / "missing.onnx")
    with pytest.raises(MissingDependencyError, match="YOLO-pose"):
        KEYPOINT_BACKENDS.create("ultralytics", weights=tmp_path / "missing.pt")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    from pipelines.common.errors import HandoverStudioError

    with pytest.raises(HandoverStudioError, match="bad.onnx is not a loadable ONNX model"):
        KEYPOINT_BACKENDS.create("onnx-pose", weights=bad)
    try:
        import ultralytics  # noqa: F401
    except ImportError:  # the weights file exists, the package does not: say how to install it
        (tmp_path / "y.pt").write_bytes(b"")
        with pytest.raises(MissingDependencyError, match="pip install ultralytics"):
            KEYPOINT_BACKENDS.create("ultralytics", weights=tmp_path / "y.pt")


@pytest.mark.shared
def test_mediapipe_on_real_corsmal_frame(shared_dir: Path) -> None:
    cap = cv2.VideoCapture(str(shared_dir / "data" / "corsmal" / "handover_c1.mp4"))
    for _ in range(56):  # the handover starts at frame 56
        ok, bgr = cap.read()
        assert ok
    cap.release()
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    backend = KEYPOINT_BACKENDS.create("mediapipe", static_image_mode=True)
    kp = backend(rgb, None)
    assert kp is not None and kp.names == BLAZEPOSE_33
    h, w = rgb.shape[:2]
    for name in ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow"):
        p = kp.get(name, min_confidence=0.5)
        assert p is not None, name
        assert 0 <= p[0] < w and 0 <= p[1] < h
    # the person sits right of centre (x 0.40..0.60 of the width), shoulders at ~0.53 of the height
    ls, rs = kp.get("left_shoulder"), kp.get("right_shoulder")
    assert ls is not None and rs is not None
    assert 0.35 * w < rs[0] < ls[0] < 0.65 * w  # image-left is the person's right shoulder
    assert abs(ls[1] - rs[1]) < 0.05 * h
    mask = backend.last_person_mask
    assert mask is not None and mask.shape == (h, w)
    mid = ((ls + rs) / 2).astype(int)
    assert mask[mid[1] + 40, mid[0]] > 0.5  # chest pixel is person
    assert mask[20, 20] < 0.5  # top-left wall is not


def test_mediapipe_rejects_downloading_complexities() -> None:
    from pipelines.common.errors import HandoverStudioError

    with pytest.raises(HandoverStudioError, match="download"):
        KEYPOINT_BACKENDS.create("mediapipe", model_complexity=2)


def _video_frames(path: Path, indices: list[int]) -> dict[int, np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out: dict[int, np.ndarray] = {}
    i = 0
    while i <= max(indices):
        ok, bgr = cap.read()
        assert ok, f"{path}: frame {i}"
        if i in indices:
            out[i] = np.ascontiguousarray(bgr[..., ::-1])
        i += 1
    cap.release()
    return out


def test_crop_canvas_maps_back_to_the_frame() -> None:
    from pipelines.common.keypoints.mediapipe_pose import crop_canvas

    rgb = np.zeros((100, 200, 3), np.uint8)
    rgb[30, 150] = (255, 0, 0)
    canvas, (x0, y0, x1, y1), (ox, oy) = crop_canvas(rgb, np.array([120.0, 20.0, 40.0, 50.0]), 0.1, 0.3)
    assert canvas.shape[0] == canvas.shape[1] == round((y1 - y0) * 1.3)
    assert (x0, y0, x1, y1) == (116, 15, 164, 75)
    v, u = np.argwhere(canvas[..., 0] == 255)[0]
    assert (u - ox + x0, v - oy + y0) == (150, 30)  # the canvas pixel is the frame's pixel
    assert oy == canvas.shape[0] - (y1 - y0)  # the crop sits at the bottom, head room above


@pytest.mark.shared
def test_mediapipe_keypoints_do_not_depend_on_earlier_frames(shared_dir: Path, models_dir: Path) -> None:
    """Same frame after different histories -> same keypoints (in tracking mode, frames 95-102 of this
    clip found no person when run in order and one when each ran alone; frame 100 needs the crop retry)."""
    from pipelines.common.keypoints.mediapipe_pose import yolox_person_boxes

    clip = shared_dir / "data" / "corsmal_benchmark" / "cup2_middle_cut.mp4"
    frames = _video_frames(clip, [0, 60, 94, 98, 100])
    # image mode is the default
    backend = KEYPOINT_BACKENDS.create("mediapipe", person_boxes=yolox_person_boxes(models_dir=models_dir))
    alone = backend(frames[100])
    after_sequence = [backend(frames[i]) for i in (94, 98, 100)][-1]
    after_jump = [backend(frames[i]) for i in (0, 60, 100)][-1]
    assert alone is not None and after_sequence is not None and after_jump is not None
    for other in (after_sequence, after_jump):
        d = np.linalg.norm(alone.xy - other.xy, axis=1)
        assert np.nanmax(d) < 1.0, d
        assert np.allclose(alone.confidence, other.confidence, atol=1e-3)


@pytest.mark.shared
def test_mediapipe_crop_retry_finds_a_person_whose_head_is_cut_off(
    shared_dir: Path, models_dir: Path
) -> None:
    """cup3_left_cut frame 72: the person leans forward with the head above the image; BlazePose's
    detector finds nobody in the whole frame, the crop around YOLOX's person box does. Frame 5 (standing
    upright, the shoulders at the top edge): the crops give a skeleton in the lower torso, refused; the
    landmark model alone, on a region placed from the box and refined once, finds the person."""
    from pipelines.common.keypoints.mediapipe_pose import yolox_person_boxes

    frames = _video_frames(shared_dir / "data" / "corsmal_benchmark" / "cup3_left_cut.mp4", [5, 72])
    rgb = frames[72]
    plain = KEYPOINT_BACKENDS.create("mediapipe")
    assert plain(rgb) is None and plain(frames[5]) is None
    boxes = yolox_person_boxes(models_dir=models_dir)
    backend = KEYPOINT_BACKENDS.create("mediapipe", person_boxes=boxes)
    standing_box = boxes(frames[5])[0]
    assert backend._crop_retries(frames[5], [standing_box]) is None  # type: ignore[attr-defined]
    standing = backend(frames[5])
    assert standing is not None and str(getattr(backend, "last_retry", "")).startswith("roi")
    x, y, w, h = standing_box
    ls, rs = standing.xy[standing.index("left_shoulder")], standing.xy[standing.index("right_shoulder")]
    lh, rh = standing.xy[standing.index("left_hip")], standing.xy[standing.index("right_hip")]
    assert max(ls[1], rs[1]) < y + 0.2 * h  # the shoulders at the top edge, not in the lower torso
    assert min(lh[1], rh[1]) > y + 0.4 * h
    for p in (ls, rs, lh, rh):
        assert x - 0.1 * w <= p[0] <= x + 1.1 * w, (p, standing_box)
    kp = backend(rgb)
    assert kp is not None and str(getattr(backend, "last_retry", "")).startswith("crop")
    box = boxes(rgb)[0]
    for name in ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"):
        p = kp.get(name, min_confidence=0.3)
        assert p is not None, name
        # in frame pixels, on the person (inside the person box grown by a tenth)
        assert box[0] - 0.1 * box[2] <= p[0] <= box[0] + 1.1 * box[2], (name, p, box)
        assert box[1] - 0.1 * box[3] <= p[1] <= box[1] + 1.1 * box[3], (name, p, box)
    mask = backend.last_person_mask
    assert mask is not None and mask.shape == rgb.shape[:2]
    again = backend(frames[5])  # the landmark model on a region keeps nothing from the frames before
    assert again is not None and np.nanmax(np.linalg.norm(again.xy - standing.xy, axis=1)) < 1.0
    ls, rs = kp.get("left_shoulder"), kp.get("right_shoulder")
    assert ls is not None and rs is not None
    chest = ((ls + rs) / 2 + [0, 0.5 * np.linalg.norm(ls - rs)]).astype(int)
    assert mask[chest[1], chest[0]] > 0.5


def _skeleton(nose: tuple[float, float], shoulders: tuple[float, float, float], hips: float) -> Keypoints:
    """BlazePose-33 with only nose, shoulders ``(x_left, x_right, y)`` and hips (same x, at ``hips``)."""
    from pipelines.common.types import BLAZEPOSE_33

    xy = np.full((33, 2), np.nan)
    xl, xr, ys = shoulders
    for name, p in (
        ("nose", nose), ("left_shoulder", (xl, ys)), ("right_shoulder", (xr, ys)),
        ("left_hip", (xl, hips)), ("right_hip", (xr, hips)),
    ):  # fmt: skip
        xy[BLAZEPOSE_33.index(name)] = p
    return Keypoints(names=BLAZEPOSE_33, xy=xy, confidence=np.ones(33))


def test_a_landmark_retry_skeleton_must_be_the_upper_body_in_its_box() -> None:
    from pipelines.common.keypoints.mediapipe_pose import plausible_in_box, upper_body_in_box

    cut = np.array([100.0, 0.0, 200.0, 400.0])  # starts at the top of the image: the head is cut off
    # upright, shoulders at the top edge, nose above the image: a person
    assert upper_body_in_box(_skeleton((200, -60), (130, 270, 20), 250), cut)
    # seen from the side: no shoulder width, still a person (the crops' check wants a shoulder width)
    side_view = _skeleton((215, -30), (195, 205, 30), 240)
    assert upper_body_in_box(side_view, cut) and not plausible_in_box(side_view, cut)
    # a small skeleton fitted into the lower torso: shoulders half-way down the box
    assert not upper_body_in_box(_skeleton((200, 150), (150, 250, 190), 330), cut)
    # a sliver: hips a tenth of the box below the shoulders
    assert not upper_body_in_box(_skeleton((200, -60), (130, 270, 20), 60), cut)
    framed = np.array([200.0, 160.0, 180.0, 200.0])  # head in the box
    assert upper_body_in_box(_skeleton((290, 220), (240, 340, 270), 350), framed)
    # shoulders half-way down a box that starts below the top of the image: fine (the head is above them)
    assert upper_body_in_box(_skeleton((290, 220), (240, 340, 260), 340), framed)
    assert not upper_body_in_box(_skeleton((290, 220), (240, 340, 260), 340), framed - [0, 159, 0, 0])
    # fitted into the head: nose level with the "shoulders", or the shoulders low in the box
    assert not upper_body_in_box(_skeleton((290, 280), (250, 330, 280), 350), framed)
    assert not upper_body_in_box(_skeleton((290, 260), (250, 330, 300), 360), framed)
    nan_nose = _skeleton((np.nan, np.nan), (240, 340, 270), 350)
    assert not upper_body_in_box(nan_nose, framed)


def test_roi_from_alignment_is_mediapipes_region() -> None:
    """Hips at (100, 200), scale point straight above: an upright square 2 x 1.25 x 80 wide on the hips;
    the scale point to the right: the region turned a quarter (the body lies along x)."""
    from pipelines.common.keypoints.mediapipe_pose import roi_from_alignment, roi_from_box

    cx, cy, side, rot = roi_from_alignment(np.array([100.0, 200.0]), np.array([100.0, 120.0]))
    assert (cx, cy, side) == (100.0, 200.0, 200.0) and abs(rot) < 1e-9
    *_, rot = roi_from_alignment(np.array([100.0, 200.0]), np.array([180.0, 200.0]))
    assert abs(rot - np.pi / 2) < 1e-9
    assert roi_from_box(np.array([10.0, 20.0, 40.0, 100.0]), 1.0, 2.0) == (30.0, 120.0, 200.0, 0.0)


def test_person_box_from_face() -> None:
    from pipelines.common.keypoints.mediapipe_pose import person_box_from_face

    box = person_box_from_face(np.array([100.0, 50.0, 20.0, 30.0]))
    assert np.allclose(box, [70.0, 41.0, 80.0, 150.0])  # centred on the face, 4 wide, 5 tall, head room


@pytest.mark.shared
def test_mediapipe_face_retry_finds_a_generated_person_the_detectors_miss(models_dir: Path) -> None:
    """Grid participant 1, first frame: neither BlazePose's detector nor YOLOX finds the person (white
    striped shirt behind the suitcase); the face detector finds the face, and the landmark model on the
    regions of the box built on it finds the person, shoulders on the rendered shoulders."""
    from app.generate.scenes.grid import GridConfig, GridScene
    from pipelines.common.keypoints.mediapipe_pose import yolox_person_boxes
    from pipelines.occlusion_pose.defisheye import DeFisheye
    from pipelines.occlusion_pose.runner import PoseConfig

    gs = GridScene(1, 0, GridConfig(frames_per_variation=2))
    fr = gs.render(gs.variations[0], 0)
    pc = PoseConfig()
    rect = DeFisheye(balance=pc.balance, fov_scale=pc.fov_scale, enabled=pc.defisheye)
    rgb = np.ascontiguousarray(rect.rectify(fr.rgb, None, gs.camera).rgb)
    boxes = yolox_person_boxes(models_dir=models_dir)
    assert boxes(rgb) == []
    without = KEYPOINT_BACKENDS.create("mediapipe", person_boxes=boxes, face_retry=False)
    assert without(rgb) is None
    backend = KEYPOINT_BACKENDS.create("mediapipe", person_boxes=boxes)
    kp = backend(rgb)
    assert kp is not None and str(getattr(backend, "last_retry", "")).startswith("face_roi")
    sh = [BLAZEPOSE_33.index("left_shoulder"), BLAZEPOSE_33.index("right_shoulder")]
    truth = rect.to_rectified(gs.camera, np.array([[fr.keypoints["x"][i], fr.keypoints["y"][i]] for i in sh]))
    err = np.linalg.norm(np.asarray(kp.xy)[sh] - truth, axis=1)
    assert np.all(err < 0.5 * np.linalg.norm(truth[0] - truth[1])), err
