"""The room both scenario families play in: floor, walls, ceiling (one inside-box) and some furniture."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.generate import textures
from app.generate.people import rot_z
from app.generate.renderer import ENTITY_BACKGROUND, Light, Primitive

WALL_COLORS = [(0.82, 0.8, 0.74), (0.75, 0.8, 0.82), (0.85, 0.78, 0.68), (0.7, 0.74, 0.68)]
FLOOR_COLORS = [(0.55, 0.42, 0.3), (0.45, 0.45, 0.47), (0.62, 0.5, 0.36)]


def _box(
    col: tuple[float, float, float] | np.ndarray,
    c: tuple[float, float, float],
    half: tuple[float, float, float],
    yaw: float = 0.0,
    **kw: Any,
) -> Primitive:
    return Primitive(
        "box",
        np.asarray(col, np.float32),
        center=np.asarray(c, float),
        R=rot_z(yaw),
        size=np.asarray(half, float),
        entity=ENTITY_BACKGROUND,
        **kw,
    )  # type: ignore[arg-type]


def make_room(
    rng: np.random.Generator,
    *,
    x_min: float = -1.5,
    x_max: float = 5.5,
    half_y: float = 2.6,
    height: float = 2.7,
) -> tuple[list[Primitive], Light]:
    """Static background primitives (x towards the person's back wall) and a matching light."""
    wall = np.asarray(WALL_COLORS[int(rng.integers(len(WALL_COLORS)))], np.float32)
    floor = np.asarray(FLOOR_COLORS[int(rng.integers(len(FLOOR_COLORS)))], np.float32)
    face_colors = np.stack([wall * 0.97, wall, wall * 0.94, wall * 0.94, floor, np.full(3, 0.92, np.float32)])
    wall_tex = textures.wall(rng)
    face_textures = (wall_tex, wall_tex, wall_tex, wall_tex, textures.floor_planks(rng), None)
    cx, cz = (x_min + x_max) / 2, height / 2
    room = Primitive(
        "box",
        wall,
        center=np.array([cx, 0.0, cz]),
        size=np.array([(x_max - x_min) / 2, half_y, height / 2]),
        entity=ENTITY_BACKGROUND,
        inside=True,
        face_colors=face_colors,
        face_textures=face_textures,
        tex_px_per_m=110.0,
    )
    prims = [room]
    wood = textures.wood(rng)
    # back wall: a door, a window, a cabinet, a picture
    door_y = float(rng.uniform(-1.8, -0.9))
    prims.append(
        _box(
            (0.45, 0.3, 0.18), (x_max - 0.02, door_y, 1.0), (0.03, 0.45, 1.0), texture=wood, tex_px_per_m=60.0
        )
    )
    prims.append(_box((0.8, 0.7, 0.3), (x_max - 0.06, door_y + 0.33, 1.0), (0.03, 0.03, 0.03), specular=0.6))
    win_y = float(rng.uniform(0.6, 1.6))
    prims.append(_box((0.95, 0.95, 0.95), (x_max - 0.015, win_y, 1.6), (0.02, 0.62, 0.52)))
    prims.append(_box((0.75, 0.88, 1.0), (x_max - 0.03, win_y, 1.6), (0.02, 0.55, 0.45), specular=0.2))
    cab = np.asarray(
        [(0.35, 0.25, 0.18), (0.85, 0.85, 0.82), (0.3, 0.32, 0.35)][int(rng.integers(3))], np.float32
    )
    prims.append(_box(cab, (x_max - 0.25, win_y, 0.45), (0.24, 0.55, 0.45), texture=wood, tex_px_per_m=80.0))
    pic_c = np.asarray(rng.uniform(0.2, 0.9, 3), np.float32)
    prims.append(
        _box(
            pic_c,
            (x_max - 0.015, door_y - 0.0 + 1.6 if door_y + 1.6 < half_y - 0.5 else 0.0, 1.55),
            (0.015, 0.3, 0.22),
        )
    )
    # side walls: a shelf and a table with a plant
    side = float(rng.choice([-1.0, 1.0]))
    prims.append(
        _box(
            (0.5, 0.36, 0.22),
            (x_max - 1.6, side * (half_y - 0.2), 0.9),
            (0.4, 0.18, 0.9),
            texture=wood,
            tex_px_per_m=60.0,
        )
    )
    for k in range(3):
        prims.append(
            _box(
                np.asarray(rng.uniform(0.15, 0.85, 3), np.float32),
                (x_max - 1.6 + rng.uniform(-0.2, 0.2), side * (half_y - 0.22), 0.5 + 0.55 * k),
                (0.12, 0.12, 0.1),
            )
        )
    tx = x_max - 2.0
    ty = -side * (half_y - 0.45)
    prims.append(_box((0.55, 0.4, 0.25), (tx, ty, 0.72), (0.5, 0.4, 0.025), texture=wood, tex_px_per_m=60.0))
    for sx in (-0.45, 0.45):
        for sy in (-0.35, 0.35):
            prims.append(_box((0.3, 0.22, 0.15), (tx + sx, ty + sy, 0.35), (0.025, 0.025, 0.35)))
    prims.append(
        Primitive(
            "cylinder",
            np.array([0.7, 0.35, 0.25], np.float32),
            center=np.array([tx, ty, 0.83]),
            size=np.array([0.08, 0.08, 0.09]),
            entity=ENTITY_BACKGROUND,
        )
    )
    prims.append(
        Primitive(
            "ellipsoid",
            np.array([0.2, 0.5, 0.2], np.float32),
            center=np.array([tx, ty, 1.02]),
            size=np.array([0.16, 0.16, 0.14]),
            entity=ENTITY_BACKGROUND,
            texture=textures.plain(rng, 0.2),
        )
    )
    light = Light(
        key_dir_world=np.array([rng.uniform(-0.6, 0.2), rng.uniform(-0.5, 0.5), 0.85]),
        key=float(rng.uniform(0.45, 0.6)),
        point_world=np.array([cx + rng.uniform(-1, 1), rng.uniform(-1, 1), height - 0.1]),
    )
    return prims, light
