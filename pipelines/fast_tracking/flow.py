"""Pyramidal Lucas-Kanade box tracker (fast-perception paper, section 3.2.1).

Good features inside the box, spread over the object by adaptive non-maximal suppression (ANMS, the
paper's reference [4]); tracked forward and backward with pyramidal LK and scored by the
forward-backward error; bad features are re-seeded; a RANSAC fit between old and new good features
moves the previous box (``MOTIONS``: a similarity by default, the paper's homography, or MedianFlow's
median). On anomalies (too few features, a degenerate fit) the measurement is withheld and the
features are re-seeded on the filter's estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

LK_WIN = (15, 15)
LK_LEVELS = 3
LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
RANSAC_PX = 2.0  # reprojection threshold of the homography / similarity fits


def anms(points: np.ndarray, responses: np.ndarray, n: int, robustness: float = 0.9) -> np.ndarray:
    """Adaptive non-maximal suppression: the ``n`` points with the largest suppression radius.

    A point's radius is its distance to the nearest point whose response beats its own by the
    ``robustness`` factor, so the kept points are strong *and* spread out. ``points`` ``(N, 2)``.
    Returns indices into ``points``.
    """
    m = len(points)
    if m <= n:
        return np.arange(m)
    dx = points[:, None, 0] - points[None, :, 0]
    dy = points[:, None, 1] - points[None, :, 1]
    d2 = dx * dx + dy * dy  # = the sum over the last axis of the squared differences, bit for bit
    stronger = responses[None, :] * robustness > responses[:, None]
    d2 = np.where(stronger, d2, np.inf)
    radius = d2.min(axis=1)
    return np.argsort(-radius, kind="stable")[:n]


def select_features(
    gray: np.ndarray,
    box_xywh: np.ndarray,
    n: int = 40,
    *,
    quality: float = 0.01,
    min_distance: float = 3.0,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Up to ``n`` good features (Shi-Tomasi) inside ``box_xywh``, spread by ANMS: ``(K, 2)`` float32 px.

    ``mask`` (image-sized bool) restricts them further (the object's depth, when known).
    """
    h, w = gray.shape[:2]
    x0, y0 = int(max(np.floor(box_xywh[0]), 0)), int(max(np.floor(box_xywh[1]), 0))
    x1 = int(min(np.ceil(box_xywh[0] + box_xywh[2]), w))
    y1 = int(min(np.ceil(box_xywh[1] + box_xywh[3]), h))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return np.zeros((0, 2), np.float32)
    roi = gray[y0:y1, x0:x1]
    roi_mask = None if mask is None else mask[y0:y1, x0:x1].astype(np.uint8)
    if roi_mask is not None and roi_mask.sum() < 16:
        roi_mask = None
    pts = cv2.goodFeaturesToTrack(
        roi, maxCorners=4 * n, qualityLevel=quality, minDistance=min_distance, mask=roi_mask
    )
    if pts is None:
        return np.zeros((0, 2), np.float32)
    pts = pts.reshape(-1, 2)
    eig = cv2.cornerMinEigenVal(roi, 3)
    resp = eig[
        pts[:, 1].astype(int).clip(0, roi.shape[0] - 1), pts[:, 0].astype(int).clip(0, roi.shape[1] - 1)
    ]
    keep = anms(pts, resp, n)
    return (pts[keep] + np.array([x0, y0], np.float32)).astype(np.float32)


def track_features(
    prev_gray: np.ndarray,
    gray: np.ndarray,
    pts: np.ndarray,
    *,
    max_fb_error_px: float = 1.0,
    win: tuple[int, int] = LK_WIN,
    levels: int = LK_LEVELS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LK forward and backward: new positions ``(K, 2)``, ``good`` mask ``(K,)``, forward-backward error."""
    if len(pts) == 0:
        return pts, np.zeros(0, bool), np.zeros(0)
    p0 = pts.reshape(-1, 1, 2).astype(np.float32)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(  # type: ignore[call-overload]
        prev_gray, gray, p0, None, winSize=win, maxLevel=levels, criteria=LK_CRITERIA
    )
    p0b, st2, _ = cv2.calcOpticalFlowPyrLK(  # type: ignore[call-overload]
        gray, prev_gray, p1, None, winSize=win, maxLevel=levels, criteria=LK_CRITERIA
    )
    fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
    good = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb < max_fb_error_px)
    return p1.reshape(-1, 2), good, fb


def warp_box(H: np.ndarray, box_xywh: np.ndarray) -> np.ndarray:
    """``box_xywh`` moved by the homography ``H``: its centre is mapped, and its width and height are
    the mapped distances between opposite edge midpoints (the box of the four mapped corners would
    grow with every small rotation, frame after frame)."""
    x, y, w, h = box_xywh
    cx, cy = x + w / 2, y + h / 2
    pts = np.array([[cx, cy], [x, cy], [x + w, cy], [cx, y], [cx, y + h]], np.float64).reshape(-1, 1, 2)
    c = cv2.perspectiveTransform(pts, H).reshape(-1, 2)
    nw = float(np.linalg.norm(c[2] - c[1]))
    nh = float(np.linalg.norm(c[4] - c[3]))
    return np.array([c[0, 0] - nw / 2, c[0, 1] - nh / 2, nw, nh])


def _moved_box(
    H: np.ndarray, box_xywh: np.ndarray, inliers: np.ndarray, max_scale_change: float
) -> tuple[np.ndarray | None, np.ndarray]:
    """``box_xywh`` warped by ``H``, or None when that is not finite or changes the area too much."""
    box = warp_box(H, box_xywh)
    ratio = (box[2] * box[3]) / max(box_xywh[2] * box_xywh[3], 1e-6)
    if not np.all(np.isfinite(box)) or not (1 / max_scale_change**2 <= ratio <= max_scale_change**2):
        return None, inliers
    return box, inliers


def similarity_motion(
    old_pts: np.ndarray,
    new_pts: np.ndarray,
    box_xywh: np.ndarray,
    *,
    max_scale_change: float = 1.3,
    ransac_px: float = RANSAC_PX,
) -> tuple[np.ndarray | None, np.ndarray]:
    """The previous box moved by a RANSAC similarity (rotation, one scale, translation) of the point
    pairs, or None on an anomaly; returns ``(box | None, inlier mask)``.

    Four degrees of freedom cannot stretch the box between two groups of features on different
    motions, which a homography can: on the real CORSMAL clip, features left on the table's edge as
    the cup is lifted stretched the homography's box to twice the cup's height in 20 frames.
    """
    n = len(old_pts)
    if n < 5:
        return None, np.zeros(n, bool)
    A, inl = cv2.estimateAffinePartial2D(old_pts, new_pts, method=cv2.RANSAC, ransacReprojThreshold=ransac_px)
    if A is None:
        return None, np.zeros(n, bool)
    return _moved_box(np.vstack([A, [0, 0, 1]]), box_xywh, inl.reshape(-1).astype(bool), max_scale_change)


def box_motion(
    old_pts: np.ndarray,
    new_pts: np.ndarray,
    box_xywh: np.ndarray,
    *,
    max_scale_change: float = 1.3,
    ransac_px: float = RANSAC_PX,
) -> tuple[np.ndarray | None, np.ndarray]:
    """The previous box moved by the RANSAC homography of the point pairs (the paper's), or None on an
    anomaly; returns ``(box | None, inlier mask)``. Anomalies: fewer than 5 pairs, no homography, a
    box whose area changes by more than ``max_scale_change`` squared. A strongly non-affine homography
    falls back to the similarity.
    """
    n = len(old_pts)
    if n < 5:
        return None, np.zeros(n, bool)
    H, inl = cv2.findHomography(old_pts, new_pts, cv2.RANSAC, ransac_px)
    if H is None or abs(H[2, 2]) < 1e-9:
        return None, np.zeros(n, bool)
    H = H / H[2, 2]
    inliers = inl.reshape(-1).astype(bool)
    if inliers.sum() < 4 or np.abs(H[2, :2]).max() * max(box_xywh[2], box_xywh[3]) > 0.1:
        # too perspective for a small box over one frame
        return similarity_motion(
            old_pts, new_pts, box_xywh, max_scale_change=max_scale_change, ransac_px=ransac_px
        )
    return _moved_box(H, box_xywh, inliers, max_scale_change)


def median_motion(
    old_pts: np.ndarray,
    new_pts: np.ndarray,
    box_xywh: np.ndarray,
    *,
    max_scale_change: float = 1.3,
    ransac_px: float = RANSAC_PX,
) -> tuple[np.ndarray | None, np.ndarray]:
    """MedianFlow's box motion (Kalal et al. 2010): the median displacement and the median ratio of
    pairwise distances (one scale for both sides); inliers move within ``ransac_px`` of the median."""
    n = len(old_pts)
    if n < 5:
        return None, np.zeros(n, bool)
    d = new_pts - old_pts
    med = np.median(d, axis=0)
    iu = np.triu_indices(n, 1)
    d0 = np.linalg.norm(old_pts[:, None] - old_pts[None], axis=-1)[iu]
    d1 = np.linalg.norm(new_pts[:, None] - new_pts[None], axis=-1)[iu]
    ok = d0 > 4.0
    if ok.sum() < 3:
        return None, np.zeros(n, bool)
    scale = float(np.median(d1[ok] / d0[ok]))
    if not (1 / max_scale_change <= scale <= max_scale_change):
        return None, np.zeros(n, bool)
    x, y, w, h = box_xywh
    cx, cy = x + w / 2 + med[0], y + h / 2 + med[1]
    box = np.array([cx - w * scale / 2, cy - h * scale / 2, w * scale, h * scale])
    return box, np.linalg.norm(d - med, axis=1) < ransac_px


def interior_fraction(points: np.ndarray, box_xywh: np.ndarray) -> float:
    """Fraction of ``points`` inside the inner half of ``box_xywh`` (half its width and height)."""
    if len(points) == 0:
        return 0.0
    x, y, w, h = box_xywh
    inner = (np.abs(points[:, 0] - (x + w / 2)) <= w / 4) & (np.abs(points[:, 1] - (y + h / 2)) <= h / 4)
    return float(inner.mean())


MOTIONS = {"similarity": similarity_motion, "homography": box_motion, "median": median_motion}


@dataclass(frozen=True)
class FlowResult:
    """One flow measurement: the moved box (None on an anomaly), the tracked points and why."""

    box_xywh: np.ndarray | None
    points: np.ndarray
    n_good: int
    reason: str = ""
    interior: float = 1.0
    """Fraction of the tracked features in the box's inner half (each side): features on the outline
    slide along it (the aperture problem) and half of them sit on the background."""


MIN_GOOD_FLOOR = 4
"""The fewest good features a box is ever measured from (a homography's minimum)."""


def needed_features(tracked: int, min_good: int) -> int:
    """Good features the flow needs to measure its box: ``min_good``, or half of the ``tracked`` ones when
    the box holds fewer corners than that (a small, far object's), never below ``MIN_GOOD_FLOOR``.

    The count tells a failed track (most features lost) from a box with few corners to begin with: a
    far object 23 x 16 px holds 3-8, and under a fixed 8 the flow gave it nothing for 30 frames.
    """
    return max(MIN_GOOD_FLOOR, min(min_good, tracked // 2))


@dataclass(frozen=True)
class _ObjectDepth:
    """The depth image, the object's distance and the tolerance a feature's depth must be within."""

    depth_m: np.ndarray
    distance_m: float
    tolerance_m: float


def _mask(depth: _ObjectDepth | None, gray: np.ndarray, box: np.ndarray) -> np.ndarray | None:
    """Image-sized mask of the object's depth, filled inside ``box`` only (all a seeding needs)."""
    if depth is None:
        return None
    h, w = gray.shape[:2]
    x0, y0 = int(max(np.floor(box[0]), 0)), int(max(np.floor(box[1]), 0))
    x1, y1 = int(min(np.ceil(box[0] + box[2]), w)), int(min(np.ceil(box[1] + box[3]), h))
    m = np.zeros((h, w), bool)
    if x1 > x0 and y1 > y0:
        m[y0:y1, x0:x1] = np.abs(depth.depth_m[y0:y1, x0:x1] - depth.distance_m) < depth.tolerance_m
    return m


class FlowTracker:
    """The stateful wrapper: keeps the previous grey image, the features and the flow's own box."""

    def __init__(
        self,
        *,
        n_features: int = 40,
        min_good: int = 8,
        max_fb_error_px: float = 1.0,
        motion: str = "similarity",
        window: int = LK_WIN[0],
        levels: int = LK_LEVELS,
        ransac_px: float = RANSAC_PX,
    ) -> None:
        if motion not in MOTIONS:
            raise ValueError(f"unknown flow motion model {motion!r}; choose from {sorted(MOTIONS)}")
        self.motion = MOTIONS[motion]
        self.n_features = n_features
        self.min_good = min_good
        self.max_fb_error_px = max_fb_error_px
        self.window = window
        self.levels = levels
        self.ransac_px = ransac_px
        self._prev: np.ndarray | None = None
        self._pts = np.zeros((0, 2), np.float32)
        self.box_xywh: np.ndarray | None = None

    def reset(self, gray: np.ndarray, box_xywh: np.ndarray) -> None:
        self._prev = gray
        self.box_xywh = np.asarray(box_xywh, np.float64).copy()
        self._pts = select_features(gray, self.box_xywh, self.n_features)

    def step(
        self,
        gray: np.ndarray,
        filter_box_xywh: np.ndarray,
        *,
        depth_m: np.ndarray | None = None,
        object_distance_m: float | None = None,
        depth_tolerance_m: float = 0.04,
    ) -> FlowResult:
        """Track from the previous image to ``gray``; on an anomaly re-seed on ``filter_box_xywh``.

        With a depth image and the object's distance, features whose depth is not the object's (a
        hand passing in front, the background behind) score badly: they are dropped and not re-seeded.
        """
        depth = None
        if depth_m is not None and object_distance_m is not None and depth_m.shape == gray.shape:
            depth = _ObjectDepth(depth_m, object_distance_m, depth_tolerance_m)
        if self._prev is None or self.box_xywh is None:
            self.reset(gray, filter_box_xywh)
            return FlowResult(None, self._pts, 0, "initialised")
        new, good = self._track(gray, filter_box_xywh)
        box: np.ndarray | None = None
        reason = ""
        if good.sum() < needed_features(len(self._pts), self.min_good):
            reason = f"{int(good.sum())} good features"
        else:
            box, inl = self.motion(self._pts[good], new[good], self.box_xywh, ransac_px=self.ransac_px)
            if box is None:
                reason = "degenerate motion"
            else:
                idx = np.flatnonzero(good)
                good = np.zeros_like(good)
                good[idx[inl]] = True
        if box is None:
            self._prev = gray
            self.box_xywh = np.asarray(filter_box_xywh, np.float64).copy()
            self._pts = select_features(
                gray, self.box_xywh, self.n_features, mask=_mask(depth, gray, self.box_xywh)
            )
            return FlowResult(None, self._pts, 0, reason)
        self.box_xywh = box
        self._pts = self._keep_and_reseed(gray, box, new[good], depth)
        self._prev = gray
        return FlowResult(box, new[good], int(good.sum()), reason, interior_fraction(new[good], box))

    def _track(self, gray: np.ndarray, filter_box_xywh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The features tracked into ``gray`` and which tracked well. LK runs on a crop around the
        previous and the predicted box: the pyramids of the whole image would cost more than the
        tracking itself."""
        assert self._prev is not None and self.box_xywh is not None
        H_img, W_img = gray.shape[:2]
        lo = np.minimum(self.box_xywh[:2], filter_box_xywh[:2])
        hi = np.maximum(self.box_xywh[:2] + self.box_xywh[2:], filter_box_xywh[:2] + filter_box_xywh[2:])
        pad = max(float(np.max(hi - lo)) * 0.5, 32.0)
        x0, y0 = int(max(lo[0] - pad, 0)), int(max(lo[1] - pad, 0))
        x1, y1 = int(min(hi[0] + pad, W_img)), int(min(hi[1] + pad, H_img))
        if x1 - x0 < 8 or y1 - y0 < 8 or len(self._pts) == 0:
            return self._pts, np.zeros(len(self._pts), bool)
        off = np.array([x0, y0], np.float32)
        new, good, _fb = track_features(
            self._prev[y0:y1, x0:x1],
            gray[y0:y1, x0:x1],
            self._pts - off,
            max_fb_error_px=self.max_fb_error_px,
            win=(self.window, self.window),
            levels=self.levels,
        )
        return new + off, good

    def _keep_and_reseed(
        self, gray: np.ndarray, box: np.ndarray, kept: np.ndarray, depth: _ObjectDepth | None
    ) -> np.ndarray:
        """The features for the next frame: the good ones inside ``box`` (at the object's depth, with
        depth), topped up with fresh ones away from them when fewer than 70 % are left."""
        inside = (
            (kept[:, 0] >= box[0])
            & (kept[:, 0] <= box[0] + box[2])
            & (kept[:, 1] >= box[1])
            & (kept[:, 1] <= box[1] + box[3])
        )
        kept = kept[inside]
        if depth is not None and len(kept):
            iy = kept[:, 1].astype(int).clip(0, gray.shape[0] - 1)
            ix = kept[:, 0].astype(int).clip(0, gray.shape[1] - 1)
            kept = kept[np.abs(depth.depth_m[iy, ix] - depth.distance_m) < depth.tolerance_m]
        if len(kept) < 0.7 * self.n_features:  # re-seed the features that scored badly
            fresh = select_features(gray, box, self.n_features, mask=_mask(depth, gray, box))
            if len(kept) and len(fresh):
                d = np.min(np.linalg.norm(fresh[:, None] - kept[None], axis=-1), axis=1)
                fresh = fresh[d > 3.0]
            kept = np.vstack([kept, fresh[: self.n_features - len(kept)]]).astype(np.float32)
        return kept

    def resync(self, box_xywh: np.ndarray) -> None:
        """Move the flow's own box to the filter estimate (it drifts between Siamese corrections)."""
        self.box_xywh = np.asarray(box_xywh, np.float64).copy()
