"""Robot profiles, URDF loading (package:// URIs, browser meshes) and arm kinematics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pipelines.common.errors import HandoverStudioError, UnknownBackendError
from robots.kinematics import ArmKinematics, _rotation_error
from robots.profiles import cfg_vector, get_profile, joint_limits, load_profile
from robots.types import RobotProfileError
from robots.urdf import T_world_camera, load_urdf, resolve_uri, visual_vertex_count

ARMS = [("dual_arm_humanoid", "left"), ("dual_arm_humanoid", "right"), ("legged_manipulator", "arm")]


@pytest.fixture(autouse=True)
def _private_mesh_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HANDOVER_STUDIO_CACHE", str(tmp_path_factory.getbasetemp() / "hs-cache"))


@pytest.fixture(scope="module")
def kin() -> dict[tuple[str, str], ArmKinematics]:
    return {(p, a): ArmKinematics(p, a, seed=3) for p, a in ARMS}


def test_builtin_profiles() -> None:
    talos = get_profile("dual_arm_humanoid")
    assert len(talos.predicted_joints) == 14
    assert talos.predicted_joints == tuple(
        f"arm_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 8)
    )
    assert set(talos.arms) == {"left", "right"} and all(len(j) == 7 for j in talos.arms.values())
    assert talos.urdf_path.name == "talos_reduced.urdf" and talos.urdf_path.is_file()
    anymal = get_profile("legged_manipulator")
    assert anymal.urdf_path.name == "anymal-kinova.urdf"
    assert len(anymal.arms["arm"]) == 6 and anymal.predicted_joints == anymal.arms["arm"]
    assert get_profile("dual_arm_humanoid") is talos  # cached
    with pytest.raises(UnknownBackendError, match="dual_arm_humanoid, legged_manipulator"):
        get_profile("talos")


def test_camera_pose_looks_ahead() -> None:
    for name in ("dual_arm_humanoid", "legged_manipulator"):
        T = T_world_camera(get_profile(name))
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        assert T[0, 2] > 0.9, f"{name}: optical axis should point roughly along world +x"
        assert T[2, 1] < -0.9, f"{name}: image 'down' should point roughly to world -z"
        assert 0.8 < T[2, 3] < 1.8, f"{name}: camera height {T[2, 3]:.2f} m"


def test_joint_limits_and_cfg_vector() -> None:
    talos = get_profile("dual_arm_humanoid")
    lim = joint_limits(talos)
    assert lim["arm_left_1_joint"] == pytest.approx((-1.57079632679, 0.523598775598))
    assert lim["arm_right_4_joint"] == pytest.approx((-2.35619449019, 0.0))
    urdf = load_urdf(talos, load_meshes=False)
    names = urdf.actuated_joint_names
    cfg = cfg_vector(talos, {"arm_left_3_joint": 0.7, "torso_1_joint": -0.1})
    assert cfg.shape == (len(names),)
    assert cfg[names.index("arm_left_3_joint")] == 0.7 and cfg[names.index("torso_1_joint")] == -0.1
    assert cfg[names.index("head_1_joint")] == talos.reference_q["head_1_joint"]
    assert cfg[names.index("arm_left_4_joint")] == talos.home_q["arm_left_4_joint"]
    urdf.update_cfg(cfg)  # what ViserUrdf.update_cfg receives
    assert urdf.cfg[names.index("arm_left_3_joint")] == pytest.approx(0.7)
    with pytest.raises(RobotProfileError, match="arm_left_9_joint.*valid: "):
        cfg_vector(talos, {"arm_left_9_joint": 0.0})


@pytest.mark.parametrize("profile,arm", ARMS)
def test_fk_agrees_with_yourdfpy(kin: dict[tuple[str, str], ArmKinematics], profile: str, arm: str) -> None:
    k = kin[(profile, arm)]
    urdf = load_urdf(k.profile, load_meshes=False)
    assert k.base_link == urdf.base_link
    rng = np.random.default_rng(5)
    for q in k.random_q(8, rng):
        urdf.update_cfg(cfg_vector(k.profile, dict(zip(k.joint_names, q, strict=True))))
        T_ref = urdf.get_transform(k.ee_link, urdf.base_link)
        assert np.abs(k.fk(q) - T_ref).max() < 1e-6


@pytest.mark.parametrize("profile,arm", ARMS)
def test_fk_ik_round_trip(kin: dict[tuple[str, str], ArmKinematics], profile: str, arm: str) -> None:
    k = kin[(profile, arm)]
    rng = np.random.default_rng(11)
    Q = k.random_q(25, rng, margin=0.05)  # reachable, not pinned against a joint limit
    T = k.fk_batch(Q)
    Q_ik, err = k.ik_batch(T[:, :3, 3])  # from the home pose, position only
    fk_err = np.linalg.norm(k.fk_batch(Q_ik)[:, :3, 3] - T[:, :3, 3], axis=1)
    assert fk_err.max() < 1e-3 and np.allclose(err, fk_err)
    assert k.within_limits(Q_ik).all()
    # the single-target call, warm-started near the answer as a trajectory would be
    for i in range(3):
        q, e = k.ik(T[i, :3, 3], Q[i] + rng.normal(0.0, 0.05, k.dof))
        assert e < 1e-3 and np.linalg.norm(k.fk(q)[:3, 3] - T[i, :3, 3]) < 1e-3 and k.within_limits(q)


@pytest.mark.parametrize("profile,arm", ARMS)
def test_ik_with_orientation(kin: dict[tuple[str, str], ArmKinematics], profile: str, arm: str) -> None:
    k = kin[(profile, arm)]
    rng = np.random.default_rng(12)
    Q = k.random_q(10, rng, margin=0.05)
    T = k.fk_batch(Q)
    Q_ik, err = k.ik_batch(T[:, :3, 3], target_rotations=T[:, :3, :3], tol_rad=1e-2)
    T_ik = k.fk_batch(Q_ik)
    assert err.max() < 1e-3
    assert _rotation_error(T_ik[:, :3, :3], T[:, :3, :3]).max() < 1e-2
    assert k.within_limits(Q_ik).all()


def test_ik_respects_limits_on_unreachable_targets(kin: dict[tuple[str, str], ArmKinematics]) -> None:
    k = kin[("dual_arm_humanoid", "left")]
    q, err = k.ik(np.array([3.0, 2.0, 0.0]))
    assert err > 1.5  # the arm is < 1 m long
    assert k.within_limits(q)
    # best effort: the hand moved well towards the target from the home pose
    home_err = np.linalg.norm(k.fk(k.home)[:3, 3] - [3.0, 2.0, 0.0])
    assert err < home_err - 0.1
    with pytest.raises(RobotProfileError, match="no arm 'middle'"):
        ArmKinematics("dual_arm_humanoid", "middle")


def test_follow_keeps_to_the_joint_speed_limits(kin: dict[tuple[str, str], ArmKinematics]) -> None:
    k = kin[("legged_manipulator", "arm")]
    assert np.allclose(np.degrees(k.max_velocity), [36, 36, 36, 48, 48, 48], atol=0.1)  # the URDF's
    rng = np.random.default_rng(5)
    q0 = k.random_q(1, rng, margin=0.2)[0]
    # a slow path the arm can follow (each frame's pose 0.01 rad per joint from the last): tracked
    Q_true = q0 + np.linspace(0.0, 0.3, 30)[:, None] * np.sign(rng.normal(size=k.dof))
    T = k.fk_batch(Q_true)
    Q, err = k.follow(T[:, :3, 3], q0, 1 / 30, target_rotations=T[:, :3, :3])
    assert err.max() < 3e-3
    # a target that jumps far in one frame: the joints move at most their speed limit per frame
    far = k.fk(k.random_q(1, rng, margin=0.2)[0])
    P = np.concatenate([T[:1, :3, 3], np.tile(far[:3, 3], (20, 1))])
    R = np.concatenate([T[:1, :3, :3], np.tile(far[:3, :3], (20, 1, 1))])
    Q, err = k.follow(P, q0, 1 / 30, target_rotations=R)
    steps = np.abs(np.diff(np.concatenate([q0[None], Q]), axis=0))
    assert (steps <= k.max_velocity / 30 + 1e-9).all()
    assert steps.max() > 0.5 * k.max_velocity.max() / 30  # it does move towards the target
    assert err[-1] < err[1]  # and gets closer
    assert k.within_limits(Q).all()


@pytest.mark.slow
def test_browser_meshes_are_light() -> None:
    profile = get_profile("legged_manipulator")
    full = load_urdf(profile)
    light = load_urdf(profile, browser_meshes=True)
    n_full, n_light = visual_vertex_count(full), visual_vertex_count(light)
    assert n_full > 800_000, n_full
    assert n_light < 80_000, n_light
    # same shape: the robot's bounding box moves by under a centimetre
    assert np.abs(full.scene.bounds - light.scene.bounds).max() < 0.01

    # colours survive decimation: the meshes' own materials stay (yourdfpy applies URDF colours only
    # to untextured meshes, in both versions)
    def colours(urdf: object) -> list[tuple[int, ...]]:
        out = []
        for g in urdf.scene.geometry.values():  # type: ignore[attr-defined]
            if isinstance(g.visual, trimesh.visual.TextureVisuals):
                out.append(tuple(int(c) for c in g.visual.material.main_color))
        return out

    assert len(colours(light)) == len(colours(full)) > 100
    # every material colour survives, except image textures, which become their mean colour
    assert len(set(colours(full)) - set(colours(light))) <= 1


# ---- a user robot: inline URDF + profile .toml + a package folder holding a mesh ---------------------

USER_URDF = """<?xml version="1.0"?>
<robot name="planar3">
  <link name="world_base"/>
  <link name="link1">
    <visual><geometry><mesh filename="package://planar3_description/meshes/ball.stl"/></geometry></visual>
  </link>
  <link name="link2"/>
  <link name="link3"/>
  <link name="tool"/>
  <link name="cam"/>
  <joint name="j1" type="continuous"><parent link="world_base"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-2.0" upper="2.0" effort="1" velocity="1"/></joint>
  <joint name="tool_fixed" type="fixed"><parent link="link3"/><child link="tool"/><origin xyz="0.25 0 0"/></joint>
  <joint name="cam_fixed" type="fixed"><parent link="world_base"/><child link="cam"/>
    <origin xyz="-0.5 0 0.8" rpy="-1.5707963 0 -1.5707963"/></joint>
</robot>
"""


def _write_user_robot(
    root: Path, *, joints: str = '["j1", "j2", "j3"]', urdf_ref: str = "planar3.urdf"
) -> Path:
    pkg = root / "pkgs" / "planar3_description"
    (pkg / "meshes").mkdir(parents=True, exist_ok=True)
    trimesh.creation.icosphere(subdivisions=5, radius=0.04).export(pkg / "meshes" / "ball.stl")  # 20480 faces
    (root / "planar3.urdf").write_text(USER_URDF)
    toml = root / "planar3.toml"
    toml.write_text(
        f"""
name = "planar3"
urdf = "{urdf_ref}"
package_dirs = ["pkgs"]
camera_link = "cam"
base_pose = {{ xyz = [1.0, 0.0, 0.0], rpy = [0.0, 0.0, 1.5707963267948966] }}
[arms.arm]
joints = {joints}
end_effector = "tool"
[home_q]
j2 = 0.3
j3 = 0.6
"""
    )
    return toml


def test_user_profile_from_toml(tmp_path: Path) -> None:
    toml = _write_user_robot(tmp_path)
    profile = get_profile(str(toml))
    assert profile.name == "planar3" and profile.predicted_joints == ("j1", "j2", "j3")
    assert get_profile(toml) is profile
    np.testing.assert_allclose(profile.T_world_base[:3, 3], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(profile.T_world_base[:3, 0], [0.0, 1.0, 0.0], atol=1e-12)
    uri = "package://planar3_description/meshes/ball.stl"
    assert resolve_uri(uri, package_dirs=profile.package_dirs) == (
        tmp_path / "pkgs/planar3_description/meshes/ball.stl"
    )
    full = load_urdf(profile)
    light = load_urdf(profile, browser_meshes=True)
    assert sum(len(g.faces) for g in full.scene.geometry.values()) == 20480
    assert sum(len(g.faces) for g in light.scene.geometry.values()) <= 4100
    assert np.abs(full.scene.bounds - light.scene.bounds).max() < 0.005
    assert joint_limits(profile)["j1"] == (-np.inf, np.inf)
    assert joint_limits(profile)["j3"] == (-2.0, 2.0)
    k = ArmKinematics(profile, "arm")
    # FK by hand: base at z 0.15, a 0.3 m and a 0.25 m link pitching about y, the whole turned by j1
    q = np.array([0.4, 0.3, -0.5])
    reach = 0.3 * np.cos(0.3) + 0.25 * np.cos(-0.2)
    height = 0.15 - 0.3 * np.sin(0.3) - 0.25 * np.sin(-0.2)
    np.testing.assert_allclose(k.fk(q)[:3, 3], [reach * np.cos(0.4), reach * np.sin(0.4), height], atol=1e-9)
    q_ik, err = k.ik(k.fk(q)[:3, 3])
    assert err < 1e-3 and k.within_limits(q_ik)
    # behind the base: the continuous joint must turn past +-pi/2 to get there
    target = k.fk(np.array([3.0, 0.3, -0.5]))[:3, 3]
    q_ik, err = k.ik(target, np.zeros(3))
    assert err < 1e-3 and abs(np.cos(q_ik[0]) - np.cos(3.0)) < 1e-2


def test_bad_profiles(tmp_path: Path) -> None:
    with pytest.raises(RobotProfileError, match="not found"):
        get_profile(str(tmp_path / "missing.toml"))
    toml = _write_user_robot(tmp_path, joints='["j1", "j2", "jX"]')
    with pytest.raises(RobotProfileError, match=r"jX"):
        load_profile(toml)
    toml = _write_user_robot(tmp_path, joints='["j1", "j3"]')  # not one serial chain
    with pytest.raises(RobotProfileError, match="serial chain"):
        ArmKinematics(load_profile(toml), "arm")
    toml = _write_user_robot(tmp_path, urdf_ref="package://no_such_pkg/robot.urdf")
    with pytest.raises(RobotProfileError, match="cannot resolve package://no_such_pkg/robot.urdf"):
        load_profile(toml)
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nurdf = "planar3.urdf"\n')
    with pytest.raises(HandoverStudioError, match="missing required key 'camera_link'"):
        load_profile(bad)
    bad.write_text("this is [not toml")
    with pytest.raises(RobotProfileError, match="not a readable TOML"):
        load_profile(bad)


def test_robots_cli(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from app.cli import main

    assert main(["robots"]) == 0
    assert "dual_arm_humanoid" in capsys.readouterr().out
    assert main(["robots", "dual_arm_humanoid", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["predicted_joints"]) == 14
    assert d["arms"]["left"]["joints"]["arm_left_1_joint"] == [-1.5708, 0.5236]
    assert main(["robots", "no_such_robot"]) == 2
    assert "valid: dual_arm_humanoid, legged_manipulator" in capsys.readouterr().err
