"""Geometric depth segmentation inside an ROI (fast-perception paper, section 3.2.2).

As in the paper's reference [12] (Furrer et al.), a pixel is a segment boundary where the depth jumps
(a discontinuity relative to its depth) or where the surface folds inwards (a concave edge: the normals
of neighbours diverge and the neighbour lies in front of the pixel's tangent plane). The connected
regions between boundaries are the segments; the object's segment is the one that best overlaps the
filter's predicted box, with ``merge_parts`` together with the segments at its depth that complete it
(an object of parts, or one the hand cuts across, is several segments). Its minimum oriented box
(``cv2.minAreaRect``) and tight axis-aligned box are the measurement, and its pixels back-projected give
the object's point cloud for grasping.

The ROI is the previous depth box, grown to hold the filter's predicted box too, padded by the largest
image displacement a 1 m/s relative motion can cause in one frame at the object's distance; the
previous box is reset to the filter estimate when the two diverge. A segment that spans the ROI (reaches
two opposite sides inside the image) is larger than the object can be and is never chosen.
Points use the pinhole ``K`` of the depth camera (the ROI is small; distortion is neglected there).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipelines.common.boxes import centre, iou_pair, pixel_rect, union_box
from pipelines.common.types import CameraModel, Frame


@dataclass(frozen=True)
class DepthSegment:
    """The object's segment: boxes in full-image pixels, its mask inside ``roi_xywh`` and its points."""

    box_xywh: np.ndarray
    oriented_box: tuple[
        tuple[float, float], tuple[float, float], float
    ]  # cv2.minAreaRect: centre, size, angle
    roi_xywh: np.ndarray
    mask_roi: np.ndarray  # bool, ROI-sized
    points_m: np.ndarray  # (N, 3) camera frame
    distance_m: float  # median depth of the segment


def roi_padding_px(fx: float, distance_m: float, dt_s: float, *, max_speed_m_s: float = 1.0) -> float:
    """Image displacement (px) of a point at ``distance_m`` moving ``max_speed_m_s`` sideways for ``dt_s``."""
    return fx * max_speed_m_s * dt_s / max(distance_m, 0.1)


def metric_size(wh_px: np.ndarray, distance_m: float, fx: float, fy: float) -> np.ndarray:
    """The width and height in metres of a box ``wh_px`` seen at ``distance_m`` (pinhole camera)."""
    return np.asarray(wh_px, dtype=np.float64) * distance_m / np.array([fx, fy])


def image_size(size_m: np.ndarray, distance_m: float, fx: float, fy: float) -> np.ndarray:
    """The box size in pixels of an object ``size_m`` wide and high at ``distance_m``: the inverse of
    :func:`metric_size`."""
    return np.asarray(size_m, dtype=np.float64) * np.array([fx, fy]) / max(distance_m, 0.1)


def box_distance(
    depth_m: np.ndarray, box_xywh: np.ndarray, *, central: float = 0.5, percentile: float = 25.0
) -> float | None:
    """The object's distance from the depth inside a box: the ``percentile`` of the valid depth in the
    box's central ``central`` fraction (width and height), without segmenting. The object is what the
    box is centred on and the nearest large thing in it, so a low percentile stays on it where the
    centre shows background through a gap; a hand holding it is at its distance. None when fewer than
    4 valid pixels lie there (the box off the image, or no depth returns)."""
    x, y, w, h = (float(v) for v in box_xywh)
    H, W = depth_m.shape[:2]
    x0, x1 = int(max(x + w * (1 - central) / 2, 0)), int(min(x + w * (1 + central) / 2, W))
    y0, y1 = int(max(y + h * (1 - central) / 2, 0)), int(min(y + h * (1 + central) / 2, H))
    if x1 <= x0 or y1 <= y0:
        return None
    v = depth_m[y0:y1, x0:x1]
    v = v[np.isfinite(v) & (v > 0)]
    if v.size < 4:
        return None
    return float(np.percentile(v, percentile))


def box_point(box_xywh: np.ndarray, K: np.ndarray, distance_m: float) -> np.ndarray:
    """The object's position (camera frame, m) without a segment: the box's centre back-projected to
    ``distance_m`` (its :func:`box_distance`) through the pinhole ``K``."""
    cx, cy = (float(v) for v in centre(box_xywh))
    d = float(distance_m)
    return np.array([(cx - K[0, 2]) * d / K[0, 0], (cy - K[1, 2]) * d / K[1, 1], d])


def boundary_mask(
    depth_m: np.ndarray,
    K: np.ndarray,
    offset_xy: tuple[int, int] = (0, 0),
    *,
    stride: int = 1,
    jump_rel: float = 0.02,
    jump_abs_m: float = 0.01,
    concave_cos: float = 0.9,
    concave_rise: float = 0.1,
) -> np.ndarray:
    """Boundary pixels of a depth patch (``HxW`` metres): depth discontinuities and concave edges.

    ``K`` is the pinhole matrix of the full image, ``offset_xy`` the patch's top-left corner in it and
    ``stride`` the patch's sampling step (pixel ``(i, j)`` is image pixel ``offset + stride * (j, i)``).
    Invalid depth (0) counts as boundary.
    """
    z = depth_m.astype(np.float32)
    valid = np.isfinite(z) & (z > 0)
    z = np.where(valid, z, 0).astype(np.float32)
    zf = cv2.medianBlur(z, 5)
    h, w = z.shape
    u = np.arange(w, dtype=np.float32)[None, :] * stride + offset_xy[0]
    v = np.arange(h, dtype=np.float32)[:, None] * stride + offset_xy[1]
    edge = zf <= 0  # sensor dropouts (speckle) are filled by the median; only holes are boundaries
    # discontinuities to the right and below neighbours
    thr = np.maximum(jump_abs_m, jump_rel * zf)
    dzx = np.abs(np.diff(zf, axis=1))
    dzy = np.abs(np.diff(zf, axis=0))
    jx = dzx > thr[:, :-1]
    jy = dzy > thr[:-1, :]
    edge[:, :-1] |= jx
    edge[:, 1:] |= jx
    edge[:-1, :] |= jy
    edge[1:, :] |= jy
    # normals from a smoothed point grid (cross product of differences over 2 px), towards the camera;
    # raw sensor depth (mm steps, noise growing with z^2) would make every pixel a fold
    zs = cv2.GaussianBlur(zf, (0, 0), 1.5)
    # one plane per coordinate (x, y, z): numpy's reductions over a trailing axis of 3 cost several
    # times the same arithmetic written out per plane
    P = ((u - K[0, 2]) * zs / K[0, 0], (v - K[1, 2]) * zs / K[1, 1], zs)
    dPx = [np.zeros_like(zs) for _ in range(3)]
    dPy = [np.zeros_like(zs) for _ in range(3)]
    for c in range(3):
        dPx[c][:, 2:-2] = P[c][:, 4:] - P[c][:, :-4]
        dPy[c][2:-2, :] = P[c][4:, :] - P[c][:-4, :]
    n = [
        dPx[1] * dPy[2] - dPx[2] * dPy[1],
        dPx[2] * dPy[0] - dPx[0] * dPy[2],
        dPx[0] * dPy[1] - dPx[1] * dPy[0],
    ]
    norm = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) + 1e-12
    sign = np.where(n[2] > 0, -1.0, 1.0).astype(np.float32)
    n = [(nc / norm) * sign for nc in n]
    # concave: neighbour normals diverge and the neighbour is in front of this pixel's tangent plane
    s = 2  # compare at a 2-pixel stride, steadier on noisy depth
    for axis in (0, 1):
        sl_a = (slice(None, -s), slice(None)) if axis == 0 else (slice(None), slice(None, -s))
        sl_b = (slice(s, None), slice(None)) if axis == 0 else (slice(None), slice(s, None))
        na = [nc[sl_a] for nc in n]
        nb = [nc[sl_b] for nc in n]
        d = [Pc[sl_b] - Pc[sl_a] for Pc in P]
        cosang = na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2]
        rise = concave_rise * (np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) + 1e-9)
        # a fold: normals diverge, and each point lies clearly in front of the other's tangent plane
        concave = (
            (cosang < concave_cos)
            & (d[0] * na[0] + d[1] * na[1] + d[2] * na[2] > rise)
            & (-(d[0] * nb[0] + d[1] * nb[1] + d[2] * nb[2]) > rise)
        )
        edge[sl_a] |= concave
        edge[sl_b] |= concave
    return edge


def segment_object(
    depth_m: np.ndarray,
    camera: CameraModel,
    roi_xywh: np.ndarray,
    predicted_box_xywh: np.ndarray,
    *,
    min_pixels: int = 30,
    max_side_px: int = 80,
    max_points: int = 2000,
    expected_distance_m: float | None = None,
    distance_tolerance_m: float = 0.05,
    skip_roi_spanning: bool = True,
    merge_parts: bool = False,
    merge_depth_m: float = 0.1,
) -> DepthSegment | None:
    """Segment the ROI and return the segment that best overlaps ``predicted_box_xywh`` (None if none);
    with ``merge_parts``, joined by the segments within ``merge_depth_m`` of its depth that raise the
    union's overlap with the prediction (:func:`_merge_parts`).

    With ``expected_distance_m`` (the object's depth last frame) a segment's overlap is weighted by
    ``exp(-(dz / distance_tolerance_m)^2)``, so a hand passing in front of the object is not taken for it.

    With ``skip_roi_spanning`` a segment that spans the ROI, reaching two of its opposite sides (of those
    inside the image), is skipped: the ROI pads the object's boxes (``DepthSegmenter``: the last segment
    and the prediction) by the farthest it can move in a frame on each side, so a surface that crosses
    it is larger than the object (the body behind the hand, a wall, the floor). A segment leaving the ROI on two adjacent sides may be the object merged
    with the arm holding it, and is kept.

    ROIs larger than ``max_side_px`` are segmented at a stride (the object is then large in the image)
    and the chosen segment's mask is brought back to full resolution.
    """
    x0, y0, w, h = (int(v) for v in roi_xywh)
    if w < 4 or h < 4:
        return None
    patch = depth_m[y0 : y0 + h, x0 : x0 + w]
    st = max(1, int(np.ceil(max(w, h) / max_side_px)))
    sub = patch[::st, ::st]
    edge = boundary_mask(sub, camera.K, (x0, y0), stride=st)
    n, labels, stats, _ = cv2.connectedComponentsWithStats((~edge).astype(np.uint8), connectivity=4)
    ih, iw = depth_m.shape[:2]
    # the ROI's sides that lie inside the image (a segment cut by the image border may be the object)
    inner = (x0 > 0, y0 > 0, x0 + w < iw, y0 + h < ih)
    cand = _candidates(
        n, labels, stats, st, (x0, y0), inner, predicted_box_xywh, min_pixels, skip_roi_spanning
    )
    best = _best_candidate(cand, labels, stats, sub, expected_distance_m, distance_tolerance_m)
    if best < 0:
        return None
    chosen = [best]
    if merge_parts:
        chosen = _merge_parts(best, cand, stats, labels, sub, st, (x0, y0), predicted_box_xywh, merge_depth_m)
    seg = _full_resolution_mask(labels, stats, chosen, patch, st, (w, h))
    if seg is None:
        return None
    mrect, (fx0, fy0) = seg
    return _segment_from_mask(mrect, (fx0, fy0), patch, camera, roi_xywh, max_points)


def _candidates(
    n: int,
    labels: np.ndarray,
    stats: np.ndarray,
    st: int,
    origin: tuple[int, int],
    inner: tuple[bool, bool, bool, bool],
    predicted_box_xywh: np.ndarray,
    min_pixels: int,
    skip_roi_spanning: bool,
) -> list[tuple[float, int]]:
    """``(IoU with the prediction, label)`` of the segments large enough, overlapping the prediction
    and (``skip_roi_spanning``) not reaching two opposite inner sides of the ROI, best first."""
    x0, y0 = origin
    sh, sw = labels.shape
    cand: list[tuple[float, int]] = []
    for j in range(1, n):
        if stats[j, cv2.CC_STAT_AREA] * st * st < min_pixels:
            continue
        if skip_roi_spanning:
            cx, cy, cw, ch = (int(v) for v in stats[j, :4])
            left, top = cx == 0 and inner[0], cy == 0 and inner[1]
            right, bottom = cx + cw == sw and inner[2], cy + ch == sh and inner[3]
            if (left and right) or (top and bottom):
                continue
        bx, by, bw, bh = stats[j, :4] * st
        score = iou_pair((bx + x0, by + y0, bw, bh), predicted_box_xywh)
        if score > 0:
            cand.append((score, j))
    cand.sort(key=lambda c: (-c[0], c[1]))
    return cand


def _best_candidate(
    cand: list[tuple[float, int]],
    labels: np.ndarray,
    stats: np.ndarray,
    sub: np.ndarray,
    expected_distance_m: float | None,
    distance_tolerance_m: float,
) -> int:
    """The label of the highest (distance-weighted) overlap, the first one on ties (-1: none). The
    weight is at most 1, so a segment whose overlap does not beat the best weighted score needs no
    median."""
    best, best_score = -1, 0.0
    for score, j in cand:
        if score < best_score:
            break
        if expected_distance_m is not None:
            cx, cy, cw, ch = (int(v) for v in stats[j, :4])
            zj = float(np.median(sub[cy : cy + ch, cx : cx + cw][labels[cy : cy + ch, cx : cx + cw] == j]))
            score *= float(np.exp(-(((zj - expected_distance_m) / distance_tolerance_m) ** 2)))
        if score > best_score or (score == best_score and score > 0 and j < best):
            best, best_score = j, score
    return best


def _full_resolution_mask(
    labels: np.ndarray,
    stats: np.ndarray,
    chosen: list[int],
    patch: np.ndarray,
    st: int,
    roi_wh: tuple[int, int],
) -> tuple[np.ndarray, tuple[int, int]] | None:
    """The chosen segments' mask at full resolution over their own rectangle (grown by the dilation
    below) and that rectangle's corner in the ROI; None when no pixel of it has depth. Not the whole
    ROI: at full resolution the ROI of a near object is ~100k pixels, the segment a fraction of them."""
    w, h = roi_wh
    sh, sw = labels.shape
    bx, by, bw, bh = _stats_union(stats, chosen)
    sx0, sy0, sx1, sy1 = max(bx - 1, 0), max(by - 1, 0), min(bx + bw + 1, sw), min(by + bh + 1, sh)
    lab_rect = labels[sy0:sy1, sx0:sx1]
    mask_sub = (lab_rect == chosen[0] if len(chosen) == 1 else np.isin(lab_rect, chosen)).astype(np.uint8)
    # the boundary ring eaten by the edge test belongs to the segment: grow it back by one pixel
    # (the rectangle has a one-pixel margin around the segment, so this is the ROI-wide dilation)
    mask_sub = cv2.dilate(mask_sub, np.ones((3, 3), np.uint8))  # outside the image: no growth
    fx0, fy0 = sx0 * st, sy0 * st
    fx1, fy1 = min(sx1 * st, w), min(sy1 * st, h)
    if st > 1:
        mask_sub = cv2.resize(
            mask_sub, (mask_sub.shape[1] * st, mask_sub.shape[0] * st), interpolation=cv2.INTER_NEAREST
        )
    ppatch = patch[fy0:fy1, fx0:fx1]
    mrect = mask_sub[: fy1 - fy0, : fx1 - fx0].astype(bool) & (ppatch > 0)
    if st > 1:  # keep pixels at the segment's depth (the upsampled edge is blocky)
        zmed = float(np.median(ppatch[mrect])) if mrect.any() else 0.0
        mrect &= np.abs(ppatch - zmed) < max(0.1, 0.15 * zmed)
    if not mrect.any():
        return None
    return mrect, (fx0, fy0)


def _segment_from_mask(
    mrect: np.ndarray,
    corner: tuple[int, int],
    patch: np.ndarray,
    camera: CameraModel,
    roi_xywh: np.ndarray,
    max_points: int,
) -> DepthSegment:
    """The segment's box, oriented rectangle, ROI-sized mask, point cloud and median distance."""
    x0, y0, w, h = (int(v) for v in roi_xywh)
    fx0, fy0 = corner
    mask = np.zeros((h, w), bool)
    mask[fy0 : fy0 + mrect.shape[0], fx0 : fx0 + mrect.shape[1]] = mrect
    ys, xs = np.nonzero(mrect)
    xs, ys = xs + fx0, ys + fy0
    box = np.array([xs.min() + x0, ys.min() + y0, xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)
    if len(xs) > max_points:  # the point cloud (and the oriented box) need not every pixel
        sel = np.linspace(0, len(xs) - 1, max_points).astype(int)
        xs, ys = xs[sel], ys[sel]
    rect = cv2.minAreaRect(np.stack([xs + x0, ys + y0], axis=1).astype(np.float32))
    z = patch[ys, xs].astype(np.float64)
    K = camera.K
    pts = np.stack([(xs + x0 - K[0, 2]) * z / K[0, 0], (ys + y0 - K[1, 2]) * z / K[1, 1], z], axis=1)
    oriented = (
        (float(rect[0][0]), float(rect[0][1])),
        (float(rect[1][0]), float(rect[1][1])),
        float(rect[2]),
    )
    return DepthSegment(box, oriented, np.asarray(roi_xywh, float), mask, pts, float(np.median(z)))


def _stats_union(stats: np.ndarray, labels_: list[int]) -> tuple[int, int, int, int]:
    """The bounding rectangle (x, y, w, h in the labelled image) of the components ``labels_``."""
    r = stats[labels_, :4].astype(np.int64)
    x0, y0 = int(r[:, 0].min()), int(r[:, 1].min())
    return x0, y0, int((r[:, 0] + r[:, 2]).max()) - x0, int((r[:, 1] + r[:, 3]).max()) - y0


def _merge_parts(
    best: int,
    cand: list[tuple[float, int]],
    stats: np.ndarray,
    labels: np.ndarray,
    sub: np.ndarray,
    st: int,
    origin: tuple[int, int],
    predicted_box_xywh: np.ndarray,
    merge_depth_m: float,
) -> list[int]:
    """The object as several segments: an object of parts (a joystick's base and stick, cut apart by the
    concave fold between them) or one cut by the hand across it. Starting from the best segment, the
    overlapping segment whose addition raises the union box's IoU with the prediction most is added,
    while one does; only segments whose median depth is within ``merge_depth_m`` of the best one's
    (the object's parts are at its distance, the background behind it is not)."""
    x0, y0 = origin

    def med(j: int) -> float:
        cx, cy, cw, ch = (int(v) for v in stats[j, :4])
        v = sub[cy : cy + ch, cx : cx + cw][labels[cy : cy + ch, cx : cx + cw] == j]
        v = v[v > 0]
        return float(np.median(v)) if v.size else float("nan")

    rects = {j: tuple(int(v) for v in stats[j, :4]) for _, j in cand}
    rects[best] = tuple(int(v) for v in stats[best, :4])

    def joined(r: tuple[int, ...], j: int) -> tuple[int, int, int, int]:
        a = rects[j]
        u0, v0 = min(r[0], a[0]), min(r[1], a[1])
        return u0, v0, max(r[0] + r[2], a[0] + a[2]) - u0, max(r[1] + r[3], a[1] + a[3]) - v0

    def iou_of(r: tuple[int, ...]) -> float:
        return iou_pair((r[0] * st + x0, r[1] * st + y0, r[2] * st, r[3] * st), predicted_box_xywh)

    z0 = med(best)
    pool = [j for _, j in cand if j != best]
    chosen, union = [best], rects[best]
    score = iou_of(union)
    while pool:
        # the best gain among the segments at the object's depth; a median only for those that would
        # be added (the box unions are cheap, the medians are not)
        for v, j in sorted(((iou_of(joined(union, j)), j) for j in pool), reverse=True):
            if v <= score:
                return chosen
            if abs(med(j) - z0) <= merge_depth_m:
                break
            pool.remove(j)  # behind or in front of the object: never a part of it
        else:
            return chosen
        chosen.append(j)
        pool.remove(j)
        union, score = joined(union, j), v
    return chosen


class DepthSegmenter:
    """The stateful wrapper: keeps the previous depth box (the ROI is it and the prediction, padded) and
    resets it on divergence."""

    def __init__(
        self,
        *,
        max_speed_m_s: float = 1.0,
        margin_px: float = 8.0,
        reset_iou: float = 0.2,
        skip_roi_spanning: bool = True,
        merge_parts: bool = False,
        merge_depth_m: float = 0.1,
    ) -> None:
        self.max_speed_m_s = max_speed_m_s
        self.skip_roi_spanning = skip_roi_spanning
        self.merge_parts = merge_parts
        self.merge_depth_m = merge_depth_m
        self.margin_px = margin_px
        self.reset_iou = reset_iou
        self.box_xywh: np.ndarray | None = None
        self.distance_m = 1.0
        self._have_distance = False
        self.resets = 0

    def reset(self, box_xywh: np.ndarray | None) -> None:
        self.box_xywh = None if box_xywh is None else np.asarray(box_xywh, float).copy()
        self._have_distance = False

    def step(
        self, depth_m: np.ndarray, camera: CameraModel, filter_box_xywh: np.ndarray, dt_s: float
    ) -> DepthSegment | None:
        if self.box_xywh is None or iou_pair(self.box_xywh, filter_box_xywh) < self.reset_iou:
            if self.box_xywh is not None:
                self.resets += 1
            self.box_xywh = np.asarray(filter_box_xywh, float).copy()
            self._have_distance = False
        pad = (
            roi_padding_px(camera.fx, self.distance_m, dt_s, max_speed_m_s=self.max_speed_m_s)
            + self.margin_px
        )
        H, W = depth_m.shape
        # the ROI holds both where the object was (its last segment) and where the filter expects it: an
        # object at the predicted box does not span it (``skip_roi_spanning``) when the last segment
        # was a part of it
        x0, y0, x1, y1 = pixel_rect(union_box(self.box_xywh, np.asarray(filter_box_xywh, float)), W, H, pad)
        roi = np.array([x0, y0, max(x1 - x0, 0), max(y1 - y0, 0)], dtype=np.float64)
        # the object moves at most max_speed * dt in depth too (plus a margin for depth noise)
        tol = max(0.04, 2 * self.max_speed_m_s * dt_s)
        expected = self.distance_m if self._have_distance else None
        seg = segment_object(
            depth_m,
            camera,
            roi,
            filter_box_xywh,
            expected_distance_m=expected,
            distance_tolerance_m=tol,
            skip_roi_spanning=self.skip_roi_spanning,
            merge_parts=self.merge_parts,
            merge_depth_m=self.merge_depth_m,
        )
        if seg is not None:
            self.box_xywh = seg.box_xywh
            self.distance_m = seg.distance_m
            self._have_distance = True
        return seg


def camera_for(frame: Frame, width: int, height: int, hfov_deg: float) -> CameraModel:
    """The frame's camera at ``width`` x ``height`` (scaled from another resolution; without one, a
    pinhole of ``hfov_deg``)."""
    cam = frame.camera
    if cam is not None and (cam.width, cam.height) == (width, height):
        return cam
    if cam is not None:  # scale a camera of another resolution
        K = cam.K.astype(float).copy()
        K[0] *= width / cam.width
        K[1] *= height / cam.height
        return CameraModel(width, height, K, cam.D, cam.distortion_model, cam.frame_id)
    f = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
    return CameraModel(width, height, np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]]))


def depth_and_camera(
    frame: Frame, depth_m: np.ndarray, height: int, width: int, hfov_deg: float
) -> tuple[np.ndarray, CameraModel]:
    """The frame's depth at the colour image's size (nearest neighbour) and the camera of that size."""
    if depth_m.shape != (height, width):
        depth_m = cv2.resize(depth_m, (width, height), interpolation=cv2.INTER_NEAREST)
    return depth_m, camera_for(frame, width, height, hfov_deg)


def area_ratio(box: np.ndarray, prior: np.ndarray) -> float:
    """Area of ``box`` over the area of ``prior`` (both xywh)."""
    return float(box[2] * box[3]) / max(float(prior[2] * prior[3]), 1.0)


def plausible_segment(
    box: np.ndarray,
    prior: np.ndarray,
    *,
    max_area_ratio: float = 2.0,
    min_iou: float = 0.2,
    max_aspect_ratio: float = float("inf"),
) -> bool:
    """A measured box is the object only if its area is within ``max_area_ratio`` of the filter's
    prediction, its aspect (w/h) within ``max_aspect_ratio`` of the prediction's, and it overlaps it."""
    ratio = area_ratio(box, prior)
    aspect = (float(box[2]) / max(float(box[3]), 1e-6)) / max(
        float(prior[2]) / max(float(prior[3]), 1e-6), 1e-6
    )
    return (
        1 / max_area_ratio <= ratio <= max_area_ratio
        and 1 / max_aspect_ratio <= aspect <= max_aspect_ratio
        and iou_pair(box, prior) >= min_iou
    )
