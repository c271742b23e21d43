"""The generated people as a real detector sees them: the face is painted where its landmarks are, looks
come from the participant alone, and BlazePose (mediapipe, the default keypoint backend) finds the
person of ``make run``'s sample."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.generate.people import (
    blazepose_points,
    face_texture,
    hand_frame,
    head_radii,
    participant_looks,
    pose_person,
    sample_participant,
)
from pipelines.common.types import BLAZEPOSE_33


def _standing(seed: int):
    person = sample_participant(np.random.default_rng(seed), seed)
    palms = {
        side: (
            np.array([0.55, s * 0.2, 1.0]),
            hand_frame(np.array([-1.0, 0.0, -0.3]), np.array([0.0, s, 0.0])),
        )
        for side, s in (("left", -1.0), ("right", 1.0))
    }
    return person, pose_person(person, np.array([1.0, 0.0, 0.0]), math.pi, palms, head_pitch_rad=0.0)


@pytest.mark.parametrize("seed", [0, 3, 7])
def test_eyes_and_mouth_are_painted_on_their_landmarks(seed: int) -> None:
    """The head texture, looked up where the kernel maps each face landmark (``u = atan2(y, x) * rx``,
    ``v = z`` in the head frame), shows the pupil at each eye landmark (the cheek below it is skin) and
    the lips between the mouth corners: the truth and the image agree."""
    person, pose = _standing(seed)
    tex, ppm = face_texture(person)
    th, tw = tex.shape[:2]
    hr = head_radii(person.height_m)
    pts = blazepose_points(person, pose)
    local = (pts - pose.joints["head"]) @ pose.R_head  # world -> head frame

    def rgb(q: np.ndarray) -> np.ndarray:
        u = math.atan2(q[1], q[0]) * hr[0]
        return tex[int(math.floor(q[2] * ppm)) % th, int(math.floor(u * ppm)) % tw]

    def texel(q: np.ndarray) -> float:
        return float(rgb(q).mean())

    skin = float(np.mean(person.skin))
    for name in ("left_eye", "right_eye"):
        q = local[BLAZEPOSE_33.index(name)]
        assert texel(q) < 0.2, name  # the pupil
        assert texel(q - np.array([0.0, 0.0, 0.03])) > 0.8 * skin, name  # the cheek 3 cm below
    mouth = (local[BLAZEPOSE_33.index("mouth_left")] + local[BLAZEPOSE_33.index("mouth_right")]) / 2
    lip = rgb(mouth + np.array([0.0, 0.0, 0.003]))  # the upper lip: redder than the skin
    assert lip[0] / lip[1] > 1.05 * person.skin[0] / person.skin[1]


def test_looks_come_from_the_participant_alone() -> None:
    """The same participant gets the same looks and face wherever it is drawn; the scene's rng is not
    consumed (so adding looks left every seed's other draws as they were)."""
    rng = np.random.default_rng(5)
    a = sample_participant(rng, 2)
    state = rng.bit_generator.state
    assert participant_looks(a) == participant_looks(sample_participant(np.random.default_rng(5), 2))
    assert rng.bit_generator.state == state
    tex, ppm = face_texture(a)
    assert tex.dtype == np.float32 and tex.ndim == 3 and ppm > 0
    assert np.array_equal(tex, face_texture(sample_participant(np.random.default_rng(5), 2))[0])


def test_mediapipe_finds_the_sample_person() -> None:
    """``make run``'s sample, through the pose pipeline's de-fisheye and the default keypoint backend in
    frame order: the person is found in at least 7 of its first 8 frames, with the shoulders on the
    rendered shoulders."""
    pytest.importorskip("mediapipe")
    from app.generate.sample import SAMPLE_PARTICIPANT, SAMPLE_SEED, sample_config
    from app.generate.scenes.grid import GridScene
    from pipelines.common.keypoints import KEYPOINT_BACKENDS
    from pipelines.occlusion_pose.defisheye import DeFisheye
    from pipelines.occlusion_pose.runner import PoseConfig

    cfg = sample_config(frames_per_variation=2)
    scene = GridScene(SAMPLE_PARTICIPANT, SAMPLE_SEED, cfg)
    pc = PoseConfig()
    backend = KEYPOINT_BACKENDS.create(pc.keypoints, static_image_mode=pc.static_image_mode)
    rect = DeFisheye(balance=pc.balance, fov_scale=pc.fov_scale, enabled=pc.defisheye)
    found = on_shoulders = 0
    for vi in cfg.only_variations:
        v = scene.variations[vi]
        for f in range(cfg.frames_per_variation):
            fr = scene.render(v, f)
            kp = backend(rect.rectify(fr.rgb, None, scene.camera).rgb, None)
            if kp is None:
                continue
            found += 1
            sh = [BLAZEPOSE_33.index("left_shoulder"), BLAZEPOSE_33.index("right_shoulder")]
            truth = rect.to_rectified(
                scene.camera, np.array([[fr.keypoints["x"][i], fr.keypoints["y"][i]] for i in sh])
            )
            err = np.linalg.norm(np.asarray(kp.xy)[sh] - truth, axis=1)
            on_shoulders += int(bool(np.all(err < 0.3 * np.linalg.norm(truth[0] - truth[1]))))
    getattr(backend, "close", lambda: None)()
    assert found >= 7, found
    assert on_shoulders >= 6, on_shoulders


def test_a_large_box_held_before_the_chest_hides_the_upper_body_from_the_detectability_count() -> None:
    """Grid participant 3: behind the large box (``box2``, variation 32) only the head shows above it, so
    the frame's upper body is not seen; behind the small box (``box1``, variation 8) the shoulders and
    chest are."""
    from app.generate.detectability import upper_body_seen
    from app.generate.scenes.grid import GridConfig, GridScene

    gs = GridScene(3, 0, GridConfig(frames_per_variation=1))
    seen = {}
    for k in (8, 32):
        v = gs.variations[k]
        seen[v.object] = upper_body_seen(
            gs.camera, gs.render(v, 0), blazepose_points(gs.person, gs.pose(v, 0)), gs.Tcw
        )
    assert seen == {"box1": True, "box2": False}
