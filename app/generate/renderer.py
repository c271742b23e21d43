"""Analytic ray casting of shaded primitives (ellipsoids, capsules, boxes, cylinders), vectorised over pixels.

Speed comes from three habits: every primitive is intersected only with the rays inside its projected
bounding box; the static background (the room) is rendered once per camera pose and copied; shading
and texturing run only on the pixels a primitive actually wins in the depth test.

Geometry is given in the world frame; :meth:`Renderer.render` takes ``T_cam_world`` (4x4, the optical
frame: x right, y down, z forward). Depth is the optical-frame ``z`` in metres (0 = no surface), as an
RGB-D camera reports it. Colours are linear-ish ``float32`` in 0..1 until the sensor model turns them
into ``uint8``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from app.generate.camera_rays import camera_rays, project_points
from app.generate.kernel import KIND_BOX, KIND_CAPSULE, KIND_CYLINDER, KIND_ELLIPSOID, render_kernel
from pipelines.common.types import CameraModel

ENTITY_BACKGROUND = 0
ENTITY_PERSON = 1
ENTITY_OBJECT = 2
ENTITY_ROBOT = 3
ENTITY_NAMES = {
    ENTITY_BACKGROUND: "background",
    ENTITY_PERSON: "person",
    ENTITY_OBJECT: "object",
    ENTITY_ROBOT: "robot",
}

NEAR_M = 0.03


@dataclass
class Primitive:
    """One solid. ``R`` (3x3, local->world) and ``center`` place it; ``size`` means, by ``kind``:
    ellipsoid: the three radii; box: the three half extents; cylinder: (radius, radius, half height along
    local z); capsule: (radius, 0, 0) with the segment ``a``-``b`` (world) as its axis.
    ``inside`` renders a box from within (a room). ``texture`` (h, w, 3) multiplies the colour, sampled
    at ``tex_px_per_m`` on the local coordinates; ``part`` is a free small id kept in the part buffer.
    """

    kind: str
    color: np.ndarray
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    size: np.ndarray = field(default_factory=lambda: np.ones(3) * 0.1)
    a: np.ndarray | None = None
    b: np.ndarray | None = None
    entity: int = ENTITY_PERSON
    part: int = 0
    texture: np.ndarray | None = None
    tex_px_per_m: float = 256.0
    specular: float = 0.0
    inside: bool = False
    face_colors: np.ndarray | None = None  # (6, 3) for an inside box: -x, +x, -y, +y, -z, +z faces
    face_textures: tuple[np.ndarray | None, ...] | None = None


@dataclass
class Light:
    """A key light (direction towards the light, world frame), hemispheric ambient and a point light."""

    key_dir_world: np.ndarray = field(default_factory=lambda: np.array([-0.4, 0.3, 0.85]))
    key: float = 0.55
    sky: float = 0.55
    ground: float = 0.28
    point_world: np.ndarray = field(default_factory=lambda: np.array([0.5, 0.0, 2.6]))
    point: float = 0.35
    point_falloff_m: float = 2.5


@dataclass
class Layer:
    """A rendered image: ``color (H,W,3) float32``, ``depth (H,W) float32`` z metres (0 = none),
    ``entity``/``part`` ``(H,W) uint8`` and, per entity asked for, its unoccluded silhouette."""

    color: np.ndarray
    depth: np.ndarray
    entity: np.ndarray
    part: np.ndarray
    dist: np.ndarray  # ray distance (m), inf where nothing was hit: the depth test runs on it
    silhouettes: dict[int, np.ndarray] = field(default_factory=dict)

    def copy(self) -> Layer:
        return Layer(
            self.color.copy(), self.depth.copy(), self.entity.copy(), self.part.copy(), self.dist.copy(), {}
        )

    def mask(self, entity: int) -> np.ndarray:
        return self.entity == entity


def _to_cam(T_cam_world: np.ndarray, p: np.ndarray) -> np.ndarray:
    return T_cam_world[:3, :3] @ np.asarray(p, dtype=float) + T_cam_world[:3, 3]


class Renderer:
    """Ray caster for one camera. ``rays`` are precomputed once; ``render`` draws primitives over a layer."""

    def __init__(self, camera: CameraModel, *, light: Light | None = None) -> None:
        self.camera = camera
        self.rays = camera_rays(camera)
        self.light = light or Light()
        self.H, self.W = camera.height, camera.width
        self._tex_cache: tuple[tuple[int, ...], np.ndarray, np.ndarray, list[np.ndarray]] | None = None

    # ----------------------------------------------------------------------------------- layers
    def empty_layer(self) -> Layer:
        H, W = self.H, self.W
        return Layer(
            np.zeros((H, W, 3), np.float32),
            np.zeros((H, W), np.float32),
            np.zeros((H, W), np.uint8),
            np.zeros((H, W), np.uint8),
            np.full((H, W), np.inf, np.float32),
        )

    def render(
        self,
        prims: list[Primitive],
        T_cam_world: np.ndarray,
        base: Layer | None = None,
        *,
        silhouette_entities: tuple[int, ...] = (),
    ) -> Layer:
        """Draw ``prims`` seen from ``T_cam_world`` over a copy of ``base`` (or an empty layer)."""
        layer = base.copy() if base is not None else self.empty_layer()
        bbs, dist_c = self.windows(prims, T_cam_world)
        # front to back: nearer surfaces win the depth test first, so hidden pixels are never shaded
        dist_c[[p.inside for p in prims]] = np.inf
        order = np.argsort(dist_c, kind="stable")
        keep = [int(k) for k in order if bbs[k] is not None]
        sil = np.zeros((self.H, self.W), np.uint8)
        bits = 0
        for e in silhouette_entities:
            bits |= 1 << e
        if keep:
            fp, ip, face, tex_data, tex_info = self._pack([prims[k] for k in keep], T_cam_world)
            boxes = np.array([bbs[k] for k in keep], np.int64)
            render_kernel(
                self.rays,
                fp,
                ip,
                face,
                boxes,
                tex_data,
                tex_info,
                self._light_params(T_cam_world),
                layer.color,
                layer.depth,
                layer.dist,
                layer.entity,
                layer.part,
                sil,
                bits,
            )
        for e in silhouette_entities:
            layer.silhouettes[e] = (sil & (1 << e)) > 0
        return layer

    def floor_shadow(
        self,
        layer: Layer,
        T_cam_world: np.ndarray,
        center_xy: np.ndarray,
        radii_xy: np.ndarray,
        strength: float = 0.45,
    ) -> None:
        """Darken the visible floor (world z = 0) around ``center_xy`` with a soft elliptical contact shadow."""
        cx, cy = float(center_xy[0]), float(center_xy[1])
        rx, ry = float(radii_xy[0]) * 1.8, float(radii_xy[1]) * 1.8
        bb = self.bboxes(
            [Primitive("box", np.zeros(3), center=np.array([cx, cy, 0.0]), size=np.array([rx, ry, 0.01]))],
            T_cam_world,
        )[0]
        if bb is None:
            return
        x0, y0, x1, y1 = bb
        ent = layer.entity[y0:y1, x0:x1]
        dist = layer.dist[y0:y1, x0:x1]
        sel = (ent == ENTITY_BACKGROUND) & np.isfinite(dist)
        if not sel.any():
            return
        R_wc = T_cam_world[:3, :3].T
        eye = -R_wc @ T_cam_world[:3, 3]
        p = (self.rays[y0:y1, x0:x1][sel] * dist[sel][:, None]) @ R_wc.T + eye
        on_floor = np.abs(p[:, 2]) < 0.01
        w = np.exp(-(((p[:, 0] - cx) / radii_xy[0]) ** 2 + ((p[:, 1] - cy) / radii_xy[1]) ** 2)) * on_floor
        win = layer.color[y0:y1, x0:x1]
        win[sel] *= (1.0 - strength * w)[:, None].astype(np.float32)

    def _light_params(self, Tcw: np.ndarray) -> np.ndarray:
        L = self.light
        R = Tcw[:3, :3]
        key = R @ (L.key_dir_world / np.linalg.norm(L.key_dir_world))
        out = np.zeros(16)
        out[0:3] = key
        out[3:6] = (L.key, L.sky, L.ground)
        out[6:9] = R @ np.array([0.0, 0.0, 1.0])
        out[9:12] = _to_cam(Tcw, L.point_world)
        out[12:14] = (L.point, L.point_falloff_m)
        return out

    def _pack(self, prims: list[Primitive], Tcw: np.ndarray) -> tuple[np.ndarray, ...]:
        P = len(prims)
        fp = np.zeros((P, 40))
        ip = np.full((P, 10), -1, np.int64)
        face = np.zeros((P, 6, 4))
        textures: list[np.ndarray] = []
        tex_ids: dict[int, int] = {}

        def tid(t: np.ndarray | None) -> int:
            if t is None:
                return -1
            if id(t) not in tex_ids:
                tex_ids[id(t)] = len(textures)
                textures.append(t)
            return tex_ids[id(t)]

        R = Tcw[:3, :3]
        kinds = {
            "ellipsoid": KIND_ELLIPSOID,
            "capsule": KIND_CAPSULE,
            "box": KIND_BOX,
            "cylinder": KIND_CYLINDER,
        }
        for k, p in enumerate(prims):
            fp[k, 0:9] = (R @ p.R).ravel()
            fp[k, 9:12] = _to_cam(Tcw, p.center)
            fp[k, 12:15] = p.size
            if p.kind == "capsule":
                assert p.a is not None and p.b is not None
                fp[k, 15:18] = _to_cam(Tcw, p.a)
                fp[k, 18:21] = _to_cam(Tcw, p.b)
            fp[k, 21:24] = p.color
            fp[k, 24] = p.specular
            fp[k, 25] = p.tex_px_per_m
            Rc = fp[k, 0:9].reshape(3, 3)
            o = -(Rc.T @ fp[k, 9:12])
            fp[k, 26:29] = o
            inv_s = 1.0 / np.maximum(np.abs(np.asarray(p.size, float)), 1e-12)
            fp[k, 29:32] = inv_s
            if p.kind == "capsule":
                a, b = fp[k, 15:18], fp[k, 18:21]
                ba = b - a
                baba, baoa, oaoa = float(ba @ ba), float(-(ba @ a)), float(a @ a)
                r = float(p.size[0])
                fp[k, 32:36] = (baba, baoa, oaoa, baba * oaoa - baoa * baoa - r * r * baba)
            os_ = o * inv_s
            fp[k, 36:39] = os_
            fp[k, 39] = float(os_ @ os_) - 1.0
            if p.kind not in kinds:
                raise ValueError(f"unknown primitive kind {p.kind!r}")
            ip[k, :6] = (kinds[p.kind], int(p.inside), p.entity, p.part, tid(p.texture), 0)
            if p.face_colors is not None or p.face_textures is not None:
                ip[k, 5] = 1
                for fc in range(6):
                    face[k, fc, :3] = p.color if p.face_colors is None else p.face_colors[fc]
                    face[k, fc, 3] = tid(p.face_textures[fc] if p.face_textures is not None else p.texture)
        key = tuple(id(t) for t in textures)
        if self._tex_cache is None or self._tex_cache[0] != key:
            if textures:
                data = np.concatenate([t.reshape(-1, 3) for t in textures]).astype(np.float32)
                offs = np.cumsum([0] + [t.shape[0] * t.shape[1] for t in textures])[:-1]
                info = np.array(
                    [[o, t.shape[0], t.shape[1]] for o, t in zip(offs, textures, strict=True)], np.int64
                )
            else:
                data, info = np.ones((1, 3), np.float32), np.zeros((1, 3), np.int64)
            self._tex_cache = (key, data, info, textures)
        return fp, ip, face, self._tex_cache[1], self._tex_cache[2]

    # ----------------------------------------------------------------------------------- one prim
    def bboxes(self, prims: list[Primitive], Tcw: np.ndarray) -> list[tuple[int, int, int, int] | None]:
        """Pixel windows ``(x0, y0, x1, y1)`` of the primitives (see :meth:`windows`)."""
        return self.windows(prims, Tcw)[0]

    def windows(
        self, prims: list[Primitive], Tcw: np.ndarray
    ) -> tuple[list[tuple[int, int, int, int] | None], np.ndarray]:
        """Pixel windows ``(x0, y0, x1, y1)`` that contain each primitive's image (None: not visible).

        Each primitive's oriented bounding box is sampled (corners; for a fisheye also edge midpoints and
        face centres, since straight edges bow outwards) and all samples are projected in one call. Also
        returns each box centre's distance from the camera (for front-to-back drawing).
        """
        if not prims:
            return [], np.zeros(0)
        fisheye = self.camera.distortion_model == "equidistant"
        grid = _OBB_GRID_FISHEYE if fisheye else _OBB_GRID
        pts = np.empty((len(prims), len(grid), 3))
        for k, prim in enumerate(prims):
            R, c, half = _obb(prim)
            pts[k] = (grid * half) @ R.T + c
        flat = pts.reshape(-1, 3) @ Tcw[:3, :3].T + Tcw[:3, 3]
        uv = project_points(self.camera, flat).reshape(len(prims), len(grid), 2)
        z = flat[:, 2].reshape(len(prims), len(grid))
        m = 2.0 + (0.012 * max(self.W, self.H) if fisheye else 0.0)
        full = (0, 0, self.W, self.H)
        P = len(prims)
        pk_all = flat.reshape(P, len(grid), 3)
        # the common case for all primitives at once; the loop below only patches the exceptions
        with warnings.catch_warnings():  # primitives behind the camera have all-NaN samples: patched below
            warnings.simplefilter("ignore", RuntimeWarning)
            lo = np.floor(np.nanmin(uv, axis=1) - m)
            hi = np.ceil(np.nanmax(uv, axis=1) + m) + 1
        finite = np.isfinite(uv).all(axis=(1, 2)).tolist()
        in_front = (z > NEAR_M).all(axis=1).tolist()
        behind = (z <= NEAR_M).all(axis=1).tolist()
        close = (np.linalg.norm(pk_all, axis=2) < 0.05).any(axis=1).tolist() if fisheye else [False] * P
        lo_l, hi_l = lo.tolist(), hi.tolist()
        out: list[tuple[int, int, int, int] | None] = []
        for k, prim in enumerate(prims):
            if prim.inside:
                out.append(full)
                continue
            if not fisheye and behind[k]:
                out.append(None)
                continue
            if not fisheye and not in_front[k]:
                # straddles the near plane: the visible part is the hull of the corners in front and
                # the points where the box's edges cross the plane
                pk = pk_all[k]
                front = z[k] > NEAR_M
                ea, eb = pk[_EDGES[:, 0]], pk[_EDGES[:, 1]]
                cross = front[_EDGES[:, 0]] != front[_EDGES[:, 1]]
                t = (NEAR_M * 1.01 - ea[cross, 2]) / (eb[cross, 2] - ea[cross, 2])
                cut = ea[cross] + t[:, None] * (eb[cross] - ea[cross])
                uk = project_points(self.camera, np.concatenate([pk[front], cut]))
                if not np.all(np.isfinite(uk)):
                    out.append(full)
                    continue
                (lx, ly), (hx, hy) = np.floor(uk.min(0) - m).tolist(), (np.ceil(uk.max(0) + m) + 1).tolist()
            elif not finite[k] or close[k]:
                out.append(full)
                continue
            else:
                (lx, ly), (hx, hy) = lo_l[k], hi_l[k]
            x0, y0 = max(0, int(lx)), max(0, int(ly))
            x1, y1 = min(self.W, int(hx)), min(self.H, int(hy))
            out.append((x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None)
        return out, np.linalg.norm(pk_all.mean(axis=1), axis=1)


# --------------------------------------------------------------------------------------- helpers
_OBB_GRID = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
# the 12 edges of the 8-corner grid (corners differ in one coordinate)
_EDGES = np.array(
    [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(_OBB_GRID[i] != _OBB_GRID[j]) == 1]
)
_OBB_GRID_FISHEYE = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)], float)


def _obb(prim: Primitive) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented bounding box (R world<-box, centre, half extents) of a primitive."""
    if prim.kind == "capsule":
        assert prim.a is not None and prim.b is not None
        a, b = np.asarray(prim.a, float), np.asarray(prim.b, float)
        r = float(prim.size[0])
        ax = b - a
        L = float(np.linalg.norm(ax))
        z = ax / L if L > 1e-9 else np.array([0.0, 0.0, 1.0])
        x = np.cross(z, [0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z], axis=1)
        return R, (a + b) / 2, np.array([r, r, L / 2 + r])
    return np.asarray(prim.R, float), np.asarray(prim.center, float), np.asarray(prim.size, float)


def inv_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (or a stack ``(..., 4, 4)``) without a general matrix inverse."""
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """``T_cam_world`` of an optical frame at ``eye`` looking at ``target`` (z forward, y down)."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_world_cam = np.stack([x, y, z], axis=1)
    T = np.eye(4)
    T[:3, :3] = R_world_cam.T
    T[:3, 3] = -R_world_cam.T @ eye
    return T
