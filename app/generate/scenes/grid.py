"""Scenario family 1, the occlusion paper's grid: participants x 4 poses x 5 objects x 2 heights x 2 depths.

The robot (``dual_arm_humanoid``: TALOS standing in for AIREC) stands at the origin facing +x and sees the
person through a fisheye on its head (the profile's camera frame, a Kannala-Brandt lens). The person
stands facing it, holding the object with both hands on its far (body) half, so large objects hide the
hands and forearms from the robot. Per variation:

- pose (the person's hands mirror the robot's): ``one_side`` (robot right hand on the object's side,
  left hand under it), ``one_side_mirrored`` (left on the side, right under), ``sides`` (both on the
  sides), ``down`` (both under);
- height: the robot's hands at ``low`` (0.92 m) or ``high`` (1.08 m) above the floor;
- depth: the robot's hands ``near`` (0.30 m) or ``far`` (0.40 m) in front of its base.

Ground truth: the 14 arm joints of the profile from position IK (``tol_m`` 2 mm) for a contact-free
two-handed grasp: each robot hand ``clearance_m`` off the object's side (or below its bottom), on the
object's near (robot) half, away from the person's hands. 8 frames per variation with small natural
motion (sway, breathing, object jitter ~1 cm) at 10 Hz; the ground truth is constant within a variation.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.constants import META_SCENARIO
from app.generate.camera_rays import fisheye_camera
from app.generate.keypoints import noisy_keypoints, true_keypoints
from app.generate.noise import Sensor, SensorParams, blur_entity
from app.generate.objects import GRID_OBJECTS, SIZES_M, make_object
from app.generate.output import T0_NS, SequenceOutput, gt_box_from_mask, transform
from app.generate.people import (
    SIDES,
    BodyPose,
    Participant,
    blazepose_points,
    hand_frame,
    person_primitives,
    pose_person,
    rot_z,
    sample_participant,
)
from app.generate.renderer import ENTITY_OBJECT, ENTITY_PERSON, Renderer, inv_rigid
from app.generate.scenes.approach import RenderedFrame, _image_motion, box_centre
from app.generate.scenes.room import make_room
from pipelines.common.errors import HandoverStudioError
from pipelines.common.rotations import quat_xyzw
from pipelines.common.types import JointState

log = logging.getLogger(__name__)

POSES: tuple[str, ...] = ("one_side", "one_side_mirrored", "sides", "down")
HEIGHTS: dict[str, float] = {"low": 0.92, "high": 1.08}
DEPTHS: dict[str, float] = {"near": 0.30, "far": 0.40}
PROFILE = "dual_arm_humanoid"
# grip of the robot's (left, right) hand per pose; the person's hand on the same side of the object mirrors it
GRIPS: dict[str, dict[str, str]] = {
    "one_side": {"left": "down", "right": "side"},
    "one_side_mirrored": {"left": "side", "right": "down"},
    "sides": {"left": "side", "right": "side"},
    "down": {"left": "down", "right": "down"},
}


@dataclass(frozen=True)
class GridConfig:
    frames_per_variation: int = 8
    fps: float = 10.0
    width: int = 640
    height: int = 480
    fov_deg: float = 170.0
    depth: bool = False  # the paper's fisheye is an RGB camera; --depth adds a (fisheye) depth stream
    first_participant: int = 0
    clearance_m: float = 0.045
    only_variations: tuple[int, ...] = ()  # render only these of the 80 (all when empty), in this order
    sensor: SensorParams = field(default_factory=SensorParams)


@dataclass(frozen=True)
class Variation:
    index: int
    pose: str
    object: str
    height: str
    depth: str

    def as_dict(self) -> dict[str, str | int]:
        return {
            "variation": self.index,
            "pose": self.pose,
            "object": self.object,
            "height": self.height,
            "depth": self.depth,
        }


def variations() -> list[Variation]:
    """The 80 variations in a fixed order (pose, object, height, depth)."""
    out: list[Variation] = []
    for p in POSES:
        for o in GRID_OBJECTS:
            for h in HEIGHTS:
                for d in DEPTHS:
                    out.append(Variation(len(out), p, o, h, d))
    return out


# object frame: x = width (world y), y = depth towards the robot (world -x), z = up
R_WORLD_OBJ = rot_z(math.pi / 2)
# the robot's left hand is on the object's +x side (world +y), its right hand on -x
SIDE_SIGN = {"left": 1.0, "right": -1.0}


def object_center(v: Variation, size: np.ndarray) -> np.ndarray:
    """World centre of the object so that the robot's hands fall at the variation's height and depth."""
    w, d, h = size
    grips = GRIPS[v.pose]
    z_hand, x_hand = HEIGHTS[v.height], DEPTHS[v.depth]
    # a hand under the object sets its bottom; with both hands at the sides the centre is at hand height
    z = z_hand if set(grips.values()) == {"side"} else z_hand + h / 2 + 0.045
    return np.array([x_hand + 0.25 * d, 0.0, z])


def robot_hand_targets(
    v: Variation, size: np.ndarray, center: np.ndarray, clearance: float
) -> dict[str, np.ndarray]:
    """World positions of the robot's end effectors for a contact-free grasp of the object's near half."""
    w, d, h = size
    out = {}
    for arm, grip in GRIPS[v.pose].items():
        s = SIDE_SIGN[arm]
        local = (
            np.array([s * (w / 2 + clearance), 0.3 * d, 0.0])
            if grip == "side"
            else np.array([s * w * 0.25, 0.3 * d, -h / 2 - clearance])
        )
        out[arm] = center + R_WORLD_OBJ @ local
    return out


def person_palm_targets(
    v: Variation, size: np.ndarray, R_obj: np.ndarray, p_obj: np.ndarray
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The person's palms on the object's far half, each mirroring the robot hand on its side."""
    w, d, h = size
    out = {}
    for arm, grip in GRIPS[v.pose].items():
        s = SIDE_SIGN[arm]  # object side of this robot arm
        person_side = "left" if s < 0 else "right"  # facing the robot, the person's left is the robot's right
        if grip == "side":
            local = np.array([s * (w / 2 + 0.017), -0.3 * d, 0.0])
            R = hand_frame(R_obj @ np.array([0.0, 1.0, -0.35]), R_obj @ np.array([-s, 0.0, 0.0]))
        else:
            local = np.array([s * w * 0.28, -0.22 * d, -h / 2 - 0.017])
            R = hand_frame(R_obj @ np.array([-0.2 * s, 1.0, 0.0]), R_obj @ np.array([0.0, 0.0, 1.0]))
        out[person_side] = (p_obj + R_obj @ local, R)
    return out


def place_person(p: Participant, palms: dict[str, tuple[np.ndarray, np.ndarray]], min_x: float) -> float:
    """Root x (person faces -x) with the farther wrist at 85% of the arm's reach, not inside the object."""
    reach = p.upper_arm_m + p.forearm_m
    lo, hi = min_x, min_x + 1.5
    for _ in range(25):
        mid = (lo + hi) / 2
        pose = pose_person(p, np.array([mid, 0.0, 0.0]), math.pi, palms)
        dmax = max(
            float(np.linalg.norm(pose.joints[f"{s}_wrist"] - pose.joints[f"{s}_shoulder"])) for s in SIDES
        )
        target_wrist = {s: palms[s][0] - palms[s][1][:, 0] * 0.42 * p.hand_m for s in SIDES}
        dwant = max(float(np.linalg.norm(target_wrist[s] - pose.joints[f"{s}_shoulder"])) for s in SIDES)
        if max(dmax, dwant) < 0.85 * reach:
            lo = mid
        else:
            hi = mid
    return lo


_CANONICAL_Q: dict[tuple[str, float], dict[str, np.ndarray]] = {}


def solve_ground_truth(
    arms: dict[str, Any],
    vs: list[Variation],
    sizes: dict[str, np.ndarray],
    T_world_base: np.ndarray,
    clearance: float,
    q0: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Position IK of both arms for every variation: ``(q per arm (V, 7), targets in the base frame, errors m)``.

    Without ``q0`` the solve starts from home with random restarts; with ``q0`` (per arm, per variation)
    it starts there and falls back to restarts only where it misses the 2 mm tolerance.
    """
    T_base_world = inv_rigid(T_world_base)
    targets: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    for v in vs:
        size = sizes[v.object]
        hands = robot_hand_targets(v, size, object_center(v, size), clearance)
        for arm in ("left", "right"):
            targets[arm].append(T_base_world[:3, :3] @ hands[arm] + T_base_world[:3, 3])
    q: dict[str, np.ndarray] = {}
    err: dict[str, np.ndarray] = {}
    tb = {a: np.stack(t) for a, t in targets.items()}
    for arm in ("left", "right"):
        kin = arms[arm]
        if q0 is None:
            q[arm], err[arm] = kin.ik_batch(tb[arm], kin.home, tol_m=0.002, restarts=6, max_iterations=60)
            continue
        q[arm], err[arm] = kin.ik_batch(tb[arm], q0[arm], tol_m=0.002, restarts=1, max_iterations=40)
        bad = np.flatnonzero(err[arm] > 0.002)
        if len(bad):
            qb, eb = kin.ik_batch(tb[arm][bad], q0[arm][bad], tol_m=0.002, restarts=6, max_iterations=60)
            q[arm][bad], err[arm][bad] = qb, eb
    return q, tb, err


def canonical_q(arms: dict[str, Any], T_world_base: np.ndarray, clearance: float) -> dict[str, np.ndarray]:
    """Solutions for the nominal object sizes: every participant's IK starts from them, so a participant's
    ground truth does not depend on which participants were generated before it in the same process."""
    key = (str(arms["left"].profile.name), clearance)
    if key not in _CANONICAL_Q:
        sizes = {n: np.asarray(SIZES_M[n], float) for n in GRID_OBJECTS}
        _CANONICAL_Q[key] = solve_ground_truth(arms, variations(), sizes, T_world_base, clearance)[0]
    return _CANONICAL_Q[key]


class GridScene:
    """One participant's 80 variations: IK ground truth and the static background done up front;
    :meth:`render` draws frame ``f`` of variation ``v`` (any order, same result)."""

    def __init__(self, index: int, seed: int = 0, config: GridConfig | None = None) -> None:
        import cv2

        from robots.kinematics import ArmKinematics
        from robots.profiles import get_profile
        from robots.urdf import T_base_camera

        cv2.setNumThreads(1)
        self.cfg = cfg = config or GridConfig()
        self.index, self.seed = index, seed
        rng = np.random.default_rng([seed, index, 1])
        self.person = sample_participant(rng, index)
        self.objects = {name: make_object(name, rng) for name in GRID_OBJECTS}
        self.profile = profile = get_profile(PROFILE)
        arms = {a: ArmKinematics(profile, a) for a in ("left", "right")}
        names = tuple(arms["left"].joint_names) + tuple(arms["right"].joint_names)
        order = [names.index(j) for j in profile.predicted_joints]
        self.variations = vs = variations()
        q0 = canonical_q(arms, profile.T_world_base, cfg.clearance_m)
        sizes = {n: o.size_m for n, o in self.objects.items()}
        q_arm, self.hand_targets_base, err = solve_ground_truth(
            arms, vs, sizes, profile.T_world_base, cfg.clearance_m, q0
        )
        self.Q = np.concatenate([q_arm["left"], q_arm["right"]], axis=1)[:, order]
        self.ik_error_m = err
        self.worst_ik_error_m = max(float(e.max()) for e in err.values())
        if self.worst_ik_error_m > 0.01:
            log.warning("participant %d: IK error up to %.1f mm", index, self.worst_ik_error_m * 1000)
        self.T_base_cam = T_base_camera(profile)
        self.Tcw = inv_rigid(profile.T_world_base @ self.T_base_cam)
        self.camera = fisheye_camera(cfg.width, cfg.height, cfg.fov_deg, frame_id=profile.camera_link)
        room, light = make_room(rng, x_min=-1.2, x_max=3.6)
        self.renderer = Renderer(self.camera, light=light)
        self.bg = self.renderer.render(room, self.Tcw)
        self.sensor = Sensor(cfg.width, cfg.height, seed * 1000 + index, cfg.sensor)
        self.stance: dict[int, float] = {}

    def metadata(self) -> dict[str, str]:
        cfg = self.cfg
        return {
            "family": "grid",
            "seed": str(self.seed),
            "frames_per_variation": str(cfg.frames_per_variation),
            "fps": f"{cfg.fps:g}",
            "robot_profile": PROFILE,
            "poses": ",".join(POSES),
            "objects": ",".join(GRID_OBJECTS),
            "heights": json.dumps(HEIGHTS),
            "depths": json.dumps(DEPTHS),
            "ik_max_error_mm": f"{self.worst_ik_error_m * 1000:.2f}",
            "variations": json.dumps([v.as_dict() for v in self.variations]),
            **self.person.as_metadata(),
        }

    def gt_joints(self, v: Variation) -> JointState:
        return JointState(tuple(self.profile.predicted_joints), self.Q[v.index])

    def _object_pose(self, v: Variation, f: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        phase = np.random.default_rng([self.seed, self.index, v.index, 2]).uniform(0, 2 * np.pi, 6)
        tt = f / self.cfg.fps
        c0 = object_center(v, self.objects[v.object].size_m)
        R_obj = rot_z(0.03 * math.sin(2 * math.pi * 0.3 * tt + phase[3])) @ R_WORLD_OBJ
        return R_obj, c0 + 0.008 * np.sin(2 * np.pi * 0.4 * tt + phase[:3]), phase

    def pose(self, v: Variation, f: int) -> BodyPose:
        obj = self.objects[v.object]
        if v.index not in self.stance:  # the stance for this variation, from the unperturbed object
            c0 = object_center(v, obj.size_m)
            palms0 = person_palm_targets(v, obj.size_m, R_WORLD_OBJ, c0)
            min_x = c0[0] + obj.size_m[1] / 2 + self.person.chest_depth_m / 2 + 0.05
            self.stance[v.index] = place_person(self.person, palms0, min_x)
        R_obj, p_obj, phase = self._object_pose(v, f)
        tt = f / self.cfg.fps
        return pose_person(
            self.person,
            np.array([self.stance[v.index], 0.0, 0.0]),
            math.pi,
            person_palm_targets(v, obj.size_m, R_obj, p_obj),
            sway_m=0.01 * np.sin(2 * np.pi * 0.25 * tt + phase[3:6]),
            head_yaw_rad=0.05 * math.sin(2 * math.pi * 0.2 * tt + phase[4]),
            lean_rad=0.05,
        )

    def render(self, v: Variation, f: int) -> RenderedFrame:
        cfg, cam, Tcw = self.cfg, self.camera, self.Tcw
        obj = self.objects[v.object]
        R_obj, p_obj, _ = self._object_pose(v, f)
        pose = self.pose(v, f)
        prims = person_primitives(self.person, pose) + obj.primitives(R_obj, p_obj)
        layer = self.renderer.render(prims, Tcw, self.bg, silhouette_entities=(ENTITY_OBJECT,))
        feet = (pose.joints["left_ankle"] + pose.joints["right_ankle"]) / 2
        self.renderer.floor_shadow(layer, Tcw, feet[:2], np.array([0.28, 0.32]))
        if f > 0:
            prev_pose = self.pose(v, f - 1)
            _, p_prev, _ = self._object_pose(v, f - 1)
            for ent, now, before in (
                (ENTITY_OBJECT, p_obj, p_prev),
                (ENTITY_PERSON, pose.joints["chest"], prev_pose.joints["chest"]),
            ):
                dv = _image_motion(cam, Tcw, Tcw, now, before) * cfg.sensor.exposure_fraction
                blur_entity(layer.color, layer.entity == ent, self.bg.color, float(dv[0]), float(dv[1]))
        frame = v.index * cfg.frames_per_variation + f
        rgb = self.sensor.color(layer.color, frame)
        box = gt_box_from_mask(layer.entity == ENTITY_OBJECT, layer.silhouettes[ENTITY_OBJECT])
        truth = true_keypoints(cam, layer, blazepose_points(self.person, pose), Tcw)
        kp_rng = np.random.default_rng([self.seed, self.index, frame, 3])
        kp = noisy_keypoints(truth, kp_rng, object_center_px=box_centre(box))
        p_cam = Tcw[:3, :3] @ p_obj + Tcw[:3, 3]
        gt_obj = {
            "frame_id": cam.frame_id,
            "position_m": [round(float(x), 5) for x in p_cam],
            "rotation_xyzw": [round(float(x), 6) for x in quat_xyzw(Tcw[:3, :3] @ R_obj)],
            "size_m": [round(float(x), 4) for x in obj.size_m],
            "name": v.object,
            "position_world_m": [round(float(x), 5) for x in p_obj],
            **v.as_dict(),
        }
        depth = self.sensor.depth(layer.depth, frame) if cfg.depth else np.zeros((0, 0), np.float32)
        tfs = [
            transform("world", "base_link", self.profile.T_world_base),
            transform("base_link", cam.frame_id, self.T_base_cam),
        ]
        t_ns = T0_NS + int(round(frame / cfg.fps * 1e9))
        return RenderedFrame(t_ns, rgb, depth, layer, box, gt_obj, kp, self.gt_joints(v), tfs)


def generate_participant(path: Path, index: int, seed: int, cfg: GridConfig) -> Path:
    """Render the 80 variations of participant ``index`` into one recording at ``path``."""
    scene = GridScene(index, seed, cfg)
    rows = ["frame,variation,participant,pose,object,height,depth"]
    frame = 0
    with SequenceOutput(path, scene.camera, gt_joint_names=tuple(scene.profile.predicted_joints)) as seq:
        seq.metadata(META_SCENARIO, scene.metadata())
        chosen = (
            [scene.variations[i] for i in cfg.only_variations] if cfg.only_variations else scene.variations
        )
        for v in chosen:
            for f in range(cfg.frames_per_variation):
                fr = scene.render(v, f)
                # the running frame count (= the render's own time for the whole grid) keeps a selection
                # of variations contiguous in time
                seq.frame(
                    T0_NS + int(round(frame / cfg.fps * 1e9)),
                    jpeg=scene.sensor.jpeg(fr.rgb),
                    depth_m=fr.depth_m if cfg.depth else None,
                    gt_box=fr.gt_box,
                    gt_object=fr.gt_object,
                    transforms=fr.transforms,
                    keypoints=fr.keypoints,
                    gt_joints=fr.joints,
                )
                rows.append(f"{frame},{v.index},p{index:02d},{v.pose},{v.object},{v.height},{v.depth}")
                frame += 1
    (path.with_suffix(".gt") / "attributes.csv").write_text("\n".join(rows) + "\n")
    return path


def generate_grid(
    out_dir: str | Path, *, participants: int = 15, seed: int = 0, config: GridConfig | None = None
) -> list[Path]:
    """Render ``participants`` recordings ``participant_NN.mcap`` (80 variations x 8 frames each) into ``out_dir``."""
    cfg = config or GridConfig()
    if participants <= 0:
        raise HandoverStudioError(f"grid: --participants must be positive, got {participants}")
    if cfg.frames_per_variation <= 0:
        raise HandoverStudioError(f"grid: --frames must be positive, got {cfg.frames_per_variation}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(cfg.first_participant, cfg.first_participant + participants):
        p = generate_participant(out / f"participant_{i:02d}.mcap", i, seed, cfg)
        log.info("wrote %s", p)
        paths.append(p)
    return paths
