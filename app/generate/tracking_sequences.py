"""Small synthetic RGB-D approach sequences with exact ground truth, built in code.

A textured object held by a skin-coloured hand approaches a pinhole camera over a textured wall, in
the paper's four scenarios: ``simple``, ``fast`` (twice the speed, motion blur), ``occlusion`` (a
second hand sweeps over the object) and ``adversarial`` (the object changes direction when close).
Built in memory in a fraction of a second, without the scene generator's renderer: the tracker's unit
tests use them, and ``bench-tracking --synthetic`` runs on them. Boxes are GOT-10k ``x, y, w, h``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipelines.common.types import BLAZEPOSE_33, CameraModel, Frame, Keypoints

SCENARIOS: tuple[str, ...] = ("simple", "fast", "occlusion", "adversarial")


@dataclass(frozen=True)
class SyntheticSequence:
    frames: list[Frame]
    gt_xywh: np.ndarray  # (N, 4)
    absent: np.ndarray  # (N,) bool
    scenario: str


def _texture(h: int, w: int, rng: np.random.Generator, cells: int) -> np.ndarray:
    small = (rng.random((max(h // cells, 2), max(w // cells, 2), 3)) * 255).astype(np.uint8)
    img = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(img, (0, 0), 0.8)


def _object_texture(rng: np.random.Generator) -> np.ndarray:
    """A label-like pattern: a saturated base colour, stripes and blobs (trackable, not the wall)."""
    base = rng.integers(40, 220, 3)
    img = np.empty((96, 64, 3), np.uint8)
    img[:] = base
    for _ in range(6):
        y = int(rng.integers(0, 90))
        img[y : y + int(rng.integers(3, 10))] = rng.integers(0, 255, 3)
    for _ in range(8):
        c = tuple(float(v) for v in rng.integers(0, 255, 3))
        cv2.circle(img, (int(rng.integers(0, 64)), int(rng.integers(0, 96))), int(rng.integers(3, 9)), c, -1)
    return img


def _trajectory(
    scenario: str, rng: np.random.Generator, n_frames: int, fps: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The object's distance ``z`` and its lateral offsets ``X``, ``Y`` (m) at each frame."""
    speed = 2.0 if scenario == "fast" else 1.0
    t = np.arange(n_frames) / fps
    T = n_frames / fps
    prog = np.clip(t * speed / T, 0, 1)  # approach progress 0..1
    z = 1.6 - 1.15 * (prog * prog * (3 - 2 * prog))
    phase = rng.uniform(0, 2 * np.pi)
    X = 0.15 * np.sin(2 * np.pi * 0.35 * t * speed + phase) + rng.uniform(-0.05, 0.05)
    Y = 0.05 + 0.06 * np.sin(2 * np.pi * 0.25 * t * speed + phase / 2)
    if scenario == "adversarial":  # sudden sideways jerk when close
        k0 = int(np.argmax(z < 0.8))
        if k0 > 0:
            dt = t[k0:] - t[k0]
            X[k0:] += 0.10 * np.tanh(dt / 0.2) * (1 if rng.random() < 0.5 else -1)
            Y[k0:] -= 0.04 * np.tanh(dt / 0.25)
    return z, X, Y


def _hand(
    rgb: np.ndarray, depth: np.ndarray, box: np.ndarray, c: tuple[float, float], z: float
) -> tuple[int, int]:
    """The hand under the object, holding it (a skin-coloured ellipse), slightly behind it, and the
    arm; returns the arm's far end (the elbow)."""
    height, width = depth.shape
    (cx, cy), w_px, h_px = c, box[2], box[3]
    hand_c = (int(cx), int(cy + 0.55 * h_px))
    hand_ax = (int(0.7 * w_px), int(0.35 * h_px))
    hand_mask = np.zeros((height, width), np.uint8)
    cv2.ellipse(hand_mask, hand_c, hand_ax, 0, 0, 360, (1,), -1)
    arm_end = (int(cx + 0.2 * w_px), int(min(height + 50, cy + 3.0 * h_px)))
    cv2.line(hand_mask, hand_c, arm_end, (1,), max(2, int(0.5 * w_px)))
    rgb[hand_mask > 0] = (200, 150, 120)
    depth[hand_mask > 0] = z + 0.05
    return arm_end


def _paste_object(rgb: np.ndarray, depth: np.ndarray, tex: np.ndarray, box: np.ndarray, z: float) -> None:
    """The object: its texture warped to the box (sub-pixel), blended inside its ROI only."""
    height, width = depth.shape
    x0, y0 = max(int(box[0]) - 2, 0), max(int(box[1]) - 2, 0)
    x1, y1 = min(int(box[0] + box[2]) + 3, width), min(int(box[1] + box[3]) + 3, height)
    if x1 > x0 and y1 > y0:
        A = np.array([[box[2] / tex.shape[1], 0, box[0] - x0], [0, box[3] / tex.shape[0], box[1] - y0]])
        size = (x1 - x0, y1 - y0)
        obj = cv2.warpAffine(tex, A, size, flags=cv2.INTER_LINEAR).astype(np.float32)
        m = cv2.warpAffine(np.ones(tex.shape[:2], np.float32), A, size, flags=cv2.INTER_LINEAR)[..., None]
        roi = rgb[y0:y1, x0:x1].astype(np.float32)
        rgb[y0:y1, x0:x1] = (roi * (1 - m) + obj * m).astype(np.uint8)
        droi = depth[y0:y1, x0:x1]
        droi[m[..., 0] > 0.5] = z


def _occlude(rgb: np.ndarray, depth: np.ndarray, box: np.ndarray, cy: float, z: float, u: float) -> None:
    """The other hand sweeping across the object (``u`` 0..1 of the sweep), covering up to about half."""
    height, width = depth.shape
    w_px, h_px = box[2], box[3]
    ox = int(box[0] - 0.6 * w_px + u * 2.2 * w_px)
    occ = np.zeros((height, width), np.uint8)
    cv2.ellipse(occ, (ox, int(cy)), (int(0.3 * w_px), int(0.8 * h_px)), 10, 0, 360, (1,), -1)
    rgb[occ > 0] = (190, 140, 110)
    depth[occ > 0] = z - 0.06


def _motion_blur(rgb: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Blur along the image velocity ``d`` (px a frame), at most 15 px."""
    L = int(min(15, np.hypot(*d)))
    if L < 2:
        return rgb
    k = np.zeros((L, L), np.float32)
    cv2.line(k, (0, 0), (L - 1, int(round((L - 1) * abs(d[1]) / (abs(d[0]) + 1e-6)))), (1.0,), 1)
    return cv2.filter2D(rgb, -1, k / k.sum())


def _wrist_keypoints(box: np.ndarray, c: tuple[float, float], arm_end: tuple[int, int]) -> Keypoints:
    """BlazePose keypoints with the right wrist by the object and the right elbow at the arm's end."""
    (cx, cy), w_px, h_px = c, box[2], box[3]
    xy = np.full((len(BLAZEPOSE_33), 2), np.nan)
    conf = np.zeros(len(BLAZEPOSE_33))
    for name, p in (
        ("right_wrist", (cx + 0.1 * w_px, cy + 0.7 * h_px)),
        ("right_elbow", (arm_end[0], arm_end[1])),
    ):
        j = BLAZEPOSE_33.index(name)
        xy[j] = p
        conf[j] = 0.9
    return Keypoints(BLAZEPOSE_33, xy, conf)


def make_sequence(
    scenario: str = "simple",
    *,
    seed: int = 0,
    n_frames: int = 90,
    width: int = 640,
    height: int = 480,
    fps: float = 30.0,
    with_depth: bool = True,
) -> SyntheticSequence:
    """Render one approach. The object (8 x 12 cm) goes from about 1.6 m to 0.45 m in front of the camera."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid: {', '.join(SCENARIOS)}")
    rng = np.random.default_rng(seed)
    f = 0.8 * width
    K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], float)
    cam = CameraModel(width, height, K, frame_id="camera")
    wall = _texture(height, width, rng, 20)
    wall = (0.45 * wall + 0.55 * 170).astype(np.uint8)
    tex = _object_texture(rng)
    size_m = np.array([0.08, 0.12])
    z, X, Y = _trajectory(scenario, rng, n_frames, fps)
    # sensor noise: a small bank of noise images, cycled (drawing fresh noise per frame is the slow part)
    noise_bank = rng.normal(0, 3, (3, height, width, 3)).astype(np.float32)
    depth_noise_bank = rng.normal(0, 0.002, (3, height, width)).astype(np.float32)
    frames: list[Frame] = []
    gt = np.zeros((n_frames, 4))
    absent = np.zeros(n_frames, bool)
    prev_c = None
    for i in range(n_frames):
        w_px, h_px = f * size_m / z[i]
        cx, cy = K[0, 2] + f * X[i] / z[i], K[1, 2] + f * Y[i] / z[i]
        box = np.array([cx - w_px / 2, cy - h_px / 2, w_px, h_px])
        gt[i] = box
        rgb = wall.copy()
        depth = (
            np.full((height, width), 2.2, np.float32) + 0.0003 * np.arange(height, dtype=np.float32)[:, None]
        )
        arm_end = _hand(rgb, depth, box, (cx, cy), z[i])
        _paste_object(rgb, depth, tex, box, z[i])
        if scenario == "occlusion" and 0.35 * n_frames < i < 0.65 * n_frames:
            _occlude(rgb, depth, box, cy, z[i], (i - 0.35 * n_frames) / (0.3 * n_frames))
        if scenario == "fast" and prev_c is not None:
            rgb = _motion_blur(rgb, np.array([cx, cy]) - prev_c)
        prev_c = np.array([cx, cy])
        rgb = np.clip(rgb + noise_bank[i % 3], 0, 255).astype(np.uint8)
        depth_n = depth * (1 + depth_noise_bank[i % 3])
        frames.append(
            Frame(
                index=i,
                t_ns=int(round(i * 1e9 / fps)),
                color=rgb,
                depth_m=depth_n.astype(np.float32) if with_depth else None,
                camera=cam,
                depth_camera=cam if with_depth else None,
                keypoints=_wrist_keypoints(box, (cx, cy), arm_end),
            )
        )
        absent[i] = box[0] + box[2] < 0 or box[1] + box[3] < 0 or box[0] > width or box[1] > height
    return SyntheticSequence(frames, gt, absent, scenario)
