"""A skeleton-tracker topic as a real detector (AlphaPose / BlazePose) reports it on occluded people.

Noise model (all parameters in :class:`KeypointNoise`, pixels at the rendered resolution):

- every landmark gets Gaussian jitter: ``sigma_visible_px`` when it is visible, ``sigma_occluded_px`` when
  the object or the body hides it, plus a per-frame shared offset of ``sigma_frame_px``;
- confidence is drawn from ``conf_visible`` (visible) or ``conf_occluded`` (hidden) and set to
  ``conf_outside`` for landmarks outside the image;
- an elbow whose arm is hidden (elbow or wrist occluded) is misplaced with probability ``p_elbow_slide``:
  it slides along the shoulder-wrist line to a fraction in ``slide_range`` (near the shoulder or near the
  wrist) plus ``sigma_slide_perp_px`` across it, so the upper arm and forearm lengths in the image
  differ: the case the occlusion paper's ``correct_arm`` exists to fix;
- a hidden wrist is pulled towards the object's image centre by a fraction in ``wrist_pull`` with
  probability ``p_wrist_pull`` (detectors put occluded hands on the occluder); its hand landmarks follow;
- with probability ``p_fail`` a frame has no detection at all: the message carries empty lists.

Visibility is decided from the rendered frame: a landmark is visible when the pixel it projects to
shows the person at (about) the landmark's own distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.generate.camera_rays import project_points
from app.generate.renderer import ENTITY_PERSON, Layer
from pipelines.common.types import BLAZEPOSE_33, CameraModel


@dataclass(frozen=True)
class KeypointNoise:
    sigma_visible_px: float = 1.5
    sigma_occluded_px: float = 7.0
    sigma_frame_px: float = 1.0
    conf_visible: tuple[float, float] = (0.8, 0.99)
    conf_occluded: tuple[float, float] = (0.05, 0.45)
    conf_outside: float = 0.02
    p_elbow_slide: float = 0.6
    slide_range: tuple[tuple[float, float], tuple[float, float]] = ((0.12, 0.32), (0.68, 0.9))
    sigma_slide_perp_px: float = 6.0
    p_wrist_pull: float = 0.5
    wrist_pull: tuple[float, float] = (0.2, 0.6)
    p_fail: float = 0.03
    depth_tolerance_m: float = 0.05


@dataclass(frozen=True)
class TrueKeypoints:
    """Noise-free landmarks: ``xy (33, 2)`` pixels, ``visible (33,)`` and ``inside (33,)`` flags."""

    xy: np.ndarray
    visible: np.ndarray
    inside: np.ndarray
    xyz_cam: np.ndarray


def true_keypoints(
    camera: CameraModel, layer: Layer, points_world: np.ndarray, T_cam_world: np.ndarray
) -> TrueKeypoints:
    """Project the 33 world landmarks and test each against the rendered entity and depth buffers."""
    pc = points_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    uv = project_points(camera, pc)
    H, W = layer.entity.shape
    ok = np.all(np.isfinite(uv), axis=1)
    col = np.where(ok, np.rint(uv[:, 0]), -1).astype(int)
    row = np.where(ok, np.rint(uv[:, 1]), -1).astype(int)
    inside = ok & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    visible = np.zeros(len(pc), bool)
    dist = np.linalg.norm(pc, axis=1)
    for k in np.flatnonzero(inside):
        r, c = row[k], col[k]
        visible[k] = layer.entity[r, c] == ENTITY_PERSON and layer.dist[r, c] > dist[k] - 0.12
    return TrueKeypoints(np.where(ok[:, None], uv, 0.0), visible, inside, pc)


def noisy_keypoints(
    truth: TrueKeypoints,
    rng: np.random.Generator,
    *,
    object_center_px: np.ndarray | None = None,
    noise: KeypointNoise | None = None,
) -> dict[str, list]:
    """The ``SCHEMA_KEYPOINTS`` payload (names, x, y, confidence) a detector would publish."""
    n = noise or KeypointNoise()
    # draw everything up front so the rng stream does not depend on the branches taken
    fail = rng.random() < n.p_fail
    shared = rng.normal(0.0, n.sigma_frame_px, 2)
    jitter = rng.normal(0.0, 1.0, (33, 2))
    conf_u = rng.random(33)
    slide_u = rng.random((2, 4))
    pull_u = rng.random((2, 2))
    if fail:
        return {"names": [], "x": [], "y": [], "confidence": []}
    vis = truth.visible
    sigma = np.where(vis, n.sigma_visible_px, n.sigma_occluded_px)
    xy = truth.xy + shared + jitter * sigma[:, None]
    lo_v, hi_v = n.conf_visible
    lo_o, hi_o = n.conf_occluded
    conf = np.where(vis, lo_v + (hi_v - lo_v) * conf_u, lo_o + (hi_o - lo_o) * conf_u)
    conf = np.where(truth.inside, conf, n.conf_outside)
    idx = {name: i for i, name in enumerate(BLAZEPOSE_33)}
    for s, side in enumerate(("left", "right")):
        sh, el, wr = idx[f"{side}_shoulder"], idx[f"{side}_elbow"], idx[f"{side}_wrist"]
        hand = [idx[f"{side}_{h}"] for h in ("pinky", "index", "thumb")]
        if not vis[wr] and object_center_px is not None and pull_u[s, 0] < n.p_wrist_pull:
            f = n.wrist_pull[0] + (n.wrist_pull[1] - n.wrist_pull[0]) * pull_u[s, 1]
            shift = f * (np.asarray(object_center_px, float) - xy[wr])
            xy[[wr, *hand]] += shift
        if (not vis[el] or not vis[wr]) and slide_u[s, 0] < n.p_elbow_slide:
            lo, hi = n.slide_range[int(slide_u[s, 1] < 0.5)]
            f = lo + (hi - lo) * slide_u[s, 2]
            a, b = xy[sh], xy[wr]
            d = b - a
            perp = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
            xy[el] = a + f * d + perp * (slide_u[s, 3] - 0.5) * 2.0 * n.sigma_slide_perp_px
    return {
        "names": list(BLAZEPOSE_33),
        "x": [round(float(v), 2) for v in xy[:, 0]],
        "y": [round(float(v), 2) for v in xy[:, 1]],
        "confidence": [round(float(v), 3) for v in conf],
    }
