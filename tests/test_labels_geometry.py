"""Screen -> pixel mapping of the labelling view, checked on a marked image at several window sizes.

The view is the dashboard's own ``View2D`` (its pixel <-> world mapping and its camera fit); the
canvas is rendered here by casting a ray through every canvas pixel, the way the browser's pinhole
camera does, so a marked square must come back at its exact pixel coordinates.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from app.labels.geometry import box_from_corners, drag_handle, intersect_plane, screen_ray, world_to_screen
from app.server.scene.image2d import View2D

MARK = (100, 60, 48, 36)  # x, y, w, h of the red square in a 640x480 frame


class _Camera(SimpleNamespace):
    pass


def _view(aspect: float, fov: float) -> tuple[Any, _Camera]:
    class _Node:
        visible = True

    cam = _Camera(aspect=aspect, fov=fov, position=None, look_at=None, up_direction=None)
    client = SimpleNamespace(
        scene=SimpleNamespace(add_frame=lambda *a, **k: _Node()),
        camera=cam,
        atomic=lambda: __import__("contextlib").nullcontext(),
    )
    view = View2D(client)  # type: ignore[arg-type]  # a stand-in: scene.add_frame, camera and atomic only
    view.size = (640, 480)
    view.fit_camera()
    return view, cam


def _plane_normal(view: Any) -> np.ndarray:
    p = view.pixel_to_world(np.array([[0.0, 0.0], [640.0, 0.0], [0.0, 480.0]]))
    return np.cross(p[1] - p[0], p[2] - p[0])


@pytest.mark.parametrize("canvas", [(1280, 720), (700, 900), (500, 500), (1913, 611)])
def test_marked_square_maps_back_to_its_pixels(canvas: tuple[int, int]) -> None:
    cw, ch = canvas
    fov = np.deg2rad(50.0)
    view, cam = _view(cw / ch, fov)
    image = np.zeros((480, 640), bool)
    x, y, w, h = MARK
    image[y : y + h, x : x + w] = True
    normal = _plane_normal(view)
    origin = view.pixel_to_world(np.array([[320.0, 240.0]]))[0]
    kw = dict(position=cam.position, look_at=cam.look_at, up=cam.up_direction, fov_y_rad=fov, aspect=cw / ch)

    def to_pixel(sx: float, sy: float) -> np.ndarray:
        o, d = screen_ray((sx, sy), **kw)
        hit = intersect_plane(o, d, origin, normal)
        assert hit is not None
        return view.world_to_frame_pixel(hit)[0]

    # render the canvas: sample the image at every canvas pixel centre
    xs = (np.arange(cw) + 0.5) / cw
    ys = (np.arange(ch) + 0.5) / ch
    red = np.zeros((ch, cw), bool)
    for j in range(0, ch):
        u0 = to_pixel(xs[0], ys[j])
        u1 = to_pixel(xs[-1], ys[j])
        us = np.linspace(u0[0], u1[0], cw)  # pixel u is affine in sx along a row (fronto-parallel plane)
        v = u0[1]
        if 0 <= v < 480:
            inside = (us >= 0) & (us < 640)
            cols = np.clip(us.astype(int), 0, 639)
            red[j] = inside & image[int(v), cols]
    rows, cols = np.nonzero(red)
    assert rows.size > 0
    # the canvas pixels of the mark, mapped back through the pure function: the mark's own pixels
    tl = to_pixel(cols.min() / cw, rows.min() / ch)
    br = to_pixel((cols.max() + 1) / cw, (rows.max() + 1) / ch)
    tol = abs(to_pixel(0.5 + 1 / cw, 0.5)[0] - to_pixel(0.5, 0.5)[0]) + 1e-6  # one canvas pixel, in image px
    assert tl[0] == pytest.approx(x, abs=tol) and tl[1] == pytest.approx(y, abs=tol)
    assert br[0] == pytest.approx(x + w, abs=tol) and br[1] == pytest.approx(y + h, abs=tol)
    # and the forward projection agrees with the ray cast
    corner = view.pixel_to_world(np.array([[x, y]], float))[0]
    s = world_to_screen(corner, **kw)
    assert to_pixel(*s) == pytest.approx([x, y], abs=1e-6)
    # the image is letterboxed inside the canvas, centred
    left = world_to_screen(view.pixel_to_world(np.array([[0.0, 240.0]]))[0], **kw)
    right = world_to_screen(view.pixel_to_world(np.array([[640.0, 240.0]]))[0], **kw)
    assert left[0] == pytest.approx(1 - right[0], abs=1e-9) and 0 <= left[0] < right[0] <= 1


def test_box_from_corners_and_handles() -> None:
    assert box_from_corners((50, 40), (10, 100), (640, 480)) == (10.0, 40.0, 40.0, 60.0)
    assert box_from_corners((-20, -5), (30, 30), (640, 480)) == (0.0, 0.0, 30.0, 30.0)
    assert box_from_corners((5, 5), (6, 50), (640, 480)) is None
    box = (100.0, 100.0, 50.0, 40.0)
    assert drag_handle(box, "br", (170, 160), (640, 480)) == (100.0, 100.0, 70.0, 60.0)
    assert drag_handle(box, "tl", (90, 80), (640, 480)) == (90.0, 80.0, 60.0, 60.0)
    assert drag_handle(box, "tl", (200, 200), (640, 480)) == (
        150.0,
        140.0,
        50.0,
        60.0,
    )  # flipped past the corner
    assert drag_handle(box, "center", (630, 20), (640, 480)) == (590.0, 0.0, 50.0, 40.0)  # kept inside
    with pytest.raises(ValueError, match="unknown handle"):
        drag_handle(box, "top", (0, 0), (640, 480))
