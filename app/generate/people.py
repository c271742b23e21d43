"""A person built from shaded primitives, posed so that both hands hold an object in front of the body.

A :class:`Participant` fixes the body dimensions (height, shoulder width, limb lengths) and colours.
:func:`pose_person` places the skeleton: standing at ``root`` facing ``yaw``, each hand at a target
palm pose, arms solved by analytic two-bone IK with the elbow swung down and out. :func:`person_primitives`
turns the skeleton into capsules / ellipsoids / boxes and :func:`blazepose_points` gives the 33
BlazePose landmarks in 3D (all on or inside the body's surface, so a visible one projects onto the body).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.generate.renderer import ENTITY_PERSON, Primitive
from pipelines.common.types import BLAZEPOSE_33

PART_HEAD, PART_TORSO, PART_UPPER_ARM, PART_FOREARM, PART_HAND, PART_LEG = 1, 2, 3, 4, 5, 6
SIDES = ("left", "right")

SKIN_TONES = [
    (0.93, 0.76, 0.64),
    (0.85, 0.64, 0.5),
    (0.72, 0.52, 0.38),
    (0.55, 0.38, 0.26),
    (0.4, 0.27, 0.18),
]
SHIRTS = [
    (0.2, 0.3, 0.55),
    (0.7, 0.15, 0.15),
    (0.2, 0.5, 0.3),
    (0.85, 0.85, 0.82),
    (0.3, 0.3, 0.32),
    (0.85, 0.6, 0.2),
    (0.45, 0.3, 0.55),
]
TROUSERS = [(0.15, 0.18, 0.3), (0.2, 0.2, 0.2), (0.4, 0.33, 0.25), (0.35, 0.4, 0.5)]
HAIR = [(0.08, 0.06, 0.05), (0.3, 0.2, 0.1), (0.55, 0.42, 0.25), (0.5, 0.5, 0.5)]


@dataclass(frozen=True)
class Participant:
    """Body dimensions (m) and colours (RGB 0..1) of one synthetic participant."""

    index: int
    height_m: float
    shoulder_width_m: float  # between the shoulder joints
    upper_arm_m: float
    forearm_m: float
    hand_m: float
    hip_width_m: float
    chest_depth_m: float
    skin: tuple[float, float, float]
    shirt: tuple[float, float, float]
    trousers: tuple[float, float, float]
    hair: tuple[float, float, float]
    long_sleeves: bool

    def as_metadata(self) -> dict[str, str]:
        return {
            "participant": f"p{self.index:02d}",
            "height_m": f"{self.height_m:.3f}",
            "shoulder_width_m": f"{self.shoulder_width_m:.3f}",
            "upper_arm_m": f"{self.upper_arm_m:.3f}",
            "forearm_m": f"{self.forearm_m:.3f}",
        }


def sample_participant(rng: np.random.Generator, index: int) -> Participant:
    """Anthropometric proportions (Drillis & Contini segment ratios) with per-person variation."""
    H = float(rng.uniform(1.55, 1.92))
    v = lambda s: float(rng.normal(1.0, s))  # noqa: E731
    return Participant(
        index=index,
        height_m=H,
        shoulder_width_m=0.215 * H * v(0.05),
        upper_arm_m=0.186 * H * v(0.04),
        forearm_m=0.146 * H * v(0.04),
        hand_m=0.108 * H * v(0.03),
        hip_width_m=0.105 * H * v(0.05),
        chest_depth_m=0.125 * H * v(0.06),
        skin=SKIN_TONES[int(rng.integers(len(SKIN_TONES)))],
        shirt=SHIRTS[int(rng.integers(len(SHIRTS)))],
        trousers=TROUSERS[int(rng.integers(len(TROUSERS)))],
        hair=HAIR[int(rng.integers(len(HAIR)))],
        long_sleeves=bool(rng.random() < 0.6),
    )


@dataclass
class BodyPose:
    """World positions of the skeleton's joints and the frames of head and hands."""

    joints: dict[str, np.ndarray]
    R_world_person: np.ndarray
    R_head: np.ndarray
    R_hand: dict[str, np.ndarray] = field(default_factory=dict)  # columns: fingers, thumb side, palm normal
    curl: dict[str, float] = field(default_factory=dict)  # finger curl towards the palm's side (rad)


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def two_bone_ik(
    shoulder: np.ndarray, target: np.ndarray, l1: float, l2: float, hint: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist positions reaching ``target`` (clamped to the reach), elbow bent towards ``hint``."""
    d_vec = target - shoulder
    d = float(np.linalg.norm(d_vec))
    u = d_vec / max(d, 1e-9)
    d_c = float(np.clip(d, abs(l1 - l2) + 1e-3, l1 + l2 - 1e-4))
    cos_a = (l1 * l1 + d_c * d_c - l2 * l2) / (2 * l1 * d_c)
    a = float(np.arccos(np.clip(cos_a, -1.0, 1.0)))
    v = hint - (hint @ u) * u
    if np.linalg.norm(v) < 1e-6:
        v = np.cross(u, [0.0, 0.0, 1.0])
    v /= np.linalg.norm(v)
    elbow = shoulder + l1 * (np.cos(a) * u + np.sin(a) * v)
    wrist = shoulder + d_c * u
    return elbow, wrist


def pose_person(
    p: Participant,
    root: np.ndarray,
    yaw: float,
    palm_targets: dict[str, tuple[np.ndarray, np.ndarray]],
    *,
    lean_rad: float = 0.0,
    head_yaw_rad: float = 0.0,
    head_pitch_rad: float = 0.15,
    sway_m: np.ndarray | None = None,
    finger_curl: dict[str, float] | None = None,
) -> BodyPose:
    """Skeleton for ``p`` standing at ``root`` (floor point, world) facing ``yaw``; ``palm_targets[side]`` =
    (palm centre, ``R_hand`` with columns fingers / thumb side / palm normal) in the world."""
    H = p.height_m
    Rw = rot_z(yaw)
    root = np.asarray(root, float)
    sway = np.zeros(3) if sway_m is None else np.asarray(sway_m, float)
    R_up = Rw @ rot_y(lean_rad)  # upper body leans forward about the hips

    def L(x: float, y: float, z: float) -> np.ndarray:  # person-local -> world (legs / pelvis)
        return Rw @ np.array([x, y, z]) + root

    hip_z = 0.53 * H
    pelvis = L(0.0, 0.0, hip_z) + sway * 0.3

    def U(x: float, y: float, z: float) -> np.ndarray:  # relative to the pelvis, leaning
        return R_up @ np.array([x, y, z]) + pelvis + sway

    j: dict[str, np.ndarray] = {"pelvis": pelvis}
    sw = p.shoulder_width_m / 2
    j["neck"] = U(0.0, 0.0, 0.30 * H)
    j["head"] = U(0.01 * H, 0.0, 0.40 * H)
    j["chest"] = U(0.0, 0.0, 0.19 * H)
    j["abdomen"] = U(0.0, 0.0, 0.07 * H)
    R_hands: dict[str, np.ndarray] = {}
    for side, s in (("left", 1.0), ("right", -1.0)):
        sh = U(0.0, s * sw, 0.288 * H)
        j[f"{side}_shoulder"] = sh
        palm, Rh = palm_targets[side]
        wrist_target = np.asarray(palm, float) - Rh[:, 0] * (0.42 * p.hand_m)
        hint = Rw @ np.array([-0.35, s * 0.45, -1.0])
        elbow, wrist = two_bone_ik(sh, wrist_target, p.upper_arm_m, p.forearm_m, hint)
        j[f"{side}_elbow"], j[f"{side}_wrist"] = elbow, wrist
        j[f"{side}_palm"] = wrist + Rh[:, 0] * (0.42 * p.hand_m)
        R_hands[side] = Rh
        hip = L(0.0, s * p.hip_width_m / 2, hip_z) + sway * 0.3
        j[f"{side}_hip"] = hip
        j[f"{side}_knee"] = L(0.015 * H, s * p.hip_width_m / 2 * 0.95, 0.285 * H)
        j[f"{side}_ankle"] = L(0.0, s * p.hip_width_m / 2 * 0.9, 0.045 * H)
    R_head = R_up @ rot_z(head_yaw_rad) @ rot_y(head_pitch_rad)
    curl = {side: 0.35 for side in SIDES} | (finger_curl or {})
    return BodyPose(j, Rw, R_head, R_hands, curl)


def person_primitives(p: Participant, pose: BodyPose) -> list[Primitive]:
    """The body as ~22 primitives (entity person; parts head/torso/upper arm/forearm/hand/leg)."""
    H = p.height_m
    j = pose.joints
    Rw = pose.R_world_person
    skin = np.asarray(p.skin, np.float32)
    shirt = np.asarray(p.shirt, np.float32)
    trousers = np.asarray(p.trousers, np.float32)
    hair = np.asarray(p.hair, np.float32)
    R_up = pose.R_head @ rot_y(-0.15)  # torso orientation without the head pitch (close enough)
    prims: list[Primitive] = []

    def cap(a: np.ndarray, b: np.ndarray, r: float, col: np.ndarray, part: int) -> None:
        prims.append(
            Primitive("capsule", col, a=a, b=b, size=np.array([r, 0.0, 0.0]), entity=ENTITY_PERSON, part=part)
        )

    def ell(
        c: np.ndarray,
        R: np.ndarray,
        radii: tuple[float, float, float],
        col: np.ndarray,
        part: int,
        spec: float = 0.0,
    ) -> None:
        prims.append(
            Primitive(
                "ellipsoid",
                col,
                center=c,
                R=R,
                size=np.array(radii),
                entity=ENTITY_PERSON,
                part=part,
                specular=spec,
            )
        )

    cd = p.chest_depth_m / 2
    sw = p.shoulder_width_m / 2
    # head, hair, nose
    hc = j["head"]
    hr = (0.055 * H, 0.043 * H, 0.066 * H)
    ell(hc, pose.R_head, hr, skin, PART_HEAD, 0.05)
    ell(
        hc + pose.R_head @ np.array([-0.012 * H, 0.0, 0.012 * H]),
        pose.R_head,
        (hr[0] * 1.03, hr[1] * 1.06, hr[2] * 0.92),
        hair,
        PART_HEAD,
    )
    ell(
        hc + pose.R_head @ np.array([hr[0] * 0.95, 0.0, -0.1 * hr[2]]),
        pose.R_head,
        (0.012, 0.008, 0.016),
        skin * 0.95,
        PART_HEAD,
    )
    # neck, torso, pelvis
    cap(j["neck"], hc - pose.R_head @ np.array([0.0, 0.0, hr[2] * 0.6]), 0.028 * H * 0.75, skin, PART_HEAD)
    cap(j["left_shoulder"], j["right_shoulder"], 0.032 * H, shirt, PART_TORSO)  # the shoulder girdle
    ell(j["chest"], R_up, (cd, sw * 0.98, 0.12 * H), shirt, PART_TORSO)
    # a flat-sided core gives the trunk a human, not a ball-shaped, outline
    core = j["pelvis"] + R_up @ np.array([0.0, 0.0, 0.17 * H])
    prims.append(
        Primitive(
            "box",
            shirt,
            center=core,
            R=R_up,
            size=np.array([cd * 0.78, sw * 0.86, 0.12 * H]),
            entity=ENTITY_PERSON,
            part=PART_TORSO,
        )
    )
    ell(j["abdomen"], R_up, (cd * 0.95, sw * 0.9, 0.1 * H), shirt, PART_TORSO)
    ell(
        j["pelvis"] + Rw @ np.array([0.0, 0.0, 0.01 * H]),
        Rw,
        (cd * 0.95, p.hip_width_m * 0.85, 0.06 * H),
        trousers,
        PART_LEG,
    )
    for side in SIDES:
        sh, el, wr = j[f"{side}_shoulder"], j[f"{side}_elbow"], j[f"{side}_wrist"]
        cap(sh, el, 0.026 * H * 0.85, shirt, PART_UPPER_ARM)
        fore_col = shirt if p.long_sleeves else skin
        cap(el, wr, 0.021 * H * 0.85, fore_col, PART_FOREARM)
        palm_c, Rh = j[f"{side}_palm"], pose.R_hand[side]
        ell(palm_c, Rh, (0.046, 0.04, 0.016), skin, PART_HAND)
        Rf = Rh @ rot_y(-pose.curl.get(side, 0.35))  # fingers curl towards the palm's side
        ell(finger_center(pose, side), Rf, (0.045, 0.037, 0.012), skin, PART_HAND)
        hip, knee, ankle = j[f"{side}_hip"], j[f"{side}_knee"], j[f"{side}_ankle"]
        cap(hip, knee, 0.034 * H, trousers, PART_LEG)
        cap(knee, ankle, 0.026 * H, trousers, PART_LEG)
        foot_c = ankle + Rw @ np.array([0.045, 0.0, -0.03 * H * 0.6])
        prims.append(
            Primitive(
                "box",
                np.array([0.12, 0.1, 0.09], np.float32),
                center=foot_c,
                R=Rw,
                size=np.array([0.13, 0.045, 0.03]),
                entity=ENTITY_PERSON,
                part=PART_LEG,
            )
        )
    return prims


def finger_center(pose: BodyPose, side: str) -> np.ndarray:
    """Centre of the fingers' ellipsoid: beyond the palm, curled a little towards the palm's side."""
    R = pose.R_hand[side]
    c = pose.curl.get(side, 0.35)
    # the fingers hinge at the palm's far edge (0.04 m out) and reach 0.045 m further along their own axis
    Rf = R @ rot_y(-c)
    return pose.joints[f"{side}_palm"] + R[:, 0] * 0.036 + Rf[:, 0] * 0.04 + R[:, 2] * 0.006


def blazepose_points(p: Participant, pose: BodyPose) -> np.ndarray:
    """``(33, 3)`` world positions of the BlazePose landmarks, in :data:`BLAZEPOSE_33` order."""
    H = p.height_m
    j = pose.joints
    Rh = pose.R_head
    hr = np.array([0.055 * H, 0.043 * H, 0.066 * H])
    hc = j["head"]

    def head(x: float, y: float, z: float) -> np.ndarray:  # on the ellipsoid surface, slightly inside
        d = np.array([x, y, z]) / np.linalg.norm([x, y, z])
        return hc + Rh @ (0.93 * hr * d)

    Rw = pose.R_world_person
    pts: dict[str, np.ndarray] = {"nose": head(1.0, 0.0, -0.1)}
    for side, s in (("left", 1.0), ("right", -1.0)):
        pts[f"{side}_eye_inner"] = head(1.0, s * 0.18, 0.12)
        pts[f"{side}_eye"] = head(1.0, s * 0.33, 0.12)
        pts[f"{side}_eye_outer"] = head(1.0, s * 0.48, 0.12)
        pts[f"{side}_ear"] = head(0.0, s * 1.0, 0.05)
        pts[f"mouth_{side}"] = head(1.0, s * 0.25, -0.45)
        pts[f"{side}_shoulder"] = j[f"{side}_shoulder"]
        pts[f"{side}_elbow"] = j[f"{side}_elbow"]
        pts[f"{side}_wrist"] = j[f"{side}_wrist"]
        R = pose.R_hand[side]
        fc = finger_center(pose, side)
        Rf = R @ rot_y(-pose.curl.get(side, 0.35))
        pts[f"{side}_index"] = fc + Rf[:, 0] * 0.025 + Rf[:, 1] * 0.018
        pts[f"{side}_pinky"] = fc + Rf[:, 0] * 0.01 - Rf[:, 1] * 0.024
        pts[f"{side}_thumb"] = j[f"{side}_palm"] + R[:, 1] * 0.032
        pts[f"{side}_hip"] = j[f"{side}_hip"]
        pts[f"{side}_knee"] = j[f"{side}_knee"]
        pts[f"{side}_ankle"] = j[f"{side}_ankle"]
        pts[f"{side}_heel"] = j[f"{side}_ankle"] + Rw @ np.array([-0.06, 0.0, -0.03 * H * 0.6])
        pts[f"{side}_foot_index"] = j[f"{side}_ankle"] + Rw @ np.array([0.15, 0.0, -0.03 * H * 0.6])
    return np.stack([pts[n] for n in BLAZEPOSE_33])


def hand_frame(fingers: np.ndarray, palm_normal: np.ndarray) -> np.ndarray:
    """``R_hand`` with columns (fingers, thumb side, palm normal), orthonormalised from two directions."""
    z = np.asarray(palm_normal, float)
    z = z / np.linalg.norm(z)
    x = np.asarray(fingers, float) - (np.asarray(fingers, float) @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)
