"""The two scenario families end to end: plans, IK ground truth, written recordings, determinism."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.generate.objects import GRID_OBJECTS, SIZES_M
from app.generate.scenes.approach import SCENARIOS, ApproachConfig, generate_approach, plan_approach
from app.generate.scenes.grid import (
    GRIPS,
    R_WORLD_OBJ,
    GridConfig,
    generate_participant,
    object_center,
    person_palm_targets,
    robot_hand_targets,
    solve_ground_truth,
    variations,
)

SMALL: dict[str, Any] = {"width": 160, "height": 120}


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_approach_plan_follows_the_paper(scenario: str) -> None:
    cfg = ApproachConfig(scenario=scenario, seconds=8.0)
    speeds, starts = [], []
    for seed in range(4):
        plan = plan_approach(cfg, np.random.default_rng(seed), 1.75, np.array([0.0, 0.0, 0.1]))
        v = np.linalg.norm(np.diff(plan.p_obj, axis=0), axis=1) * cfg.fps
        # the adversarial change itself is sudden; the hand-over before it keeps the scenario's speed
        speeds.append(v[: plan.adversarial_frame].max() if plan.adversarial_frame > 0 else v.max())
        starts.append(-plan.T_world_base[0, 0, 3])
        walking = plan.gait > 0.5
        roll = np.arctan2(plan.T_world_base[:, 2, 1], plan.T_world_base[:, 2, 2])
        assert np.degrees(np.abs(roll[walking])).max() > 0.5  # trotting shakes the camera
        assert np.abs(roll[plan.reaching]).max() < 1e-9  # standing still while the arm reaches
        assert plan.reaching[-1] and not plan.reaching[0]
        d_end = np.linalg.norm(plan.cam_target[-1] - plan.p_obj[-1])
        assert d_end < 0.45 < np.linalg.norm(plan.cam_target[0] - plan.p_obj[0])
        if scenario == "adversarial":
            assert plan.adversarial_frame > 0
            k = plan.adversarial_frame
            assert np.linalg.norm(plan.cam_target[k] - plan.p_obj[k]) < cfg.adversarial_trigger_m + 0.12
    assert all(1.6 <= s <= 3.1 for s in starts)
    limit = 1.06 if scenario == "fast" else 0.62
    assert max(speeds) <= limit * 1.08  # small sway rides on the min-jerk hand-over motion
    if scenario == "fast":
        assert min(speeds) > 0.8


def _in_base(plan: Any, v: np.ndarray) -> np.ndarray:
    """Unit directions ``v`` (world, one a frame) in each frame's nominal (unshaken) base frame."""
    T = plan.T_world_base_nominal
    assert T is not None
    d = np.einsum("kji,kj->ki", T[:, :3, :3], v)
    return np.asarray(d / np.linalg.norm(d, axis=1, keepdims=True))


@pytest.mark.parametrize("scenario", ["simple", "adversarial"])
def test_approach_camera_is_fixed_on_the_walk_and_lags_on_the_reach(scenario: str) -> None:
    # the paper's robot holds the end effector's orientation while it approaches, then reaches for the
    # object its tracker saw: the camera does not follow the true object on every frame
    cfg = ApproachConfig(scenario=scenario, seconds=8.0)
    lag = round(cfg.perception_lag_s * cfg.fps)
    assert lag == 3
    for seed in range(3):
        plan = plan_approach(cfg, np.random.default_rng(seed), 1.75, np.array([0.0, 0.0, 0.1]))
        walk, reach = ~plan.reaching, np.flatnonzero(plan.reaching)
        d = _in_base(plan, plan.look_at - plan.cam_target)
        assert np.abs(d[walk] - d[walk][0]).max() < 1e-9  # one orientation in the base frame
        # ... which is not the object's: the object moves across the image on the walk
        to_obj = _in_base(plan, plan.p_obj - plan.cam_target)
        off = np.degrees(np.arccos(np.clip((to_obj[walk] * d[walk]).sum(axis=1), -1, 1)))
        assert off.max() > 5.0 and off.max() < 30.0  # away from the centre, inside the 69 deg view
        # on the reach it aims where the object was `lag` frames before (the person reacts at once)
        k = reach[reach >= lag]
        assert np.allclose(plan.look_at[k], plan.p_obj[k - lag])
        assert not np.allclose(plan.look_at[k], plan.p_obj[k])


def test_approach_oracle_camera_is_version_2() -> None:
    cfg = ApproachConfig(scenario="fast", walk_aim="object", perception_lag_s=0.0)
    plan = plan_approach(cfg, np.random.default_rng(0), 1.75, np.array([0.0, 0.0, 0.1]))
    assert np.allclose(plan.look_at, plan.p_obj)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"walk_aim": "tracker"}, "unknown walk_aim 'tracker'"),
        ({"perception_lag_s": -0.1}, "perception_lag_s"),
    ],
)
def test_approach_camera_settings_are_checked(change: dict[str, Any], message: str) -> None:
    from app.generate.scenes.approach import ApproachScene
    from pipelines.common.errors import HandoverStudioError

    with pytest.raises(HandoverStudioError, match=message):
        ApproachScene("simple", 0, ApproachConfig(seconds=0.2, **SMALL, **change))


def test_grid_grasp_is_contact_free_and_mirrors_the_person() -> None:
    vs = variations()
    assert len(vs) == 80 and len({(v.pose, v.object, v.height, v.depth) for v in vs}) == 80
    for v in vs:
        size = np.asarray(SIZES_M[v.object])
        c = object_center(v, size)
        hands = robot_hand_targets(v, size, c, 0.045)
        palms = person_palm_targets(v, size, R_WORLD_OBJ, c)
        for arm, p in hands.items():
            local = R_WORLD_OBJ.T @ (p - c)
            outside = np.abs(local) - size / 2
            assert outside.max() >= 0.04  # off the surface: no contact with the object
            assert local[1] > 0  # on the robot's half of the object
            assert min(np.linalg.norm(p - q) for q, _ in palms.values()) > 0.1  # away from the person's hands
            assert (local[2] < -size[2] / 2) == (GRIPS[v.pose][arm] == "down")
        # the robot's left hand (+y) and the person's right hand are on the same side of the object
        assert np.sign(hands["left"][1]) == np.sign(palms["right"][0][1])


@pytest.mark.slow
def test_ik_ground_truth_reproduces_the_hand_positions() -> None:
    from robots.kinematics import ArmKinematics
    from robots.profiles import get_profile

    profile = get_profile("dual_arm_humanoid")
    arms = {a: ArmKinematics(profile, a) for a in ("left", "right")}
    sizes = {n: np.asarray(SIZES_M[n]) for n in GRID_OBJECTS}
    vs = variations()
    q, targets, err = solve_ground_truth(arms, vs, sizes, profile.T_world_base, 0.045)
    for arm in ("left", "right"):
        reached = arms[arm].fk_batch(q[arm])[:, :3, 3]
        assert np.linalg.norm(reached - targets[arm], axis=1).max() < 0.01
        assert np.all(arms[arm].within_limits(q[arm]))
    # heights and depths show up in the targets (base frame: x forward, z up)
    z = np.array([t[2] for t in targets["left"]])
    high = np.array([v.height == "high" for v in vs])
    assert z[high].mean() > z[~high].mean() + 0.1


def _approach(tmp: Path, name: str, seed: int) -> Path:
    cfg = ApproachConfig(fps=10.0, **SMALL)
    return generate_approach(tmp / f"{name}.mcap", scenario="occlusion", seed=seed, seconds=0.4, config=cfg)


@pytest.mark.parametrize("scenario,seed", [("fast", 1), ("adversarial", 0)])
def test_approach_arm_moves_within_its_speed_limits(scenario: str, seed: int) -> None:
    """The camera rides on the arm: its joints keep to the URDF's speed limits, so the camera never
    turns faster than a Kinova arm can turn it (per-frame IK once jumped between branches on these
    seeds: joints at ~16000 deg/s, the camera at ~1200 deg/s)."""
    from app.generate.scenes.approach import ApproachScene

    scene = ApproachScene(scenario, seed, ApproachConfig(seconds=4.0, **SMALL))
    fps = scene.cfg.fps
    dq = np.abs(np.diff(scene.Q, axis=0)) * fps
    arm_max = np.array([36.0, 36.0, 36.0, 48.0, 48.0, 48.0])  # deg/s
    assert (np.degrees(dq) <= arm_max + 0.1).all()
    z = scene.T_world_cam[:, :3, 2]
    turn = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", z[1:], z[:-1]), -1, 1))) * fps
    assert turn.max() < 150.0  # the arm's joints together, plus the trot's shake
    # and it still looks at the object: the aim error stays inside the half field of view
    look = scene.plan.look_at - scene.T_world_cam[:, :3, 3]
    look /= np.linalg.norm(look, axis=1, keepdims=True)
    aim = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", z, look), -1, 1)))
    assert aim.max() < 25.0


def test_same_seed_gives_identical_bytes(tmp_path: Path) -> None:
    a = _approach(tmp_path, "a", 3)
    b = _approach(tmp_path, "b", 3)
    c = _approach(tmp_path, "c", 4)
    assert a.read_bytes() == b.read_bytes()
    for f in ("groundtruth.txt", "absence.label", "cover.label"):
        assert (a.with_suffix(".gt") / f).read_bytes() == (b.with_suffix(".gt") / f).read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_an_interrupted_generation_leaves_no_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A cache takes a recording at its path for a whole one (``bench-tracking``): a generation stopped
    half way (Ctrl-C) must not leave one there, nor a shorter but valid one."""
    from app.generate.output import SequenceOutput

    frame = SequenceOutput.frame
    calls = {"n": 0}

    def interrupted(self: SequenceOutput, *args: object, **kwargs: object) -> None:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        frame(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(SequenceOutput, "frame", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _approach(tmp_path, "cut", 0)
    assert calls["n"] == 3
    assert not (tmp_path / "cut.mcap").exists() and not (tmp_path / "cut.mcap.part").exists()
    monkeypatch.setattr(SequenceOutput, "frame", frame)
    whole = _approach(tmp_path, "cut", 0)  # the next run writes it whole
    assert whole.is_file() and not (tmp_path / "cut.mcap.part").exists()
    assert len((tmp_path / "cut.gt" / "groundtruth.txt").read_text().splitlines()) == 4


def test_approach_recording_opens_with_its_ground_truth(tmp_path: Path) -> None:
    from app.constants import META_SCENARIO
    from app.recording.reader import Recording

    path = _approach(tmp_path, "occ", 0)
    lines = (path.with_suffix(".gt") / "groundtruth.txt").read_text().splitlines()
    covers = (path.with_suffix(".gt") / "cover.label").read_text().split()
    with Recording.open(path) as rec:
        assert len(rec) == 4 == len(lines) == len(covers)
        assert rec.metadata[META_SCENARIO]["scenario"] == "occlusion"
        for i in range(len(rec)):
            fr = rec.frame(i)
            assert fr.color is not None and fr.color.shape == (120, 160, 3)
            assert fr.depth_m is not None and fr.depth_m.shape == (120, 160)
            box = fr.extras["gt_box"]
            assert [float(v) for v in lines[i].split(",")] == [float(v) for v in box["box_xywh"]]
            assert int(covers[i]) == box["cover"]
            obj = fr.extras["gt_object"]
            assert len(obj["size_m"]) == 3 and fr.camera is not None and obj["frame_id"] == fr.camera.frame_id
            assert fr.joints is not None and len(fr.joints.names) == 18
            assert fr.transforms


@pytest.mark.slow
def test_grid_recording_has_joint_ground_truth(tmp_path: Path) -> None:
    from app.constants import META_SCENARIO
    from app.recording.reader import Recording

    cfg = GridConfig(frames_per_variation=1, **SMALL)
    path = generate_participant(tmp_path / "participant_00.mcap", 0, 0, cfg)
    gt = path.with_suffix(".gt")
    rows = (gt / "joints.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert header[0] == "frame" and len(header) == 15 and len(rows) == 81
    attrs = (gt / "attributes.csv").read_text().splitlines()
    assert attrs[1].split(",")[3:] == ["one_side", "suitcase", "low", "near"]
    with Recording.open(path) as rec:
        assert len(rec) == 80
        assert rec.metadata[META_SCENARIO]["family"] == "grid"
        fr = rec.frame(5)
        gtj = fr.extras["gt_joints"]
        assert len(gtj.names) == 14
        assert np.allclose(np.degrees(gtj.position), [float(v) for v in rows[6].split(",")[1:]], atol=1e-3)
        assert fr.camera is not None and fr.camera.distortion_model == "equidistant"
        assert fr.extras["gt_object"]["pose"] == "one_side"
        kp = fr.keypoints
        assert kp is None or len(kp.names) in (0, 33)  # 0: a failed detection


def test_generate_command_writes_an_approach(tmp_path: Path) -> None:
    from app.cli import main

    out = tmp_path / "cli.mcap"
    rc = main(
        [
            "generate",
            "approach",
            "--scenario",
            "fast",
            "--seconds",
            "0.2",
            "--fps",
            "10",
            "--width",
            "160",
            "--height",
            "120",
            "--out",
            str(out),
        ]
    )
    assert rc == 0 and out.stat().st_size > 0
    assert len((out.with_suffix(".gt") / "absence.label").read_text().split()) == 2
    assert math.isfinite(float((out.with_suffix(".gt") / "groundtruth.txt").read_text().split(",")[0]))


def test_generate_command_sets_the_camera(tmp_path: Path) -> None:
    from app.cli import main
    from app.commands.generate import WALK_AIM_CHOICES
    from app.generate.scenes.approach import WALK_AIMS

    assert tuple(WALK_AIM_CHOICES) == WALK_AIMS
    small = ["--seconds", "0.2", "--fps", "10", "--width", "160", "--height", "120"]
    gt = {}
    for name, extra in (("v3", []), ("v2", ["--walk-aim", "object", "--perception-lag", "0"])):
        out = tmp_path / f"{name}.mcap"
        assert main(["generate", "approach", *small, *extra, "--out", str(out)]) == 0
        gt[name] = (out.with_suffix(".gt") / "groundtruth.txt").read_text()
    ref = tmp_path / "ref.mcap"
    generate_approach(
        ref,
        seconds=0.2,
        config=ApproachConfig(fps=10.0, walk_aim="object", perception_lag_s=0.0, **SMALL),
    )
    assert gt["v2"] == (ref.with_suffix(".gt") / "groundtruth.txt").read_text()
    assert gt["v3"] != gt["v2"]  # the walk's camera is not aimed at the object any more
