"""The generator's ray caster, people, keypoints and sensor model, on scenes built in code."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.generate.camera_rays import fisheye_camera, pinhole_camera, project_points
from app.generate.keypoints import KeypointNoise, TrueKeypoints, noisy_keypoints, true_keypoints
from app.generate.noise import Sensor, blur_entity, line_kernel
from app.generate.objects import APPROACH_OBJECTS, GRID_OBJECTS, SIZES_M, make_object
from app.generate.output import gt_box_from_mask
from app.generate.people import (
    blazepose_points,
    hand_frame,
    person_primitives,
    pose_person,
    sample_participant,
)
from app.generate.renderer import (
    ENTITY_BACKGROUND,
    ENTITY_OBJECT,
    ENTITY_PERSON,
    Primitive,
    Renderer,
    look_at,
)
from pipelines.common.types import BLAZEPOSE_33


def _camera_at(eye: tuple[float, float, float], target: tuple[float, float, float]) -> np.ndarray:
    return look_at(np.array(eye, float), np.array(target, float))


def test_sphere_depth_and_silhouette_match_geometry() -> None:
    cam = pinhole_camera(160, 120, 60.0)
    r = Renderer(cam)
    T = np.eye(4)  # camera at the origin looking along +z (world = optical frame)
    sphere = Primitive(
        "ellipsoid", np.array([0.8, 0.2, 0.2]), center=np.array([0.0, 0.0, 2.0]), size=np.full(3, 0.5)
    )
    layer = r.render([sphere], T)
    # the centre pixel sees the sphere's front at z = 1.5 m
    assert layer.depth[60, 80] == pytest.approx(1.5, abs=2e-3)
    # silhouette radius: the tangent cone of half-angle asin(0.5 / 2)
    f = cam.fx
    r_px = f * math.tan(math.asin(0.25))
    area = float((layer.entity == ENTITY_PERSON).sum())
    assert area == pytest.approx(math.pi * r_px**2, rel=0.03)
    assert np.all(layer.depth[layer.entity == ENTITY_BACKGROUND] == 0)


def test_nearer_primitive_wins_and_silhouette_keeps_the_hidden_part() -> None:
    cam = pinhole_camera(160, 120, 60.0)
    r = Renderer(cam)
    back = Primitive(
        "box",
        np.ones(3) * 0.5,
        center=np.array([0.0, 0.0, 3.0]),
        size=np.array([0.4, 0.4, 0.1]),
        entity=ENTITY_OBJECT,
    )
    front = Primitive(
        "capsule",
        np.ones(3) * 0.9,
        a=np.array([-1.0, 0.0, 2.0]),
        b=np.array([1.0, 0.0, 2.0]),
        size=np.array([0.08, 0.0, 0.0]),
    )
    layer = r.render([back, front], np.eye(4), silhouette_entities=(ENTITY_OBJECT,))
    assert layer.entity[60, 80] == ENTITY_PERSON  # the capsule crosses in front of the box's centre
    assert layer.depth[60, 80] == pytest.approx(2.0 - 0.08, abs=3e-3)
    sil = layer.silhouettes[ENTITY_OBJECT]
    visible = layer.entity == ENTITY_OBJECT
    assert sil.sum() > visible.sum() > 0
    assert np.all(sil[visible])


@pytest.mark.parametrize(
    "camera", [pinhole_camera(320, 240, 69.0), fisheye_camera(320, 240, 170.0)], ids=["pinhole", "fisheye"]
)
def test_gt_box_equals_the_projected_extent_of_a_box(camera) -> None:
    """An unoccluded box: the mask's extent is the projection of its corners (exact for a pinhole)."""
    rng = np.random.default_rng(3)
    obj = make_object("block", rng)
    R = hand_frame(np.array([1.0, 0.3, 0.1]), np.array([0.1, -0.2, 1.0]))
    p = np.array([1.0, 0.05, 1.0])
    T = _camera_at((0.0, 0.0, 1.1), (1.0, 0.0, 1.0))
    layer = Renderer(camera).render(obj.primitives(R, p), T, silhouette_entities=(ENTITY_OBJECT,))
    box = gt_box_from_mask(layer.entity == ENTITY_OBJECT, layer.silhouettes[ENTITY_OBJECT])
    assert not box["absent"] and box["cover"] == 8
    ys, xs = np.nonzero(layer.entity == ENTITY_OBJECT)
    assert box["box_xywh"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
    w, d, h = obj.size_m
    corners = np.array(
        [[sx * w / 2, sy * d / 2, sz * h / 2] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    )
    pw = corners @ R.T + p
    uv = project_points(camera, pw @ T[:3, :3].T + T[:3, 3])
    tol = (
        1.0 if camera.distortion_model != "equidistant" else 2.5
    )  # fisheye edges bow a little past the corners
    x, y, bw, bh = box["box_xywh"]
    assert x == pytest.approx(uv[:, 0].min(), abs=tol)
    assert y == pytest.approx(uv[:, 1].min(), abs=tol)
    assert x + bw - 1 == pytest.approx(uv[:, 0].max(), abs=tol)
    assert y + bh - 1 == pytest.approx(uv[:, 1].max(), abs=tol)


def test_gt_box_cover_counts_visible_eighths() -> None:
    sil = np.zeros((10, 10), bool)
    sil[2:6, 2:6] = True  # 16 px
    vis = sil.copy()
    vis[2:4, 2:6] = False  # half hidden
    box = gt_box_from_mask(vis, sil)
    assert box == {"box_xywh": [2, 4, 4, 2], "absent": False, "cover": 4, "visible_fraction": 0.5}
    none = gt_box_from_mask(np.zeros_like(sil), sil)
    assert none["absent"] and none["cover"] == 0


@pytest.mark.parametrize("fisheye", [False, True], ids=["pinhole", "fisheye"])
def test_projected_keypoints_land_on_the_rendered_body(fisheye: bool) -> None:
    """Every BlazePose landmark lies on or inside the body, so unoccluded it projects onto the person mask."""
    rng = np.random.default_rng(11)
    person = sample_participant(rng, 0)
    palms = {
        "left": (
            np.array([0.55, -0.2, 1.0]),
            hand_frame(np.array([-1.0, 0.0, -0.3]), np.array([0.0, 1.0, 0.0])),
        ),
        "right": (
            np.array([0.55, 0.2, 1.0]),
            hand_frame(np.array([-1.0, 0.0, -0.3]), np.array([0.0, -1.0, 0.0])),
        ),
    }
    pose = pose_person(person, np.array([1.0, 0.0, 0.0]), math.pi, palms)
    cam = fisheye_camera(320, 240, 170.0) if fisheye else pinhole_camera(320, 240, 90.0)
    T = (
        _camera_at((-1.4, 0.0, 1.2), (1.0, 0.0, 0.9))
        if not fisheye
        else _camera_at((-0.2, 0.0, 1.5), (1.0, 0.0, 0.9))
    )
    layer = Renderer(cam).render(person_primitives(person, pose), T)
    truth = true_keypoints(cam, layer, blazepose_points(person, pose), T)
    assert truth.inside.sum() >= 30
    on_body = [
        layer.entity[int(round(v)), int(round(u))] == ENTITY_PERSON
        for (u, v), ok in zip(truth.xy, truth.inside, strict=True)
        if ok
    ]
    assert all(on_body)


def test_keypoint_noise_misplaces_occluded_elbows_and_fails_sometimes() -> None:
    xy = np.stack([np.linspace(100, 200, 33), np.linspace(50, 150, 33)], axis=1)
    vis = np.ones(33, bool)
    le, lw = BLAZEPOSE_33.index("left_elbow"), BLAZEPOSE_33.index("left_wrist")
    ls = BLAZEPOSE_33.index("left_shoulder")
    xy[ls], xy[le], xy[lw] = (100, 100), (100, 160), (100, 220)  # a straight arm, equal segments
    vis[[le, lw]] = False
    truth = TrueKeypoints(xy, vis, np.ones(33, bool), np.zeros((33, 3)))
    noise = KeypointNoise(
        p_elbow_slide=1.0,
        p_wrist_pull=0.0,
        p_fail=0.0,
        sigma_occluded_px=0.0,
        sigma_frame_px=0.0,
        sigma_slide_perp_px=0.0,
    )
    ratios = []
    for s in range(20):
        kp = noisy_keypoints(truth, np.random.default_rng(s), noise=noise)
        y = np.array(kp["y"])
        ratios.append(abs(y[le] - y[ls]) / abs(y[lw] - y[le]))
        assert kp["confidence"][le] < 0.5 and kp["confidence"][ls] > 0.7
    assert all(r < 0.5 or r > 2.0 for r in ratios)  # segment lengths clearly unequal: what correct_arm fixes
    fails = sum(
        len(noisy_keypoints(truth, np.random.default_rng(s), noise=KeypointNoise(p_fail=0.5))["names"]) == 0
        for s in range(200)
    )
    assert 60 < fails < 140


def test_objects_have_their_sizes() -> None:
    assert len(GRID_OBJECTS) == 5 and len(APPROACH_OBJECTS) == 4
    from app.commands.generate import OBJECT_CHOICES
    from app.generate.objects import PLAIN_OBJECTS

    assert [*APPROACH_OBJECTS, *PLAIN_OBJECTS] == OBJECT_CHOICES
    rng = np.random.default_rng(0)
    for name in GRID_OBJECTS + APPROACH_OBJECTS + PLAIN_OBJECTS:
        obj = make_object(name, rng)
        assert np.allclose(obj.size_m, SIZES_M[name], rtol=0.06)
    assert SIZES_M["cushion"][2] < 0.5 * min(SIZES_M["cushion"][:2])  # held flat


def test_blur_grows_with_speed() -> None:
    cam = pinhole_camera(200, 150, 60.0)
    r = Renderer(cam)
    wall = Primitive(
        "box",
        np.array([0.3, 0.3, 0.3]),
        center=np.array([0.0, 0.0, 4.0]),
        size=np.array([5.0, 5.0, 0.1]),
        entity=ENTITY_BACKGROUND,
    )
    bg = r.render([wall], np.eye(4))
    obj = Primitive(
        "box",
        np.array([0.9, 0.9, 0.9]),
        center=np.array([0.0, 0.0, 2.0]),
        size=np.array([0.2, 0.2, 0.2]),
        entity=ENTITY_OBJECT,
    )
    sharpness = []
    spread = []
    sharp_row = r.render([obj], np.eye(4), bg).color[75, :, 0]
    lo, hi = sorted((float(sharp_row[5]), float(sharp_row[100])))
    band = (lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
    for speed in (0.0, 4.0, 8.0, 16.0):
        layer = r.render([obj], np.eye(4), bg)
        blur_entity(layer.color, layer.entity == ENTITY_OBJECT, bg.color, speed, 0.0)
        row = layer.color[75, :, 0]
        sharpness.append(float(np.abs(np.diff(row)).max()))
        spread.append(int(((row > band[0]) & (row < band[1])).sum()))  # partly mixed pixels along the row
    assert sharpness[0] > sharpness[1] > sharpness[2] > sharpness[3]
    assert spread[0] < spread[1] < spread[2] < spread[3]
    assert line_kernel(0.5, 0.0) is None


def test_sensor_is_deterministic_and_depth_noise_grows_with_distance() -> None:
    s = Sensor(64, 48, seed=5)
    img = np.full((48, 64, 3), 0.5, np.float32)
    a, b = s.color(img, 3), s.color(img, 3)
    assert np.array_equal(a, b) and not np.array_equal(a, s.color(img, 4))
    sigma = float((a.astype(float) - s.color(img, 4).astype(float)).std()) / math.sqrt(2)
    assert 2.0 < sigma < 8.0  # read noise 2 + shot noise 0.02 x ~120 grey levels
    assert s.jpeg(a) == s.jpeg(a)
    errs = []
    for z in (1.0, 3.0):
        depth = s.depth(np.full((48, 64), z, np.float32), 0)
        valid = depth > 0
        assert valid.mean() > 0.95
        errs.append(float(np.abs(depth[valid] - z).mean()))
    assert 0.0005 < errs[0] < errs[1] < 0.06
    # a depth edge makes holes
    edge = np.full((48, 64), 3.0, np.float32)
    edge[:, 32:] = 1.0
    d = s.depth(edge, 0)
    assert (d[:, 31:33] == 0).mean() > 0.35  # the two edge columns
    assert (d[:, 5:25] == 0).mean() < 0.05
    assert np.all(s.depth(np.full((4, 4), 0.1, np.float32), 0) == 0)  # below the minimum range
