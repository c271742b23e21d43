"""The ray-casting inner loop, compiled with numba: per primitive, per pixel of its window.

Primitives arrive packed (camera frame) by ``Renderer._pack``: ``fparams (P, 40)`` =
``Rc`` (local->camera, row-major 9), centre (3), size (3), capsule ends a (3), b (3), colour (3),
specular, texture px/m, then per-primitive constants of the intersection tests: local ray origin (3),
1 / size (3), capsule baba, baoa, oaoa, c (4), ellipsoid origin in unit-sphere space (3) and its c; ``iparams (P, 10)`` = kind, inside, entity, part, texture id, has face colours,
then unused; ``face (P, 6, 4)`` = per-face colour (3) and texture id (for the room's inside box).
Textures are concatenated in ``tex_data (N, 3)`` with ``tex_info (T, 3)`` = offset, height, width.
Lighting (camera frame) ``light (16,)`` = key dir (3), key, sky, ground, up (3), point pos (3), point,
falloff, unused (2).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

KIND_ELLIPSOID, KIND_CAPSULE, KIND_BOX, KIND_CYLINDER = 0, 1, 2, 3
NEAR = 0.03
INF = np.inf


@njit(cache=True, inline="always")
def _sphere_t(dx: float, dy: float, dz: float, cx: float, cy: float, cz: float, r: float) -> float:
    b = dx * cx + dy * cy + dz * cz
    h = b * b - (cx * cx + cy * cy + cz * cz - r * r)
    if h < 0.0:
        return INF
    t = b - math.sqrt(h)
    return t if t > NEAR else INF


@njit(cache=True, inline="always", fastmath=True, error_model="numpy")
def _intersect(kind: int, inside: int, f: np.ndarray, dx: float, dy: float, dz: float) -> float:
    if kind == KIND_CAPSULE:
        ax, ay, az = f[15], f[16], f[17]
        bx, by, bz = f[18], f[19], f[20]
        r = f[12]
        bax, bay, baz = bx - ax, by - ay, bz - az
        baba, baoa = f[32], f[33]  # per-primitive constants (see pack)
        bard = bax * dx + bay * dy + baz * dz
        rdoa = -(dx * ax + dy * ay + dz * az)
        a = baba - bard * bard
        b = baba * rdoa - baoa * bard
        c = f[35]  # baba * oaoa - baoa^2 - r^2 baba
        h = b * b - a * c
        if h < 0.0:  # misses the infinite cylinder, hence the capsule
            return INF
        best = INF
        if a > 1e-12:
            t = (-b - math.sqrt(h)) / a
            y = baoa + t * bard
            if 0.0 < y < baba and t > NEAR:
                best = t
        if best == INF:  # only the end caps can be nearer when the body is missed
            t1 = _sphere_t(dx, dy, dz, ax, ay, az, r)
            t2 = _sphere_t(dx, dy, dz, bx, by, bz, r)
            best = min(t1, t2)
        return best
    # local ray: o = -Rc^T c (precomputed), d = Rc^T d
    ox, oy, oz = f[26], f[27], f[28]
    lx = f[0] * dx + f[3] * dy + f[6] * dz
    ly = f[1] * dx + f[4] * dy + f[7] * dz
    lz = f[2] * dx + f[5] * dy + f[8] * dz
    sx, sy, sz = f[12], f[13], f[14]
    if kind == KIND_ELLIPSOID:
        ox, oy, oz = f[36], f[37], f[38]  # the origin in the unit-sphere frame
        lx, ly, lz = lx * f[29], ly * f[30], lz * f[31]
        a = lx * lx + ly * ly + lz * lz
        b = lx * ox + ly * oy + lz * oz
        c = f[39]
        h = b * b - a * c
        if h < 0.0:
            return INF
        t = (-b - math.sqrt(h)) / a
        return t if t > NEAR else INF
    if kind == KIND_BOX:
        # slabs, unrolled (a zero direction component gives +-inf, which the min/max handle)
        ix = 1.0 / lx if lx != 0.0 else 1e30
        iy = 1.0 / ly if ly != 0.0 else 1e30
        iz = 1.0 / lz if lz != 0.0 else 1e30
        t1, t2 = (-sx - ox) * ix, (sx - ox) * ix
        tmin, tmax = min(t1, t2), max(t1, t2)
        t1, t2 = (-sy - oy) * iy, (sy - oy) * iy
        tmin, tmax = max(tmin, min(t1, t2)), min(tmax, max(t1, t2))
        t1, t2 = (-sz - oz) * iz, (sz - oz) * iz
        tmin, tmax = max(tmin, min(t1, t2)), min(tmax, max(t1, t2))
        if inside:
            return tmax if tmax > NEAR else INF
        if tmax >= tmin and tmin > NEAR:
            return tmin
        return INF
    # cylinder along local z: radius sx, half height sz
    best = INF
    a = lx * lx + ly * ly
    if a > 1e-12:
        b = lx * ox + ly * oy
        c = ox * ox + oy * oy - sx * sx
        h = b * b - a * c
        if h >= 0.0:
            t = (-b - math.sqrt(h)) / a
            z = oz + t * lz
            if t > NEAR and abs(z) <= sz:
                best = t
    if abs(lz) > 1e-12:
        for s in (-sz, sz):
            t = (s - oz) / lz
            if NEAR < t < best:
                x = ox + t * lx
                y = oy + t * ly
                if x * x + y * y <= sx * sx:
                    best = t
    return best


@njit(cache=True, inline="always", fastmath=True, error_model="numpy")
def _surface(
    kind: int, inside: int, f: np.ndarray, px: float, py: float, pz: float, need_uv: bool
) -> tuple[float, float, float, float, float, int]:
    """Normal (camera frame), texture coordinates (m) and face index (boxes) at a hit point."""
    if kind == KIND_CAPSULE:
        ax, ay, az = f[15], f[16], f[17]
        bax, bay, baz = f[18] - ax, f[19] - ay, f[20] - az
        baba = bax * bax + bay * bay + baz * baz
        s = ((px - ax) * bax + (py - ay) * bay + (pz - az) * baz) / baba
        s = min(1.0, max(0.0, s))
        nx, ny, nz = px - ax - s * bax, py - ay - s * bay, pz - az - s * baz
        n = math.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
        return nx / n, ny / n, nz / n, 0.0, 0.0, -1
    qx, qy, qz = px - f[9], py - f[10], pz - f[11]
    lx = f[0] * qx + f[3] * qy + f[6] * qz
    ly = f[1] * qx + f[4] * qy + f[7] * qz
    lz = f[2] * qx + f[5] * qy + f[8] * qz
    sx, sy, sz = f[12], f[13], f[14]
    face = -1
    if kind == KIND_ELLIPSOID:
        mx, my, mz = lx / (sx * sx), ly / (sy * sy), lz / (sz * sz)
        u = math.atan2(ly, lx) * sx if need_uv else 0.0  # atan2 is dear: only for textured surfaces
        v = lz
    elif kind == KIND_BOX:
        ax_, ay_, az_ = abs(lx / sx), abs(ly / sy), abs(lz / sz)
        mx = my = mz = 0.0
        if ax_ >= ay_ and ax_ >= az_:
            mx = 1.0 if lx > 0 else -1.0
            face = 0 if lx < 0 else 1
            u, v = ly + sy, lz + sz
        elif ay_ >= az_:
            my = 1.0 if ly > 0 else -1.0
            face = 2 if ly < 0 else 3
            u, v = lx + sx, lz + sz
        else:
            mz = 1.0 if lz > 0 else -1.0
            face = 4 if lz < 0 else 5
            u, v = lx + sx, ly + sy
        if inside:
            mx, my, mz = -mx, -my, -mz
    else:
        side = abs(math.sqrt(lx * lx + ly * ly) - sx) < abs(sz - abs(lz))
        if side:
            mx, my, mz = lx, ly, 0.0
            u = (math.atan2(ly, lx) * sx + math.pi * sx) if need_uv else 0.0
            v = lz + sz
        else:
            mx, my, mz = 0.0, 0.0, (1.0 if lz > 0 else -1.0)
            u, v = lx + sx, ly + sy
    nx = f[0] * mx + f[1] * my + f[2] * mz
    ny = f[3] * mx + f[4] * my + f[5] * mz
    nz = f[6] * mx + f[7] * my + f[8] * mz
    n = math.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
    return nx / n, ny / n, nz / n, u, v, face


@njit(cache=True, fastmath=True, error_model="numpy")
def render_kernel(
    rays: np.ndarray,
    fparams: np.ndarray,
    iparams: np.ndarray,
    face: np.ndarray,
    bboxes: np.ndarray,
    tex_data: np.ndarray,
    tex_info: np.ndarray,
    light: np.ndarray,
    color: np.ndarray,
    depth: np.ndarray,
    dist: np.ndarray,
    entity: np.ndarray,
    part: np.ndarray,
    sil: np.ndarray,
    sil_bits: int,
) -> None:
    kx, ky, kz, key, sky, ground = light[0], light[1], light[2], light[3], light[4], light[5]
    ux, uy, uz = light[6], light[7], light[8]
    lpx, lpy, lpz, lpow, lfall = light[9], light[10], light[11], light[12], light[13]
    for k in range(fparams.shape[0]):
        f = fparams[k]
        kind, inside, ent, prt, tex_id, has_face = (
            iparams[k, 0],
            iparams[k, 1],
            iparams[k, 2],
            iparams[k, 3],
            iparams[k, 4],
            iparams[k, 5],
        )
        x0, y0, x1, y1 = bboxes[k, 0], bboxes[k, 1], bboxes[k, 2], bboxes[k, 3]
        bit = (1 << ent) if (sil_bits >> ent) & 1 else 0
        need_uv = tex_id >= 0 or has_face != 0
        for i in range(y0, y1):
            for j in range(x0, x1):
                dx, dy, dz = rays[i, j, 0], rays[i, j, 1], rays[i, j, 2]
                t = _intersect(kind, inside, f, dx, dy, dz)
                if t == INF:
                    continue
                if bit:
                    sil[i, j] |= bit
                if t >= dist[i, j]:
                    continue
                px, py, pz = t * dx, t * dy, t * dz
                nx, ny, nz, u, v, fc = _surface(kind, inside, f, px, py, pz, need_uv)
                cr, cg, cb = f[21], f[22], f[23]
                tid = tex_id
                if has_face and fc >= 0:
                    cr, cg, cb = face[k, fc, 0], face[k, fc, 1], face[k, fc, 2]
                    tid = int(face[k, fc, 3])
                if tid >= 0:
                    off, th, tw = tex_info[tid, 0], tex_info[tid, 1], tex_info[tid, 2]
                    iu = int(math.floor(u * f[25])) % tw
                    iv = int(math.floor(v * f[25])) % th
                    ti = off + iv * tw + iu
                    cr *= tex_data[ti, 0]
                    cg *= tex_data[ti, 1]
                    cb *= tex_data[ti, 2]
                ndl = max(0.0, nx * kx + ny * ky + nz * kz)
                hemi = ground + (sky - ground) * (0.5 + 0.5 * (nx * ux + ny * uy + nz * uz))
                lx, ly, lz = lpx - px, lpy - py, lpz - pz
                d2 = lx * lx + ly * ly + lz * lz
                ndp = max(0.0, (nx * lx + ny * ly + nz * lz) / math.sqrt(d2 + 1e-6))
                shade = hemi + key * ndl + lpow * ndp / (1.0 + d2 / (lfall * lfall))
                spec = 0.0
                if f[24] > 0.0:
                    hx, hy, hz = kx - dx, ky - dy, kz - dz
                    hn = math.sqrt(hx * hx + hy * hy + hz * hz) + 1e-9
                    s = max(0.0, (nx * hx + ny * hy + nz * hz) / hn)
                    spec = f[24] * s**24
                color[i, j, 0] = cr * shade + spec
                color[i, j, 1] = cg * shade + spec
                color[i, j, 2] = cb * shade + spec
                dist[i, j] = t
                depth[i, j] = pz
                entity[i, j] = ent
                part[i, j] = prt
