"""A person built from shaded primitives, posed so that both hands hold an object in front of the body.

A :class:`Participant` fixes the body dimensions (height, shoulder width, limb lengths) and colours.
:func:`pose_person` places the skeleton: standing at ``root`` facing ``yaw``, each hand at a target
palm pose, arms solved by analytic two-bone IK with the elbow swung down and out. :func:`person_primitives`
turns the skeleton into capsules / ellipsoids / boxes and :func:`blazepose_points` gives the 33
BlazePose landmarks in 3D (all on or inside the body's surface, so a visible one projects onto the body).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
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


EYES = [(0.25, 0.15, 0.08), (0.12, 0.08, 0.05), (0.3, 0.42, 0.55), (0.35, 0.4, 0.25)]
LIPS = (0.8, 0.36, 0.36)


@dataclass(frozen=True)
class Looks:
    """What a participant looks like beyond :class:`Participant`'s colours: drawn from the participant's
    own seeded rng (never the scene's stream, so adding looks left every scene's other draws as they were)."""

    eyes: tuple[float, float, float]
    hair_style: str  # "short", "long" or "cropped" (no volume: the hair line only)
    stripes: bool  # a striped shirt
    beard: bool


def participant_looks(p: Participant) -> Looks:
    rng = np.random.default_rng([p.index, int(round(p.height_m * 1e6)), 17])
    u = rng.random(5)  # u[2] is spare (it chose a collar, which looked like a ring and was dropped)
    return Looks(
        eyes=EYES[int(u[0] * len(EYES)) % len(EYES)],
        hair_style=("short", "long", "cropped")[0 if u[1] < 0.55 else (1 if u[1] < 0.85 else 2)],
        stripes=bool(u[3] < 0.3),
        beard=bool(u[4] < 0.15),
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
    """The body as ~30 primitives (entity person; parts head/torso/upper arm/forearm/hand/leg): a textured
    head (:func:`face_texture`) with hair, nose and ears, neck, shoulder girdle, chest, abdomen, pelvis,
    sleeved or bare arms, palms, fingers and thumbs, legs and feet."""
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
        tex: np.ndarray | None = None,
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
                texture=tex,
                tex_px_per_m=SHIRT_PPM,
            )
        )

    cd = p.chest_depth_m / 2
    sw = p.shoulder_width_m / 2
    looks = participant_looks(p)
    # head (its colour is the face texture: skin, eyes, brows, lips, hair line), hair volume, nose, ears
    hc = j["head"]
    hr = head_radii(H)
    Rh = pose.R_head
    face_tex, face_ppm = face_texture(p)
    prims.append(
        Primitive(
            "ellipsoid",
            np.ones(3, np.float32),
            center=hc,
            R=Rh,
            size=np.array(hr),
            entity=ENTITY_PERSON,
            part=PART_HEAD,
            specular=0.04,
            texture=face_tex,
            tex_px_per_m=face_ppm,
        )
    )
    if looks.hair_style != "cropped":
        ell(
            hc + Rh @ np.array([-0.014 * H, 0.0, 0.013 * H]),
            Rh,
            (hr[0] * 1.02, hr[1] * 1.07, hr[2] * 0.9),
            hair,
            PART_HEAD,
        )
    if looks.hair_style == "long":  # falls behind the neck to the shoulders
        ell(
            hc + Rh @ np.array([-0.5 * hr[0], 0.0, -0.7 * hr[2]]),
            Rh,
            (0.05, hr[1] * 1.05, 0.12),
            hair,
            PART_HEAD,
        )
    nose_tip = head_point(hc, Rh, hr, *FACE_DIRECTIONS["nose"])
    ell(nose_tip - Rh @ np.array([0.013, 0.0, -0.008]), Rh, (0.016, 0.011, 0.024), skin * 0.97, PART_HEAD)
    for s in (1.0, -1.0):
        ear = head_point(hc, Rh, hr, *FACE_DIRECTIONS["ear"], side=s)
        ell(ear, Rh, (0.013, 0.009, 0.029), skin * 0.92, PART_HEAD)
    # neck, torso, pelvis
    neck_r = 0.029 * H
    cap(j["neck"], hc - Rh @ np.array([0.15 * hr[0], 0.0, hr[2] * 0.55]), neck_r, skin, PART_HEAD)
    shirt_tex = shirt_texture(p)
    # the shoulder girdle, below the joints enough to leave the neck in view above it; a chest and an
    # abdomen of smooth ellipsoids (a flat-fronted box in the trunk made BlazePose's detector miss the
    # person: 8 of 60 grid frames found against 17 without it)
    drop = R_up @ np.array([0.0, 0.0, -0.008 * H])
    cap(j["left_shoulder"] + drop, j["right_shoulder"] + drop, 0.027 * H, shirt, PART_TORSO)
    ell(j["chest"], R_up, (cd, sw * 1.0, 0.12 * H), shirt, PART_TORSO, tex=shirt_tex)
    ell(j["abdomen"], R_up, (cd * 0.92, sw * 0.86, 0.12 * H), shirt, PART_TORSO, tex=shirt_tex)
    ell(
        j["pelvis"] + Rw @ np.array([0.0, 0.0, 0.01 * H]),
        Rw,
        (cd * 0.95, p.hip_width_m * 0.85, 0.06 * H),
        trousers,
        PART_LEG,
    )
    for side in SIDES:
        sh, el, wr = j[f"{side}_shoulder"], j[f"{side}_elbow"], j[f"{side}_wrist"]
        cap(sh, el, 0.027 * H, shirt, PART_UPPER_ARM)
        if p.long_sleeves:
            cap(el, wr, 0.021 * H, shirt, PART_FOREARM)
            cap(wr - (wr - el) * 0.08, wr, 0.0215 * H, shirt * 0.85, PART_FOREARM)  # the cuff
        else:
            sleeve_end = sh + (el - sh) * 0.55
            cap(sh, sleeve_end, 0.03 * H, shirt, PART_UPPER_ARM)  # a short sleeve over the upper arm
            cap(sleeve_end, el, 0.024 * H, skin, PART_UPPER_ARM)
            cap(el, wr, 0.019 * H, skin, PART_FOREARM)
        palm_c, Rhd = j[f"{side}_palm"], pose.R_hand[side]
        ell(palm_c, Rhd, (0.046, 0.04, 0.016), skin, PART_HAND)
        Rf = Rhd @ rot_y(-pose.curl.get(side, 0.35))  # fingers curl towards the palm's side
        ell(finger_center(pose, side), Rf, (0.045, 0.037, 0.012), skin, PART_HAND)
        base, tip = thumb_segment(pose, side)
        cap(base, tip, 0.0105, skin * 0.97, PART_HAND)
        hip, knee, ankle = j[f"{side}_hip"], j[f"{side}_knee"], j[f"{side}_ankle"]
        cap(hip, knee, 0.039 * H, trousers, PART_LEG)
        cap(knee, ankle, 0.029 * H, trousers, PART_LEG)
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


SHIRT_PPM = 256.0
FACE_PPM = 900.0
SOCKET_SHADE = 0.4
HEAD_SCALE = 1.0
EYE_OPEN = 0.45
SCLERA = (0.93, 0.92, 0.9)
# face landmarks as directions from the head's centre (head frame: x forward, y left, z up; y is mirrored
# for the right side); the face texture paints the eyes, mouth and brows exactly where these land
FACE_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "nose": (1.0, 0.0, -0.16),
    "eye_inner": (1.0, 0.16, 0.08),
    "eye": (1.0, 0.4, 0.08),
    "eye_outer": (1.0, 0.66, 0.08),
    "ear": (0.0, 1.0, 0.02),
    "mouth": (1.0, 0.32, -0.52),
}


def head_radii(height_m: float) -> tuple[float, float, float]:
    """Half depth, half width and half height of the head ellipsoid."""
    k = HEAD_SCALE * height_m
    return 0.055 * k, 0.044 * k, 0.066 * k


def _on_head(hr: tuple[float, float, float] | np.ndarray, x: float, y: float, z: float) -> np.ndarray:
    """Head-frame point 93 % of the way from the centre to the surface along direction (x, y, z)."""
    d = np.array([x, y, z]) / np.linalg.norm([x, y, z])
    return 0.93 * np.asarray(hr) * d


def head_point(
    hc: np.ndarray,
    R_head: np.ndarray,
    hr: tuple[float, float, float],
    x: float,
    y: float,
    z: float,
    *,
    side: float = 1.0,
) -> np.ndarray:
    return hc + R_head @ _on_head(hr, x, side * y, z)


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


@lru_cache(maxsize=64)
def face_texture(p: Participant) -> tuple[np.ndarray, float]:
    """The head ellipsoid's colour (absolute RGB: the primitive's own colour is white) and its px/m.

    The kernel maps a hit on an ellipsoid to ``u = atan2(y, x) * rx`` (x forward) and ``v = z`` (head
    frame), both wrapping; each texel is placed back on the ellipsoid and coloured by its 3D distance to
    the face's features, which sit on the :data:`FACE_DIRECTIONS` landmarks (so the truth and the image
    agree): eyes (sclera, iris, pupil, lid), brows, the socket's shade, lips, nostrils, the hair line
    (by :func:`participant_looks`' style), a beard for some, and a little skin mottling.
    """
    looks = participant_looks(p)
    hr = np.array(head_radii(p.height_m))
    sx, sy, sz = hr
    ppm = FACE_PPM
    tw = int(round(2 * np.pi * sx * ppm))
    th = 2 * int(np.ceil(sz * ppm)) + 2
    c = np.arange(tw, dtype=np.float64)
    r = np.arange(th, dtype=np.float64)
    theta = np.where(c < tw / 2, c + 0.5, c - tw + 0.5) / (sx * ppm)
    lz = np.where(r < th / 2, r + 0.5, r - th + 0.5) / ppm
    th_g, lz_g = np.meshgrid(theta, lz)
    lz_c = np.clip(lz_g, -sz, sz)
    ring = np.sqrt(np.maximum(0.0, 1.0 - (lz_c / sz) ** 2))
    t = ring / np.sqrt((np.cos(th_g) / sx) ** 2 + (np.sin(th_g) / sy) ** 2)
    P = np.stack([t * np.cos(th_g), t * np.sin(th_g), lz_c], axis=-1)  # texel centres on the head (m)

    def surf(x: float, y: float, z: float) -> np.ndarray:
        """The surface point the texture maps to the landmark's own (angle, height): the one painted."""
        q = _on_head(hr, x, y, z)
        a = math.atan2(q[1], q[0])
        ring_q = math.sqrt(max(0.0, 1.0 - (q[2] / sz) ** 2))
        rq = ring_q / math.sqrt((math.cos(a) / sx) ** 2 + (math.sin(a) / sy) ** 2)
        return np.array([rq * math.cos(a), rq * math.sin(a), q[2]])

    rng = np.random.default_rng([p.index, int(round(p.height_m * 1e6)), 18])
    skin = np.asarray(p.skin, np.float64)
    hair = np.asarray(p.hair, np.float64)
    mottle = cv2.GaussianBlur(rng.standard_normal((th, tw)), (0, 0), 3.0) * 0.25
    col = skin[None, None, :] * (1.0 + 0.04 * mottle[..., None])
    absz = np.abs(th_g)

    def blend(mask: np.ndarray, colour: np.ndarray | tuple[float, float, float], a: float = 1.0) -> None:
        w = np.clip(mask, 0.0, 1.0)[..., None] * a
        col[:] = col * (1.0 - w) + np.asarray(colour, np.float64) * w

    def soft(d: np.ndarray, r0: float, edge: float = 0.0015) -> np.ndarray:
        return 1.0 - _smoothstep(r0 - edge, r0 + edge, d)

    brow_col = hair * 0.8
    for s_ in (1.0, -1.0):
        e = surf(*FACE_DIRECTIONS["eye"][:1], s_ * FACE_DIRECTIONS["eye"][1], FACE_DIRECTIONS["eye"][2])
        ei = surf(1.0, s_ * FACE_DIRECTIONS["eye_inner"][1], FACE_DIRECTIONS["eye_inner"][2])
        eo = surf(1.0, s_ * FACE_DIRECTIONS["eye_outer"][1], FACE_DIRECTIONS["eye_outer"][2])
        half_w = 0.5 * float(np.linalg.norm(eo - ei)) * 1.05
        d = P - e
        dy = d[..., 1] * s_  # across the face, towards the outer corner
        dz = d[..., 2]
        # the socket's shade, then the eye (an almond: sclera), iris, pupil and a dark upper lid
        blend(soft(np.hypot(dy / 1.4, (dz - 0.004) / 1.0), 1.25 * half_w, 0.005), skin * 0.5, SOCKET_SHADE)
        almond = np.hypot(dy / half_w, dz / (EYE_OPEN * half_w))
        blend(soft(almond, 1.0, 0.08), np.asarray(SCLERA))
        blend(soft(np.hypot(dy, dz), 0.42 * half_w, 0.0008) * (almond < 1.05), looks.eyes)
        blend(soft(np.hypot(dy, dz), 0.18 * half_w, 0.0006) * (almond < 1.05), (0.03, 0.03, 0.03))
        lid = (np.abs(almond - 1.0) < 0.18) & (dz > -0.1 * half_w)
        blend(lid.astype(float), (0.12, 0.08, 0.07), 0.9)
        # the brow: an arc above the eye
        bz = dz - (0.012 + 0.004 * np.cos(np.clip(dy / (1.2 * half_w), -1.5, 1.5)))
        brow = (np.abs(dy) < 1.25 * half_w) & (np.abs(bz) < 0.0036)
        blend(brow.astype(float), brow_col, 0.95)
    ml = surf(1.0, FACE_DIRECTIONS["mouth"][1], FACE_DIRECTIONS["mouth"][2])
    mr = surf(1.0, -FACE_DIRECTIONS["mouth"][1], FACE_DIRECTIONS["mouth"][2])
    mc = (ml + mr) / 2
    mw = 0.5 * float(np.linalg.norm(ml - mr))
    d = P - mc
    lips = np.hypot(d[..., 1] / mw, d[..., 2] / (0.3 * mw))
    lip_col = skin * 0.5 + np.asarray(LIPS) * 0.42
    blend(soft(lips, 1.0, 0.1), lip_col)
    blend(((np.abs(d[..., 2]) < 0.0012) & (np.abs(d[..., 1]) < mw)).astype(float), lip_col * 0.45)
    # nostrils and the shade under the nose, the chin's shade
    n = surf(*FACE_DIRECTIONS["nose"])
    for s_ in (1.0, -1.0):
        dn = P - (n + np.array([0.0, s_ * 0.008, -0.009]))
        blend(soft(np.hypot(dn[..., 1], dn[..., 2] * 1.6), 0.004, 0.0015), skin * 0.35, 0.8)
    if looks.beard:
        beard = (lz_g < mc[2] + 0.012) & (absz < 1.45) & (lips > 1.25)
        blend(beard.astype(float) * _smoothstep(-0.02, 0.0, -(lz_g - (mc[2] + 0.012))), hair * 0.9, 0.85)
    # hair: above a hair line high on the forehead, down over the sides and to the nape at the back
    strands = 1.0 + 0.18 * cv2.GaussianBlur(rng.standard_normal((th, tw)), (0, 0), sigmaX=0.8, sigmaY=6.0)
    hair_tex = hair[None, None, :] * strands[..., None]
    low = -0.9 * sz if looks.hair_style == "long" else -0.45 * sz
    hl = sz * 0.52 + (low - sz * 0.52) * _smoothstep(0.75, 2.3, absz)
    w_h = _smoothstep(-0.004, 0.004, lz_g - hl)
    if looks.hair_style != "long":  # ears stay uncovered by a short cut
        w_h *= 1.0 - (np.abs(absz - np.pi / 2) < 0.28) * (lz_g < 0.25 * sz)
    w = np.clip(w_h, 0.0, 1.0)[..., None]
    col = col * (1.0 - w) + hair_tex * w
    return np.clip(col, 0.0, 1.0).astype(np.float32), ppm


@lru_cache(maxsize=64)
def shirt_texture(p: Participant) -> np.ndarray:
    """Cloth on the torso's ellipsoids and box: woven noise, soft folds, stripes for some."""
    rng = np.random.default_rng([p.index, int(round(p.height_m * 1e6)), 19])
    size = 256
    weave = rng.standard_normal((size, size)) * 0.03
    folds = cv2.GaussianBlur(rng.standard_normal((size, size)), (0, 0), sigmaX=14, sigmaY=5) * 0.6
    g = 1.0 + weave + 0.08 * folds
    tex = np.repeat(g[..., None], 3, axis=2)
    if participant_looks(p).stripes:
        y = np.arange(size)[:, None]
        band = ((y // 10) % 2 == 0).astype(np.float64)
        tex *= (1.0 - 0.35 * band)[..., None]
    return np.clip(tex, 0.3, 1.6).astype(np.float32)


def thumb_segment(pose: BodyPose, side: str) -> tuple[np.ndarray, np.ndarray]:
    """The thumb's capsule, from the palm's thumb side near the wrist to its tip (the thumb landmark)."""
    R = pose.R_hand[side]
    palm = pose.joints[f"{side}_palm"]
    base = palm - R[:, 0] * 0.02 + R[:, 1] * 0.03 + R[:, 2] * 0.004
    tip = palm + R[:, 0] * 0.03 + R[:, 1] * 0.05 + R[:, 2] * 0.012
    return base, tip


def blazepose_points(p: Participant, pose: BodyPose) -> np.ndarray:
    """``(33, 3)`` world positions of the BlazePose landmarks, in :data:`BLAZEPOSE_33` order."""
    H = p.height_m
    j = pose.joints
    Rh = pose.R_head
    hr = head_radii(H)
    hc = j["head"]
    Rw = pose.R_world_person
    pts: dict[str, np.ndarray] = {"nose": head_point(hc, Rh, hr, *FACE_DIRECTIONS["nose"])}
    for side, s in (("left", 1.0), ("right", -1.0)):
        for name in ("eye_inner", "eye", "eye_outer", "ear"):
            pts[f"{side}_{name}"] = head_point(hc, Rh, hr, *FACE_DIRECTIONS[name], side=s)
        pts[f"mouth_{side}"] = head_point(hc, Rh, hr, *FACE_DIRECTIONS["mouth"], side=s)
        pts[f"{side}_shoulder"] = j[f"{side}_shoulder"]
        pts[f"{side}_elbow"] = j[f"{side}_elbow"]
        pts[f"{side}_wrist"] = j[f"{side}_wrist"]
        R = pose.R_hand[side]
        fc = finger_center(pose, side)
        Rf = R @ rot_y(-pose.curl.get(side, 0.35))
        pts[f"{side}_index"] = fc + Rf[:, 0] * 0.025 + Rf[:, 1] * 0.018
        pts[f"{side}_pinky"] = fc + Rf[:, 0] * 0.01 - Rf[:, 1] * 0.024
        pts[f"{side}_thumb"] = thumb_segment(pose, side)[1] - R[:, 1] * 0.006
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
