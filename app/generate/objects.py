"""The handed-over objects: the occlusion paper's five large ones and the tracking paper's four small ones.

Each object has a local frame at the centre of its bounding box: x = width (across the person's body),
y = depth (towards the robot), z = height, and a ``size_m = (width, depth, height)``. The occlusion paper
gives its sizes only in a figure, so these are plausible stand-ins. Colour and texture vary with the rng.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from app.generate import textures
from app.generate.renderer import ENTITY_OBJECT, Primitive

GRID_OBJECTS: tuple[str, ...] = ("suitcase", "basket", "box1", "box2", "cushion")
APPROACH_OBJECTS: tuple[str, ...] = ("bottle", "block", "joystick", "toy")
"""Drawn by an approach recording's seed."""
PLAIN_OBJECTS: tuple[str, ...] = ("cup",)
"""Approach objects only asked for by name (``--object``), so that adding one leaves every seed's draw
as it was: a plain plastic cup, one colour and no texture, like the real CORSMAL clips' (the tracking
paper's user study hands over a cup too). Optical flow finds corners on its rim and silhouette only."""

SIZES_M: dict[str, tuple[float, float, float]] = {
    "suitcase": (0.46, 0.20, 0.36),
    "basket": (0.40, 0.30, 0.24),
    "box1": (0.30, 0.24, 0.20),
    "box2": (0.34, 0.30, 0.44),
    "cushion": (0.44, 0.42, 0.12),  # held flat
    "bottle": (0.07, 0.07, 0.26),
    "block": (0.10, 0.06, 0.15),
    "joystick": (0.12, 0.10, 0.13),
    "toy": (0.12, 0.15, 0.13),
    "cup": (0.09, 0.09, 0.12),
}


@dataclass
class ObjectModel:
    """An object's parts in its local frame; :meth:`primitives` places them in the world."""

    name: str
    size_m: np.ndarray
    parts: list[Primitive]  # centres / axes in the local frame

    def primitives(self, R_world_obj: np.ndarray, p_world_obj: np.ndarray) -> list[Primitive]:
        out = []
        for p in self.parts:
            q = Primitive(
                kind=p.kind,
                color=p.color,
                center=R_world_obj @ p.center + p_world_obj,
                R=R_world_obj @ p.R,
                size=p.size,
                a=None if p.a is None else R_world_obj @ p.a + p_world_obj,
                b=None if p.b is None else R_world_obj @ p.b + p_world_obj,
                entity=ENTITY_OBJECT,
                part=p.part,
                texture=p.texture,
                tex_px_per_m=p.tex_px_per_m,
                specular=p.specular,
            )
            out.append(q)
        return out


def _jitter(rng: np.random.Generator, rgb: tuple[float, float, float], amount: float = 0.08) -> np.ndarray:
    return np.clip(
        np.asarray(rgb, np.float32) + rng.uniform(-amount, amount, 3).astype(np.float32), 0.02, 1.0
    )


def _box(
    color: np.ndarray, center: tuple[float, float, float], half: tuple[float, float, float], **kw: Any
) -> Primitive:
    return Primitive(
        "box",
        color,
        center=np.asarray(center, float),
        size=np.asarray(half, float),
        entity=ENTITY_OBJECT,
        **kw,
    )  # type: ignore[arg-type]


def _cylinder(color: Any, z: float, radius: float, half_height: float, **kw: Any) -> Primitive:
    """An upright cylinder of the object centred at height ``z`` on its axis."""
    return Primitive(
        "cylinder",
        color,
        center=np.array([0, 0, z]),
        size=np.array([radius, radius, half_height]),
        entity=ENTITY_OBJECT,
        **kw,
    )


def make_object(name: str, rng: np.random.Generator) -> ObjectModel:
    """Build ``name`` (one of :data:`GRID_OBJECTS` or :data:`APPROACH_OBJECTS`) with varied colour/texture."""
    if name not in SIZES_M:
        from pipelines.common.errors import HandoverStudioError

        raise HandoverStudioError(f"unknown object {name!r}; valid: {', '.join(SIZES_M)}")
    w, d, h = SIZES_M[name]
    scale = rng.uniform(0.95, 1.05)
    w, d, h = w * scale, d * scale, h * scale
    parts: list[Primitive] = []
    if name == "suitcase":
        palette = [(0.15, 0.17, 0.22), (0.45, 0.08, 0.1), (0.1, 0.25, 0.4), (0.25, 0.25, 0.25)]
        col = _jitter(rng, palette[int(rng.integers(len(palette)))], 0.04)
        parts.append(
            _box(
                col,
                (0, 0, 0),
                (w / 2, d / 2, h / 2),
                texture=textures.fabric(rng, stripes=False),
                specular=0.08,
            )
        )
        parts.append(_box(col * 0.6, (0, 0, 0), (w / 2 + 0.004, d / 2 * 0.25, h / 2 + 0.004)))  # zipper band
        parts.append(
            _box(np.array([0.1, 0.1, 0.1], np.float32), (0, 0, h / 2 + 0.02), (0.07, 0.015, 0.012))
        )  # handle
        for s in (-1, 1):
            parts.append(
                _box(
                    np.array([0.1, 0.1, 0.1], np.float32), (s * 0.06, 0, h / 2 + 0.008), (0.008, 0.012, 0.01)
                )
            )
    elif name == "basket":
        col = _jitter(rng, (0.62, 0.45, 0.25), 0.06)
        parts.append(
            _box(col, (0, 0, 0), (w / 2, d / 2, h / 2), texture=textures.wicker(rng), tex_px_per_m=400.0)
        )
        parts.append(_box(col * 0.75, (0, 0, h / 2 - 0.01), (w / 2 + 0.01, d / 2 + 0.01, 0.012)))  # rim
    elif name in ("box1", "box2"):
        base = (0.68, 0.5, 0.3) if name == "box1" else (0.6, 0.45, 0.28)
        col = _jitter(rng, base, 0.05)
        if rng.random() < 0.3:  # a white storage box now and then
            col = _jitter(rng, (0.85, 0.85, 0.82), 0.03)
        parts.append(
            _box(
                col,
                (0, 0, 0),
                (w / 2, d / 2, h / 2),
                texture=textures.cardboard(rng),
                tex_px_per_m=float(128 / max(w, d)),
            )
        )
    elif name == "cushion":
        palette = [
            (0.7, 0.2, 0.2),
            (0.25, 0.45, 0.65),
            (0.75, 0.65, 0.3),
            (0.4, 0.55, 0.35),
            (0.55, 0.4, 0.6),
        ]
        col = _jitter(rng, palette[int(rng.integers(len(palette)))], 0.05)
        tex = textures.fabric(rng, stripes=bool(rng.random() < 0.5))
        parts.append(_box(col, (0, 0, 0), (w / 2 - 0.02, d / 2 - 0.02, h / 2 * 0.7), texture=tex))
        parts.append(
            Primitive(
                "ellipsoid", col, size=np.array([w / 2, d / 2, h / 2]), texture=tex, entity=ENTITY_OBJECT
            )
        )
    elif name == "bottle":
        palette = [(0.2, 0.55, 0.3), (0.25, 0.4, 0.7), (0.85, 0.85, 0.9), (0.6, 0.15, 0.15)]
        col = _jitter(rng, palette[int(rng.integers(len(palette)))], 0.05)
        body_h = h * 0.72
        label = textures.label(rng, _jitter(rng, (0.9, 0.8, 0.3), 0.1))
        parts.append(
            _cylinder(
                col,
                -h / 2 + body_h / 2,
                w / 2,
                body_h / 2,
                texture=label,
                tex_px_per_m=float(128 / (np.pi * w)),
                specular=0.35,
            )
        )
        neck_h = (h - body_h) * 0.4
        parts.append(_cylinder(col, -h / 2 + body_h + neck_h, w * 0.22, neck_h, specular=0.3))
        cap_h = (h - body_h) * 0.1
        parts.append(_cylinder(_jitter(rng, (0.9, 0.9, 0.9), 0.1), h / 2 - cap_h, w * 0.25, cap_h))
    elif name == "cup":
        palette = [(0.72, 0.06, 0.07), (0.12, 0.25, 0.7), (0.1, 0.5, 0.2)]
        col = _jitter(rng, palette[int(rng.integers(len(palette)))], 0.03)
        rim_h = h * 0.05
        parts.append(_cylinder(col, -rim_h / 2, w / 2 * 0.9, (h - rim_h) / 2, specular=0.25))
        parts.append(_cylinder(_jitter(rng, (0.93, 0.93, 0.93), 0.03), h / 2 - rim_h / 2, w / 2, rim_h / 2))
    elif name == "block":
        col = _jitter(rng, (0.78, 0.6, 0.38), 0.06)
        parts.append(
            _box(
                col,
                (0, 0, 0),
                (w / 2, d / 2, h / 2),
                texture=textures.holes(textures.wood(rng), n=2),
                tex_px_per_m=float(128 / h),
            )
        )
    elif name == "joystick":
        col = _jitter(rng, (0.12, 0.12, 0.14), 0.04)
        base_h = h * 0.3
        parts.append(_box(col, (0, 0, -h / 2 + base_h / 2), (w / 2, d / 2, base_h / 2), specular=0.2))
        parts.append(
            Primitive(
                "cylinder",
                col * 1.5,
                center=np.array([0, 0, -h / 2 + base_h + h * 0.25]),
                size=np.array([0.011, 0.011, h * 0.25]),
                entity=ENTITY_OBJECT,
            )
        )
        parts.append(
            Primitive(
                "ellipsoid",
                _jitter(rng, (0.8, 0.1, 0.1), 0.1),
                center=np.array([0, 0, h / 2 - 0.022]),
                size=np.array([0.022, 0.022, 0.022]),
                specular=0.4,
                entity=ENTITY_OBJECT,
            )
        )
        parts.append(
            _box(
                _jitter(rng, (0.2, 0.3, 0.8), 0.1),
                (w * 0.28, d * 0.2, -h / 2 + base_h + 0.004),
                (0.012, 0.012, 0.006),
            )
        )
    elif name == "toy":  # a rubber duck
        col = _jitter(rng, (0.95, 0.8, 0.15), 0.05)
        parts.append(
            Primitive(
                "ellipsoid",
                col,
                center=np.array([0, -0.01, -h / 2 + 0.045]),
                size=np.array([w / 2, d / 2 * 0.8, 0.045]),
                specular=0.3,
                entity=ENTITY_OBJECT,
            )
        )
        parts.append(
            Primitive(
                "ellipsoid",
                col,
                center=np.array([0, d * 0.15, h / 2 - 0.038]),
                size=np.array([0.038, 0.038, 0.038]),
                specular=0.3,
                entity=ENTITY_OBJECT,
            )
        )
        parts.append(
            Primitive(
                "ellipsoid",
                np.array([0.95, 0.45, 0.1], np.float32),
                center=np.array([0, d * 0.15 + 0.04, h / 2 - 0.045]),
                size=np.array([0.014, 0.022, 0.008]),
                entity=ENTITY_OBJECT,
            )
        )
    return ObjectModel(name, np.array([w, d, h]), parts)
