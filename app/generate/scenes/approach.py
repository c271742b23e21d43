"""Scenario family 2, the tracking paper's approaches: a legged manipulator walks up to a person and reaches.

World frame: the person stands at the origin facing -x; the robot (``legged_manipulator``: ANYmal B +
Kinova arm, camera on the arm's last link) starts 1.6-3.1 m away on the -x side, trots towards the
person (bob, roll, pitch and yaw shake the camera), stops, and the arm reaches towards the object with
the camera looking at it. The person lifts the object from a hold pose to a hand-over pose:

- ``simple``: peak object speed up to 0.62 m/s, hand on top of the object (minimal occlusion);
- ``fast``: up to 1.06 m/s, moved late and far, into the end effector;
- ``occlusion``: the hand holds the object on its robot-facing side, covering part of it;
- ``adversarial``: once the object is within 30 cm of the gripper, the person moves and turns it
  suddenly (0.35-0.45 s), forcing the robot to adjust.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.constants import META_SCENARIO
from app.generate.camera_rays import pinhole_camera, project_points
from app.generate.keypoints import noisy_keypoints, true_keypoints
from app.generate.noise import Sensor, SensorParams, blur_entity, blur_frame
from app.generate.objects import APPROACH_OBJECTS, PLAIN_OBJECTS, make_object
from app.generate.output import T0_NS, SequenceOutput, gt_box_from_mask, transform
from app.generate.people import (
    BodyPose,
    blazepose_points,
    hand_frame,
    person_primitives,
    pose_person,
    rot_z,
    sample_participant,
)
from app.generate.renderer import (
    ENTITY_OBJECT,
    ENTITY_ROBOT,
    Layer,
    Primitive,
    Renderer,
    inv_rigid,
)
from app.generate.scenes.room import make_room
from pipelines.common.boxes import centre
from pipelines.common.errors import HandoverStudioError
from pipelines.common.rotations import quat_xyzw
from pipelines.common.types import CameraModel, JointState, Transform

log = logging.getLogger(__name__)

SCENARIOS: tuple[str, ...] = ("simple", "fast", "occlusion", "adversarial")
PEAK_SPEED_MPS = {"simple": 0.62, "fast": 1.06, "occlusion": 0.62, "adversarial": 0.62}
PROFILE = "legged_manipulator"
APPROACH_VERSION = 3
"""Bumped whenever the same seed gives a different recording, so that caches of generated approaches
(``bench-tracking --cache``) are not reused across versions. 3: the camera held at a fixed orientation
on the walk and the reach driven by the object as seen ``perception_lag_s`` earlier, as on the paper's
robot (2 aimed it at the true object on every frame: ``walk_aim="object", perception_lag_s=0``);
2: the arm within its joint speed limits (3276c31); 1: per-frame IK, whose branch changes made the
camera jump during the reach."""
WALK_AIMS: tuple[str, ...] = ("fixed", "object")


@dataclass(frozen=True)
class ApproachConfig:
    """Every knob of an approach recording (the CLI exposes the common ones)."""

    scenario: str = "simple"
    seconds: float = 8.0
    fps: float = 30.0
    width: int = 640
    height: int = 480
    hfov_deg: float = 69.0  # a RealSense-like colour camera
    object_name: str | None = None  # default: drawn from the four objects
    start_distance_m: tuple[float, float] = (1.6, 3.1)
    stop_distance_m: float = 0.95  # base origin to the person when the robot stands
    walk_speed_mps: float = 0.8  # preferred peak speed of the walk
    max_walk_speed_mps: float = 1.2  # fastest trot, used when the recording is short
    camera_stop_m: float = 0.32  # closest camera-object distance the arm reaches
    arm_speed_mps: float = 0.45
    adversarial_trigger_m: float = 0.30
    # the paper (section 4) fixes the end-effector's orientation while the robot approaches and then
    # moves it to the grasp candidates its tracker gives: "fixed" holds the camera at one orientation
    # in the base frame on the walk (the one that keeps the usual hold pose nearest the image centre),
    # "object" aims it at the true object on every frame (version 2's oracle)
    walk_aim: str = "fixed"
    # the reach (position and aim) follows the object as the robot saw it this long ago: camera
    # transport, the tracker and the arm's controller (a round figure, not the paper's; 0 = an oracle)
    perception_lag_s: float = 0.1
    background_scale: int = 2  # the moving room is rendered at 1/scale resolution and upsampled
    sensor: SensorParams = field(default_factory=SensorParams)


def min_jerk(tau: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk blend 0 -> 1 over tau in [0, 1]; its peak speed is 1.875 / duration."""
    t = np.clip(tau, 0.0, 1.0)
    return np.asarray(t**3 * (10 - 15 * t + 6 * t * t))


@dataclass
class Plan:
    """Per-frame trajectories (world frame) of one approach."""

    t_s: np.ndarray
    T_world_base: np.ndarray  # (N, 4, 4)
    palm: np.ndarray  # (N, 3) person's right palm
    R_obj: np.ndarray  # (N, 3, 3)
    p_obj: np.ndarray  # (N, 3)
    cam_target: np.ndarray  # (N, 3) where the camera wants to be
    look_at: np.ndarray  # (N, 3)
    reaching: np.ndarray  # (N,) bool
    gait: np.ndarray  # (N,) 0..1 trot amplitude
    phase: np.ndarray  # (N,) gait phase (rad)
    adversarial_frame: int = -1
    T_world_base_nominal: np.ndarray | None = None  # (N, 4, 4) the base path without the trot's shake


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _look_rotation(forward: np.ndarray) -> np.ndarray:
    """``R_world_cam`` of an optical frame looking along ``forward`` with the image's up towards +z."""
    z = forward / np.linalg.norm(forward)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _grasp(scenario: str, size: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Palm position and ``R_hand`` in the object frame (x width, y towards the robot, z up)."""
    w, d, h = size
    if scenario == "occlusion":
        off_z = float(rng.choice([-1.0, 1.0])) * h * rng.uniform(0.1, 0.28)
        return np.array([rng.uniform(-0.3, 0.3) * w, d / 2 + 0.017, off_z]), hand_frame(
            np.array([-1.0, 0.0, 0.15]), np.array([0.0, -1.0, 0.0])
        )
    return np.array([0.0, -0.3 * d, h / 2 + 0.017]), hand_frame(
        np.array([0.0, 1.0, -0.2]), np.array([0.0, 0.0, -1.0])
    )


def plan_approach(
    cfg: ApproachConfig, rng: np.random.Generator, participant_height: float, palm_obj: np.ndarray
) -> Plan:
    """Trajectories for one approach; ``palm_obj`` is the grasp (the palm centre in the object frame)."""
    n = max(2, int(round(cfg.seconds * cfg.fps)))
    t = np.arange(n) / cfg.fps
    H = participant_height
    d0 = float(rng.uniform(*cfg.start_distance_m))
    walk = d0 - cfg.stop_distance_m
    t_walk0 = 0.3
    # a min-jerk walk at the preferred peak speed, hurried (up to the fastest trot) to leave time to reach
    t_walk = max(
        1.875 * walk / cfg.max_walk_speed_mps, min(1.875 * walk / cfg.walk_speed_mps, cfg.seconds - 1.8)
    )
    s = min_jerk((t - t_walk0) / t_walk)
    speed = np.gradient(s, t) * walk
    gait = np.clip(speed / max(1e-6, speed.max()), 0.0, 1.0) if walk > 0 else np.zeros(n)
    y0 = float(rng.uniform(-0.25, 0.25))
    f_gait = float(rng.uniform(1.3, 1.7))
    phase = 2 * np.pi * f_gait * t
    T_wb = np.tile(np.eye(4), (n, 1, 1))
    T_nom = np.tile(np.eye(4), (n, 1, 1))  # the same path without the trot's shake
    ph = rng.uniform(0, 2 * np.pi, 4)
    for k in range(n):
        g = gait[k]
        x = -d0 + walk * s[k]
        y = y0 * (1.0 - s[k])
        yaw = -math.atan2(y0, d0) * (1 - s[k]) + math.radians(1.2) * g * math.sin(phase[k] + ph[0])
        roll = math.radians(1.8) * g * math.sin(phase[k] + ph[1])
        pitch = math.radians(1.0) * g * math.sin(2 * phase[k] + ph[2])
        bob = 0.012 * g * math.sin(2 * phase[k] + ph[3])
        T_wb[k, :3, :3] = rot_z(yaw) @ _rot_y(pitch) @ _rot_x(roll)
        T_wb[k, :3, 3] = (x, y, 0.487 + bob)
        T_nom[k, :3, :3] = rot_z(-math.atan2(y0, d0) * (1 - s[k]))
        T_nom[k, :3, 3] = (x, y, 0.487)
    t_stop = t_walk0 + t_walk
    # the person's right palm: hold -> hand-over (person-local x forward, y left, z up; person faces -x)
    Rp = rot_z(math.pi)
    fast = cfg.scenario == "fast"
    hold = np.array([0.22 if fast else 0.27, -0.17, 0.58 * H])
    give = np.array([0.47 if fast else 0.43, -0.09, 0.64 * H]) + rng.uniform(-0.03, 0.03, 3)
    v_peak = PEAK_SPEED_MPS[cfg.scenario] * rng.uniform(0.85, 0.98)
    dur = 1.875 * float(np.linalg.norm(give - hold)) / v_peak
    t_give = t_stop + (0.5 if fast else -0.6) + rng.uniform(-0.2, 0.2)
    sway_f = rng.uniform(0.25, 0.5, 3)
    sway_p = rng.uniform(0, 2 * np.pi, 3)
    yaw_obj0 = math.radians(rng.uniform(-35, 35))
    tilt = math.radians(rng.uniform(-8, 8))
    palm = np.zeros((n, 3))
    R_obj = np.zeros((n, 3, 3))
    for k in range(n):
        b = float(min_jerk((t[k] - t_give) / dur))
        local = hold + (give - hold) * b + 0.008 * np.sin(2 * np.pi * sway_f * t[k] + sway_p)
        palm[k] = Rp @ local
        R_obj[k] = rot_z(math.pi / 2 + yaw_obj0) @ _rot_x(tilt)  # object y (depth) towards the robot (-x)
    # camera: carried ahead of the base while walking (aimed at the object, relative to the unshaken
    # base, so the trot still shakes it), then reaching towards the object
    carry = np.array([0.32, 0.0, 0.52])
    cam_target = np.zeros((n, 3))
    look = np.zeros((n, 3))
    reaching = t >= t_stop + 0.15
    cam = T_nom[0, :3, :3] @ carry + T_nom[0, :3, 3]
    adv_frame = -1
    adv_shift = np.zeros(3)
    adv_yaw = 0.0
    t_adv = np.inf
    adv_dur = float(rng.uniform(0.35, 0.45))
    palm_out = palm.copy()
    walk_dir = _walk_direction(cfg, T_nom, carry, palm - np.einsum("kij,j->ki", R_obj, palm_obj), reaching)
    lag = int(round(cfg.perception_lag_s * cfg.fps))
    obj_seen = np.zeros((n, 3))
    for k in range(n):
        if np.isfinite(t_adv):
            b = float(min_jerk((t[k] - t_adv) / adv_dur))
            palm_out[k] = palm[k] + Rp @ (adv_shift * b)
            R_obj[k] = rot_z(adv_yaw * b) @ R_obj[k]
        obj_c = palm_out[k] - R_obj[k] @ palm_obj
        obj_seen[k] = obj_c
        seen = obj_seen[max(0, k - lag)]  # where the robot's perception puts the object now
        carry_w = T_nom[k, :3, :3] @ carry + T_nom[k, :3, 3]
        if reaching[k]:
            dist = float(np.linalg.norm(obj_c - cam))  # the person reacts to the true distance
            to_obj = seen - cam
            # approach horizontally, at a height the arm reaches with the camera still aimed at the object
            flat = np.array([to_obj[0], to_obj[1], 0.0])
            goal = seen - flat / max(float(np.linalg.norm(flat)), 1e-6) * cfg.camera_stop_m
            goal[2] = float(np.clip(seen[2] - 0.04, 0.8, 1.08))
            step = goal - cam
            ls = float(np.linalg.norm(step))
            max_step = cfg.arm_speed_mps / cfg.fps
            cam = cam + (step if ls <= max_step else step * (max_step / ls)) * 0.6
            if cfg.scenario == "adversarial" and adv_frame < 0 and dist - 0.1 < cfg.adversarial_trigger_m:
                adv_frame = k
                t_adv = t[k]
                choices = [
                    np.array([0.0, 0.16, 0.05]),
                    np.array([0.0, -0.16, 0.05]),
                    np.array([0.0, 0.0, 0.14]),
                    np.array([0.02, 0.12, -0.1]),
                ]
                adv_shift = choices[int(rng.integers(len(choices)))]
                adv_yaw = math.radians(float(rng.choice([-1.0, 1.0])) * rng.uniform(35, 60))
            look[k] = seen
        else:
            cam = carry_w
            look[k] = seen if walk_dir is None else cam + T_nom[k, :3, :3] @ walk_dir
        cam_target[k] = cam
    # the object pose follows the (possibly displaced) palm
    p_obj = np.stack([palm_out[k] - R_obj[k] @ palm_obj for k in range(n)])
    return Plan(t, T_wb, palm_out, R_obj, p_obj, cam_target, look, reaching, gait, phase, adv_frame, T_nom)


def _walk_direction(
    cfg: ApproachConfig, T_nom: np.ndarray, carry: np.ndarray, obj_hold: np.ndarray, reaching: np.ndarray
) -> np.ndarray | None:
    """The camera's fixed look direction on the walk (nominal base frame), or None to aim at the object.

    The mean of the directions from the carried camera to the object's planned path over the walk
    (``obj_hold``, before any adversarial change): the orientation that keeps it nearest the image
    centre, which a robot knows beforehand from where people hold an object out.
    """
    if cfg.walk_aim not in WALK_AIMS:
        raise HandoverStudioError(
            f"approach: unknown walk_aim {cfg.walk_aim!r}; valid: {', '.join(WALK_AIMS)}"
        )
    if cfg.walk_aim == "object":
        return None
    walk = ~reaching if (~reaching).any() else np.ones(len(reaching), bool)
    R, p = T_nom[walk, :3, :3], T_nom[walk, :3, 3]
    rel = np.einsum("kji,kj->ki", R, obj_hold[walk] - p) - carry  # in each frame's nominal base frame
    unit = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    d = unit.mean(axis=0)
    return np.asarray(d / np.linalg.norm(d))


def _leg_joints(profile_ref: dict[str, float], gait: float, phase: float) -> dict[str, float]:
    out: dict[str, float] = {}
    for leg, off in (("LF", 0.0), ("RH", 0.0), ("RF", math.pi), ("LH", math.pi)):
        sgn = 1.0 if leg in ("LF", "RF") else -1.0
        ph = phase + off
        out[f"{leg}_HAA"] = profile_ref.get(f"{leg}_HAA", 0.0) + 0.03 * gait * math.sin(ph)
        out[f"{leg}_HFE"] = profile_ref.get(f"{leg}_HFE", 0.4 * sgn) + sgn * 0.25 * gait * math.sin(ph)
        out[f"{leg}_KFE"] = profile_ref.get(f"{leg}_KFE", -0.8 * sgn) - sgn * 0.45 * gait * max(
            0.0, math.sin(ph)
        )
    return out


def _gripper_primitives(T_world_cam: np.ndarray) -> list[Primitive]:
    """The two gripper fingers the arm camera sees at the bottom of its image."""
    out = []
    R = T_world_cam[:3, :3]
    for sx in (-1.0, 1.0):
        c = T_world_cam[:3, :3] @ np.array([sx * 0.045, 0.085, 0.11]) + T_world_cam[:3, 3]
        out.append(
            Primitive(
                "box",
                np.array([0.18, 0.18, 0.2], np.float32),
                center=c,
                R=R,
                size=np.array([0.009, 0.012, 0.045]),
                entity=ENTITY_ROBOT,
                specular=0.3,
            )
        )
    return out


@dataclass
class RenderedFrame:
    """One rendered frame with everything a recording stores about it."""

    t_ns: int
    rgb: np.ndarray
    depth_m: np.ndarray
    layer: Layer
    gt_box: dict[str, Any]
    gt_object: dict[str, Any]
    keypoints: dict[str, Any]
    joints: JointState
    transforms: list[Transform]


class ApproachScene:
    """A planned approach (trajectories and arm IK done up front); :meth:`render` draws any frame."""

    def __init__(self, scenario: str = "simple", seed: int = 0, config: ApproachConfig | None = None) -> None:
        import cv2

        from robots.kinematics import ArmKinematics
        from robots.profiles import get_profile
        from robots.urdf import T_base_camera

        cv2.setNumThreads(1)
        if scenario not in SCENARIOS:
            raise HandoverStudioError(
                f"unknown approach scenario {scenario!r}; valid: {', '.join(SCENARIOS)}"
            )
        cfg = ApproachConfig(**{**(config or ApproachConfig()).__dict__, "scenario": scenario})
        if cfg.seconds <= 0:
            raise HandoverStudioError(f"approach: --seconds must be positive, got {cfg.seconds}")
        if cfg.perception_lag_s < 0:
            raise HandoverStudioError(f"approach: perception_lag_s must be >= 0, got {cfg.perception_lag_s}")
        if cfg.object_name is not None and cfg.object_name not in APPROACH_OBJECTS + PLAIN_OBJECTS:
            raise HandoverStudioError(
                f"approach: unknown object {cfg.object_name!r}; valid: {', '.join(APPROACH_OBJECTS + PLAIN_OBJECTS)}"
            )
        self.cfg, self.scenario, self.seed = cfg, scenario, seed
        rng = np.random.default_rng([seed, SCENARIOS.index(scenario)])
        self.participant = sample_participant(rng, int(rng.integers(0, 100)))
        self.object_name = cfg.object_name or str(APPROACH_OBJECTS[int(rng.integers(len(APPROACH_OBJECTS)))])
        self.obj = make_object(self.object_name, rng)
        palm_obj, self.R_hand_obj = _grasp(scenario, self.obj.size_m, rng)
        self.plan = plan = plan_approach(cfg, rng, self.participant.height_m, palm_obj)
        self.n = n = len(plan.t_s)
        self.room, light = make_room(rng, x_min=-cfg.start_distance_m[1] - 1.6, x_max=1.7)
        self.camera = pinhole_camera(
            cfg.width, cfg.height, cfg.hfov_deg, frame_id="camera_color_optical_frame"
        )
        s = cfg.background_scale
        self.renderer = Renderer(self.camera, light=light)
        self.bg_renderer = Renderer(
            pinhole_camera(cfg.width // s, cfg.height // s, cfg.hfov_deg, frame_id="bg"), light=light
        )
        self.sensor = Sensor(cfg.width, cfg.height, seed, cfg.sensor)
        self._kp_seed = [seed, SCENARIOS.index(scenario), 7]

        # the arm: IK from the start pose, then the camera follows the arm's FK exactly
        self.profile = profile = get_profile(PROFILE)
        arm = ArmKinematics(profile, "arm")
        q_home = dict(zip(arm.joint_names, arm.home, strict=True))
        self.T_cam_ee = T_cam_ee = inv_rigid(T_base_camera(profile, q_home)) @ arm.fk(arm.home)
        T_wc_goal = np.tile(np.eye(4), (n, 1, 1))
        for k in range(n):
            T_wc_goal[k, :3, :3] = _look_rotation(plan.look_at[k] - plan.cam_target[k])
            T_wc_goal[k, :3, 3] = plan.cam_target[k]
        T_nom = plan.T_world_base_nominal if plan.T_world_base_nominal is not None else plan.T_world_base
        T_be_goal = inv_rigid(T_nom) @ T_wc_goal @ T_cam_ee
        q_start, _ = arm.ik(
            T_be_goal[0, :3, 3],
            arm.home,
            target_rotation=T_be_goal[0, :3, :3],
            tol_m=0.005,
            tol_rad=0.05,
            restarts=8,
        )
        # the arm follows the camera goals as a velocity-limited joint controller from where it starts
        # (warm-started IK, no branch changes, the URDF's joint speed limits): a per-frame IK with
        # restarts jumped between branches during the reach, turning the camera by up to ~1200 deg/s
        Q, _ = arm.follow(
            T_be_goal[:, :3, 3],
            q_start,
            1.0 / cfg.fps,
            target_rotations=T_be_goal[:, :3, :3],
            tol_m=0.003,
            tol_rad=0.03,
        )
        self.Q = Q
        self.T_be = arm.fk_batch(self.Q)
        self.T_world_cam = plan.T_world_base @ self.T_be @ inv_rigid(T_cam_ee)
        self.leg_names = [f"{leg}_{j}" for leg in ("LF", "RF", "LH", "RH") for j in ("HAA", "HFE", "KFE")]
        self.joint_names = tuple(self.leg_names) + tuple(arm.joint_names)

    def metadata(self) -> dict[str, str]:
        cfg, plan = self.cfg, self.plan
        speed = np.linalg.norm(np.diff(plan.p_obj, axis=0), axis=1) * cfg.fps if self.n > 1 else np.zeros(1)
        return {
            "family": "approach",
            "scenario": self.scenario,
            "object": self.object_name,
            "seed": str(self.seed),
            "seconds": f"{cfg.seconds:g}",
            "fps": f"{cfg.fps:g}",
            "start_distance_m": f"{-plan.T_world_base[0, 0, 3]:.3f}",
            "peak_object_speed_mps": f"{float(np.max(speed)):.3f}",
            "adversarial_frame": str(plan.adversarial_frame),
            "robot_profile": PROFILE,
            **self.participant.as_metadata(),
        }

    def _pose(self, k: int) -> BodyPose:
        left_palm = np.array([0.02, -0.2, 0.5 * self.participant.height_m])  # the free arm hangs
        targets = {
            "right": (self.plan.palm[k], self.plan.R_obj[k] @ self.R_hand_obj),
            "left": (
                rot_z(math.pi) @ left_palm,
                hand_frame(np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0])),
            ),
        }
        curl = {"right": 0.5 if self.scenario == "occlusion" else 0.7}  # a top grasp drapes the fingers
        return pose_person(
            self.participant, np.zeros(3), math.pi, targets, head_pitch_rad=0.1, finger_curl=curl
        )

    def _background(self, Tcw: np.ndarray) -> Layer:
        import cv2

        cfg = self.cfg
        small = self.bg_renderer.render(self.room, Tcw)
        size = (cfg.width, cfg.height)
        # resize straight into the full-size layer's buffers (the room covers every pixel: no infinities)
        color = cv2.resize(small.color, size, interpolation=cv2.INTER_LINEAR)
        depth = cv2.resize(small.depth, size, interpolation=cv2.INTER_NEAREST)
        dist = cv2.resize(small.dist, size, interpolation=cv2.INTER_NEAREST)
        H, W = cfg.height, cfg.width
        bg = Layer(color, depth, np.zeros((H, W), np.uint8), np.zeros((H, W), np.uint8), dist)
        return bg

    def render(self, k: int) -> RenderedFrame:
        """Frame ``k``: render, blur by the image motion since frame ``k - 1``, add sensor noise."""
        cfg, plan, cam = self.cfg, self.plan, self.camera
        Twc = self.T_world_cam[k]
        Tcw = inv_rigid(Twc)
        Tcw_prev = inv_rigid(self.T_world_cam[max(0, k - 1)])
        pose = self._pose(k)
        p_obj = plan.p_obj[k]
        prims = (
            person_primitives(self.participant, pose)
            + self.obj.primitives(plan.R_obj[k], p_obj)
            + _gripper_primitives(Twc)
        )
        bg = self._background(Tcw)
        exp = cfg.sensor.exposure_fraction
        layer = self.renderer.render(prims, Tcw, bg, silhouette_entities=(ENTITY_OBJECT,))
        feet = (pose.joints["left_ankle"] + pose.joints["right_ankle"]) / 2
        self.renderer.floor_shadow(layer, Tcw, feet[:2], np.array([0.28, 0.32]))
        # camera motion (trot shake, walking, the arm) blurs the whole image; the person's chest, nearly
        # still in the world, measures it. The object's own motion then blurs the object on top.
        chest_prev = self._pose(max(0, k - 1)).joints["chest"]
        dv_cam = _image_motion(cam, Tcw, Tcw_prev, pose.joints["chest"], chest_prev) * exp
        layer.color = blur_frame(layer.color, float(dv_cam[0]), float(dv_cam[1]))
        dv_obj = _image_motion(cam, Tcw, Tcw_prev, p_obj, plan.p_obj[max(0, k - 1)]) * exp - dv_cam
        blur_entity(layer.color, layer.entity == ENTITY_OBJECT, bg.color, float(dv_obj[0]), float(dv_obj[1]))
        rgb = self.sensor.color(layer.color, k)
        depth = self.sensor.depth(layer.depth, k)
        box = gt_box_from_mask(layer.entity == ENTITY_OBJECT, layer.silhouettes[ENTITY_OBJECT])
        p_cam = Tcw[:3, :3] @ p_obj + Tcw[:3, 3]
        gt_obj = {
            "frame_id": cam.frame_id,
            "position_m": [round(float(v), 5) for v in p_cam],
            "rotation_xyzw": [round(float(v), 6) for v in quat_xyzw(Tcw[:3, :3] @ plan.R_obj[k])],
            "size_m": [round(float(v), 4) for v in self.obj.size_m],
            "name": self.object_name,
            "position_world_m": [round(float(v), 5) for v in p_obj],
        }
        truth = true_keypoints(cam, layer, blazepose_points(self.participant, pose), Tcw)
        kp = noisy_keypoints(
            truth, np.random.default_rng([*self._kp_seed, k]), object_center_px=box_centre(box)
        )
        legs = _leg_joints(dict(self.profile.reference_q), float(plan.gait[k]), float(plan.phase[k]))
        q = np.array([legs[j] for j in self.leg_names] + list(self.Q[k]))
        T_base_cam = self.T_be[k] @ inv_rigid(self.T_cam_ee)
        tfs = [transform("world", "base", plan.T_world_base[k]), transform("base", cam.frame_id, T_base_cam)]
        t_ns = T0_NS + int(round(plan.t_s[k] * 1e9))
        return RenderedFrame(t_ns, rgb, depth, layer, box, gt_obj, kp, JointState(self.joint_names, q), tfs)


def _image_motion(
    cam: CameraModel, Tcw: np.ndarray, Tcw_prev: np.ndarray, p_now: np.ndarray, p_before: np.ndarray
) -> np.ndarray:
    """Pixels a world point moved between the previous and this frame (zero when it cannot be seen)."""
    a = project_points(cam, (Tcw[:3, :3] @ p_now + Tcw[:3, 3])[None])[0]
    b = project_points(cam, (Tcw_prev[:3, :3] @ p_before + Tcw_prev[:3, 3])[None])[0]
    d = a - b
    return d if np.all(np.isfinite(d)) else np.zeros(2)


def box_centre(box: dict[str, Any]) -> np.ndarray | None:
    if box["absent"]:
        return None
    return centre(box["box_xywh"])


def generate_approach(
    out: str | Path,
    *,
    scenario: str = "simple",
    seed: int = 0,
    seconds: float = 8.0,
    object_name: str | None = None,
    config: ApproachConfig | None = None,
) -> Path:
    """Render one approach recording to ``out`` (``NAME.mcap``, plus ``NAME.gt/``); returns the path."""
    base = config or ApproachConfig()
    cfg = ApproachConfig(
        **{**base.__dict__, "seconds": float(seconds), "object_name": object_name or base.object_name}
    )
    scene = ApproachScene(scenario, seed, cfg)
    out = Path(out)
    write_approach(scene, out)
    log.info("wrote %s (%d frames, %s, %s)", out, scene.n, scenario, scene.object_name)
    return out


def write_approach(scene: ApproachScene, out: Path) -> None:
    """Render every frame of ``scene`` and write it, with its ground truth, to ``out`` (and ``NAME.gt/``)."""
    with SequenceOutput(out, scene.camera) as seq:
        seq.metadata(META_SCENARIO, scene.metadata())
        for k in range(scene.n):
            fr = scene.render(k)
            seq.frame(
                fr.t_ns,
                jpeg=scene.sensor.jpeg(fr.rgb),
                depth_m=fr.depth_m,
                gt_box=fr.gt_box,
                gt_object=fr.gt_object,
                transforms=fr.transforms,
                joints=fr.joints,
                keypoints=fr.keypoints,
            )
