"""The ``default`` segmenter: no weights, works on real frames.

Felzenszwalb graph-based regions (OpenCV ``ximgproc``) on a downscaled, lightly blurred image; when the
frame has depth, depth discontinuities are cut into the regions (a same-coloured object in front of a
same-coloured wall still comes apart); large background
regions (touching two or more image borders or covering over half of the input) and specks are dropped. ``refine`` grows the chosen region into the whole object with a few GrabCut iterations on a crop
around it (graph regions over-segment shiny or two-tone objects).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipelines.common.segmenters.base import SegmentSet


class GraphSegmenter:
    """Graph-based regions (+ depth channel) as candidates, GrabCut refinement of the chosen one."""

    def __init__(
        self,
        *,
        work_width: int = 160,
        sigma: float = 0.5,
        k: float = 150.0,
        min_size: int = 30,
        min_area_frac: float = 0.0015,
        max_area_frac: float = 0.5,
        depth_step_m: float = 0.05,
        depth_step_rel: float = 0.03,
        grabcut_iters: int = 2,
        grabcut_width: int = 64,
    ) -> None:
        self.work_width = work_width
        self.min_area_frac = min_area_frac
        self.max_area_frac = max_area_frac
        self.depth_step_m = depth_step_m
        self.depth_step_rel = depth_step_rel
        self.grabcut_iters = grabcut_iters
        self.grabcut_width = grabcut_width
        self._gs = cv2.ximgproc.segmentation.createGraphSegmentation(sigma, k, min_size)

    def __call__(
        self,
        rgb: np.ndarray,
        *,
        depth_m: np.ndarray | None = None,
        person_mask: np.ndarray | None = None,
        image_borders: tuple[bool, bool, bool, bool] = (True, True, True, True),
    ) -> SegmentSet:
        h, w = rgb.shape[:2]
        scale = min(1.0, self.work_width / float(w))
        ws, hs = max(1, round(w * scale)), max(1, round(h * scale))
        small = cv2.resize(rgb, (ws, hs), interpolation=cv2.INTER_AREA) if scale < 1.0 else rgb
        small = cv2.GaussianBlur(small, (3, 3), 0)
        labels = self._gs.processImage(np.ascontiguousarray(small))
        if depth_m is not None and depth_m.shape[:2] == (h, w):
            d = cv2.resize(depth_m.astype(np.float32), (ws, hs), interpolation=cv2.INTER_NEAREST)
            labels = self._cut_depth_edges(labels, d)
        return SegmentSet(self._candidates(labels, image_borders), scale, (h, w))

    def _cut_depth_edges(self, labels: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Split regions along depth steps: components of "same region, no depth step" (4-connected)."""
        valid = depth > 0
        thr = np.maximum(self.depth_step_m, self.depth_step_rel * depth)
        edge = np.zeros(labels.shape, bool)
        dx = (np.abs(np.diff(depth, axis=1)) > thr[:, 1:]) & valid[:, 1:] & valid[:, :-1]
        dy = (np.abs(np.diff(depth, axis=0)) > thr[1:, :]) & valid[1:, :] & valid[:-1, :]
        edge[:, 1:] |= dx | (labels[:, 1:] != labels[:, :-1])
        edge[1:, :] |= dy | (labels[1:, :] != labels[:-1, :])
        n, comp = cv2.connectedComponents((~edge).astype(np.uint8), connectivity=4)
        # edge pixels join a neighbouring region, one ring at a time: a depth ramp over several pixels
        # (a resampled or rectified depth edge) leaves a seam wider than one ring, and a seam left as
        # label 0 would be a "region" tracing every depth edge of the image
        comp = comp.astype(np.int32)
        seam = comp == 0
        while seam.any() and not seam.all():
            filled = cv2.dilate(comp.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
            comp[seam] = filled[seam]
            seam = comp == 0
        return comp

    def _candidates(self, labels: np.ndarray, image_borders: tuple[bool, bool, bool, bool]) -> np.ndarray:
        hs, ws = labels.shape
        n = int(labels.max()) + 1
        area = np.bincount(labels.ravel(), minlength=n)
        borders = np.zeros(n, dtype=np.int32)
        edges = (labels[0, :], labels[-1, :], labels[:, 0], labels[:, -1])
        for edge, is_image_border in zip(edges, image_borders, strict=True):
            if is_image_border:
                borders[np.unique(edge)] += 1
        total = float(hs * ws)
        keep = (area >= self.min_area_frac * total) & (area <= self.max_area_frac * total) & (borders < 2)
        ids = np.flatnonzero(keep)
        if ids.size == 0:
            return np.zeros((0, hs, ws), bool)
        return labels[None, :, :] == ids[:, None, None]

    def refine(self, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """GrabCut on a crop around ``mask`` (full-resolution bool): region = probable foreground."""
        if self.grabcut_iters <= 0 or not mask.any():
            return mask
        h, w = mask.shape
        ys, xs = np.nonzero(mask)
        x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        bw, bh = x1 - x0, y1 - y0
        # probable foreground: the region's box grown by 20%; crop: grown by 50% (+4 px) for background
        gx0, gy0 = max(0, x0 - bw // 5), max(0, y0 - bh // 5)
        gx1, gy1 = min(w, x1 + bw // 5), min(h, y1 + bh // 5)
        pad = int(0.5 * max(bw, bh)) + 4
        x0, y0, x1, y1 = max(0, x0 - pad), max(0, y0 - pad), min(w, x1 + pad), min(h, y1 + pad)
        crop_rgb = rgb[y0:y1, x0:x1]
        crop_mask = mask[y0:y1, x0:x1]
        s = min(1.0, self.grabcut_width / float(max(x1 - x0, y1 - y0)))
        cw, ch = max(2, round((x1 - x0) * s)), max(2, round((y1 - y0) * s))
        small = cv2.resize(crop_rgb, (cw, ch), interpolation=cv2.INTER_AREA)
        m = cv2.resize(crop_mask.astype(np.uint8), (cw, ch), interpolation=cv2.INTER_NEAREST).astype(bool)
        gc = np.full((ch, cw), cv2.GC_PR_BGD, np.uint8)
        grown = np.zeros((y1 - y0, x1 - x0), np.uint8)
        grown[gy0 - y0 : gy1 - y0, gx0 - x0 : gx1 - x0] = 1
        gc[cv2.resize(grown, (cw, ch), interpolation=cv2.INTER_NEAREST).astype(bool)] = cv2.GC_PR_FGD
        gc[cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)] = cv2.GC_FGD
        gc[0, :] = gc[-1, :] = cv2.GC_BGD
        gc[:, 0] = gc[:, -1] = cv2.GC_BGD
        if not (gc == cv2.GC_FGD).any():
            return mask
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        # GrabCut seeds its colour models with k-means on OpenCV's thread RNG: seeded here, a frame's mask
        # does not depend on what the process segmented before it
        cv2.setRNGSeed(0)
        try:
            cv2.grabCut(  # type: ignore[call-overload]
                np.ascontiguousarray(small[:, :, ::-1]),
                gc,
                None,
                bgd,
                fgd,
                self.grabcut_iters,
                cv2.GC_INIT_WITH_MASK,
            )
        except cv2.error:
            return mask
        fg = ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)).astype(np.uint8)
        fg_full = cv2.resize(fg, (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST).astype(bool)
        out = np.zeros_like(mask)
        out[y0:y1, x0:x1] = fg_full
        # GrabCut may leak into a similar-coloured background; keep only the component touching the seed.
        n, lab = cv2.connectedComponents(out.astype(np.uint8))
        if n > 2:
            seeds = np.unique(lab[mask & out])
            seeds = seeds[seeds > 0]
            out = np.isin(lab, seeds) if seeds.size else mask
        return out if out.any() else mask
