"""PosePipeline end to end on scenes drawn in code (topic keypoints), with and without a fisheye camera."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from app.eval.pose_features import default_joint_names
from pipelines.common.camera import fisheye_camera
from pipelines.common.types import BLAZEPOSE_33, Frame, Keypoints
from pipelines.common.undistort import Undistorter
from pipelines.occlusion_pose.arm_correction import arm_angles
from pipelines.occlusion_pose.model import ModelSpec, Normaliser, PoseModel, PoseNet
from pipelines.occlusion_pose.runner import PoseConfig, PosePipeline

W, H = 640, 480
PTS = {
    "nose": (320, 95),
    "left_shoulder": (380, 160),
    "right_shoulder": (260, 160),
    "left_elbow": (400, 250),
    "right_elbow": (240, 250),
    "left_wrist": (350, 300),
    "right_wrist": (290, 300),
    "left_hip": (365, 360),
    "right_hip": (275, 360),
}
OBJECT_XYXY = (285, 255, 355, 330)  # a red box held in both hands in front of the lower chest


def draw_scene() -> np.ndarray:
    rng = np.random.default_rng(1)
    img = np.full((H, W, 3), (205, 210, 200), np.uint8)
    img[400:] = (150, 120, 90)  # floor
    torso = np.array(
        [PTS["left_shoulder"], PTS["right_shoulder"], PTS["right_hip"], PTS["left_hip"]], np.int32
    )
    cv2.fillPoly(img, [torso], (40, 50, 120))
    for side in ("left", "right"):
        cv2.line(img, PTS[f"{side}_shoulder"], PTS[f"{side}_elbow"], (40, 50, 120), 26)
        cv2.line(img, PTS[f"{side}_elbow"], PTS[f"{side}_wrist"], (200, 150, 120), 20)
    cv2.circle(img, PTS["nose"], 40, (200, 150, 120), -1)
    x0, y0, x1, y1 = OBJECT_XYXY
    img[y0:y1, x0:x1] = (200, 30, 30)
    return np.clip(img.astype(int) + rng.integers(-5, 6, img.shape), 0, 255).astype(np.uint8)


def keypoints(points: Mapping[str, Any], conf: float = 0.9) -> Keypoints:
    xy = np.full((33, 2), np.nan)
    c = np.zeros(33)
    for n, p in points.items():
        xy[BLAZEPOSE_33.index(n)] = p
        c[BLAZEPOSE_33.index(n)] = conf
    return Keypoints(BLAZEPOSE_33, xy, c)


def tiny_model(cfg: PoseConfig) -> PoseModel:
    spec = ModelSpec(
        mask_size=cfg.mask_size, descriptor_dim=cfg.descriptor_dim, joint_names=default_joint_names()
    )
    rng = np.random.default_rng(0)
    norm = Normaliser.fit(
        rng.normal(size=(8, 4)), rng.normal(size=(8, cfg.descriptor_dim)), rng.normal(size=(8, 14))
    )
    return PoseModel(PoseNet(spec), norm)


def iou_xywh(a: np.ndarray, b: tuple[float, float, float, float]) -> float:
    ax0, ay0, ax1, ay1 = a[0], a[1], a[0] + a[2], a[1] + a[3]
    bx0, by0, bx1, by1 = b
    iw = max(0.0, min(ax1, bx1) - max(ax0, bx0))
    ih = max(0.0, min(ay1, by1) - max(ay0, by0))
    inter = iw * ih
    return inter / (a[2] * a[3] + (bx1 - bx0) * (by1 - by0) - inter)


def test_pipeline_on_pinhole_scene(tmp_path: Path) -> None:
    cfg = PoseConfig(keypoints="topic")
    model = tiny_model(cfg)
    model.save(tmp_path / "m.pt")
    pipe = PosePipeline(cfg, model_path=tmp_path / "m.pt")
    r = pipe.step(Frame(index=3, t_ns=30, color=draw_scene(), keypoints=keypoints(PTS)))
    assert not r.filtered and r.reason == "ok" and r.keypoints_found == 8
    assert r.correction_applied == {"left": False, "right": False}
    pts = {k: np.array(v, float) for k, v in PTS.items()}
    for k, v in arm_angles(pts).items():
        assert r.angles_deg[k] == pytest.approx(v)
    assert r.chest_point_xy is not None
    np.testing.assert_allclose(r.chest_point_xy, [320.0, 205.0])  # eq. (11), mean of the two pairings
    assert r.mask is not None and r.mask.shape == (H, W) and r.mask_box_xywh is not None
    assert iou_xywh(r.mask_box_xywh, OBJECT_XYXY) > 0.7  # the held box, not the shirt, face or floor
    assert r.features is not None and r.features.mask.shape == (32, 32) and r.features.mask_found
    assert r.features.descriptor.shape == (38,)
    assert r.joints_deg is not None and len(r.joints_deg) == 14
    for stage in ("defisheye", "keypoints", "angles", "segmentation", "mask", "descriptor", "dnn", "total"):
        assert r.latency_ms[stage] >= 0.0


def test_elbow_correction_fires_on_a_misdetected_elbow() -> None:
    pts = dict(PTS, left_elbow=(352, 298))  # elbow detected on the wrist: |d_es - d_ew| >> 0.1 * 640
    pipe = PosePipeline(PoseConfig(keypoints="topic"), load_model=False)
    r = pipe.step(Frame(index=0, t_ns=0, color=draw_scene(), keypoints=keypoints(pts)))
    assert r.correction_applied == {"left": True, "right": False}
    assert r.keypoints_corrected is not None
    np.testing.assert_allclose(r.keypoints_corrected.get("left_elbow"), [365.0, 230.0])  # type: ignore[arg-type]
    np.testing.assert_allclose(r.keypoints_raw.get("left_elbow"), [352.0, 298.0])  # type: ignore[union-attr,arg-type]


def test_failed_keypoints_are_filtered_and_counted() -> None:
    pipe = PosePipeline(PoseConfig(keypoints="topic"), load_model=False)
    few = {k: v for k, v in PTS.items() if k in ("left_shoulder", "right_shoulder", "left_elbow", "nose")}
    r = pipe.step(Frame(index=0, t_ns=0, color=draw_scene(), keypoints=keypoints(few)))
    assert r.filtered and r.reason.startswith("keypoints failed: 3/8") and r.features is None
    r2 = pipe.step(Frame(index=1, t_ns=1, color=draw_scene()))
    assert r2.filtered and r2.reason == "no person detected by topic"
    low = keypoints(PTS, conf=0.1)  # all present but below min_confidence
    assert pipe.step(Frame(index=2, t_ns=2, color=draw_scene(), keypoints=low)).filtered


def test_missing_default_model_is_an_error_in_strict_mode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pipelines.occlusion_pose.runner as runner
    from pipelines.common.errors import HandoverStudioError

    monkeypatch.setattr(runner, "DEFAULT_MODEL_PATH", tmp_path / "none.pt")
    with pytest.raises(HandoverStudioError, match="no default pose model"):
        PosePipeline(PoseConfig(keypoints="topic"))


def test_pipeline_undoes_the_fisheye() -> None:
    """The scene seen through a fisheye: keypoints in fisheye pixels, outputs back in fisheye pixels."""
    cam = fisheye_camera(W, H, 120.0)
    und = Undistorter(cam, balance=PoseConfig().balance, fov_scale=PoseConfig().fov_scale)
    assert und.camera_out.K[0, 0] > 0
    # render the fisheye image: each fisheye pixel samples the rectified scene where it lands
    jj, ii = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    dst = und.undistort_points(np.stack([jj.ravel(), ii.ravel()], 1)).astype(np.float32)
    mx, my = dst[:, 0].reshape(H, W), dst[:, 1].reshape(H, W)
    scene = draw_scene()
    fish = cv2.remap(scene, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    fish_pts = {k: tuple(und.distort_points(np.array([v], float))[0]) for k, v in PTS.items()}
    pipe = PosePipeline(PoseConfig(keypoints="topic"), load_model=False)
    r = pipe.step(Frame(index=0, t_ns=0, color=fish, camera=cam, keypoints=keypoints(fish_pts)))
    assert r.defisheye_applied and not r.filtered
    # angles are measured in the rectified image: the same as on the undistorted scene
    pts = {k: np.array(v, float) for k, v in PTS.items()}
    for k, v in arm_angles(pts).items():
        assert r.angles_deg[k] == pytest.approx(v, abs=0.5)
    obj = np.zeros((H, W), bool)
    x0, y0, x1, y1 = OBJECT_XYXY
    obj[y0:y1, x0:x1] = True
    obj_fish = cv2.remap(obj.astype(np.uint8), mx, my, cv2.INTER_NEAREST).astype(bool)
    assert r.mask is not None
    inter, union = (r.mask & obj_fish).sum(), (r.mask | obj_fish).sum()
    assert inter / union > 0.6  # the mask lands on the object in the recorded (fisheye) image
    np.testing.assert_allclose(r.keypoints_raw.get("left_wrist"), fish_pts["left_wrist"], atol=0.5)  # type: ignore[union-attr,arg-type]


def test_no_person_names_the_backend_and_points_to_a_recorded_keypoint_topic() -> None:
    # mediapipe (the default backend) on an empty grey image finds nobody; the frame carries recorded keypoints
    pipe = PosePipeline(PoseConfig(keypoints="mediapipe"), load_model=False)
    blank = np.full((240, 320, 3), 128, np.uint8)
    r = pipe.step(Frame(index=0, t_ns=0, color=blank, keypoints=keypoints(PTS)))
    assert r.filtered and r.reason.startswith("no person detected by mediapipe")
    assert "choose the 'topic' keypoint backend" in r.reason
    r = pipe.step(Frame(index=1, t_ns=1, color=blank))
    assert r.reason == "no person detected by mediapipe"
