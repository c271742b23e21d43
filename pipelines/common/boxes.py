"""Box geometry: the box formats, their conversions, overlap (IoU) and clipping to the image.

Formats, one box ``(4,)`` or an array ``(..., 4)`` of boxes, in pixels:

- ``xywh``: top-left ``x, y``, width, height (GOT-10k): the project's format everywhere;
- ``xyxy``: top-left and bottom-right corners (detector outputs);
- ``cxcywh``: centre ``x, y``, width, height (the Kalman filter's box measurement).

Everything computes in float64 (a float32 input is converted first). :func:`iou_pair` is :func:`iou`
for one pair in Python floats (the vectorised one costs ~0.1 ms a call; the tracker makes several a
frame).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Box = np.ndarray | Sequence[float]
"""A box, or an array of boxes: an array, or a sequence of four numbers."""


def _f64(boxes: Box) -> np.ndarray:
    return np.asarray(boxes, dtype=np.float64)


def xywh_to_cxcywh(box_xywh: Box) -> np.ndarray:
    b = _f64(box_xywh)
    return np.stack([b[..., 0] + b[..., 2] / 2, b[..., 1] + b[..., 3] / 2, b[..., 2], b[..., 3]], axis=-1)


def cxcywh_to_xywh(box_cxcywh: Box) -> np.ndarray:
    z = _f64(box_cxcywh)
    return np.stack([z[..., 0] - z[..., 2] / 2, z[..., 1] - z[..., 3] / 2, z[..., 2], z[..., 3]], axis=-1)


def xywh_to_xyxy(box_xywh: Box) -> np.ndarray:
    b = _f64(box_xywh)
    return np.stack([b[..., 0], b[..., 1], b[..., 0] + b[..., 2], b[..., 1] + b[..., 3]], axis=-1)


def xyxy_to_xywh(box_xyxy: Box) -> np.ndarray:
    b = _f64(box_xyxy)
    return np.stack([b[..., 0], b[..., 1], b[..., 2] - b[..., 0], b[..., 3] - b[..., 1]], axis=-1)


def cxcywh_to_xyxy(box_cxcywh: Box) -> np.ndarray:
    z = _f64(box_cxcywh)
    half = z[..., 2:4] / 2
    return np.concatenate([z[..., 0:2] - half, z[..., 0:2] + half], axis=-1)


def centre(box_xywh: Box) -> np.ndarray:
    """The centre ``(x, y)`` of each box."""
    b = _f64(box_xywh)
    return b[..., 0:2] + b[..., 2:4] / 2


def union_box(a_xywh: Box, b_xywh: Box) -> np.ndarray:
    """The smallest xywh box holding both boxes (one pair)."""
    x0, y0 = min(a_xywh[0], b_xywh[0]), min(a_xywh[1], b_xywh[1])
    x1 = max(a_xywh[0] + a_xywh[2], b_xywh[0] + b_xywh[2])
    y1 = max(a_xywh[1] + a_xywh[3], b_xywh[1] + b_xywh[3])
    return np.array([x0, y0, x1 - x0, y1 - y0], dtype=np.float64)


def _overlap(a_xyxy: np.ndarray, area_a: np.ndarray, b_xyxy: np.ndarray, area_b: np.ndarray) -> np.ndarray:
    """IoU from the corners and the areas (broadcast); an empty union, or a NaN box, gives 0."""
    iw = np.clip(
        np.minimum(a_xyxy[..., 2], b_xyxy[..., 2]) - np.maximum(a_xyxy[..., 0], b_xyxy[..., 0]), 0.0, None
    )
    ih = np.clip(
        np.minimum(a_xyxy[..., 3], b_xyxy[..., 3]) - np.maximum(a_xyxy[..., 1], b_xyxy[..., 1]), 0.0, None
    )
    inter = iw * ih
    union = area_a + area_b - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return np.nan_to_num(out, nan=0.0)


def _area(w: np.ndarray, h: np.ndarray) -> np.ndarray:
    return np.clip(w, 0, None) * np.clip(h, 0, None)


def iou(a_xywh: Box, b_xywh: Box) -> np.ndarray:
    """Intersection over union of two boxes or two ``(N, 4)`` arrays of boxes, element by element
    (broadcast: one box against ``(N, 4)`` too); NaN boxes give 0."""
    a, b = _f64(a_xywh), _f64(b_xywh)
    return _overlap(
        xywh_to_xyxy(a), _area(a[..., 2], a[..., 3]), xywh_to_xyxy(b), _area(b[..., 2], b[..., 3])
    )


def iou_xyxy(a_xyxy: Box, b_xyxy: Box) -> np.ndarray:
    """:func:`iou` of boxes given by their corners."""
    a, b = _f64(a_xyxy), _f64(b_xyxy)
    area_a = _area(a[..., 2] - a[..., 0], a[..., 3] - a[..., 1])
    return _overlap(a, area_a, b, _area(b[..., 2] - b[..., 0], b[..., 3] - b[..., 1]))


def iou_pair(a_xywh: Box, b_xywh: Box) -> float:
    """``float(iou(a, b))`` for one pair of xywh boxes, the same arithmetic in Python floats."""
    ax1, ay1, aw, ah = (float(v) for v in a_xywh)
    bx1, by1, bw, bh = (float(v) for v in b_xywh)
    iw = max(min(ax1 + aw, bx1 + bw) - max(ax1, bx1), 0.0)
    ih = max(min(ay1 + ah, by1 + bh) - max(ay1, by1), 0.0)
    inter = iw * ih
    union = max(aw, 0.0) * max(ah, 0.0) + max(bw, 0.0) * max(bh, 0.0) - inter
    out = inter / union if union > 0 else 0.0
    return 0.0 if math.isnan(out) else out


def clip_to_image(boxes_xywh: Box, width: int, height: int) -> np.ndarray:
    """Each box's part inside a ``width`` x ``height`` image (the object's visible extent, as a tracking
    dataset's truth is); a box wholly outside keeps zero size at the nearest border, a NaN row stays NaN."""
    b = _f64(boxes_xywh)
    x0 = np.clip(b[..., 0], 0.0, width)
    y0 = np.clip(b[..., 1], 0.0, height)
    x1 = np.clip(b[..., 0] + b[..., 2], 0.0, width)
    y1 = np.clip(b[..., 1] + b[..., 3], 0.0, height)
    return np.stack([x0, y0, np.maximum(x1 - x0, 0.0), np.maximum(y1 - y0, 0.0)], axis=-1)


def keep_on_image(box_xywh: Box, width: int, height: int, margin: float = 2.0) -> np.ndarray:
    """One box moved so that at least ``margin`` px of it lie inside the image on each axis, its sides
    between ``margin`` and twice the image's (the filter's box, which may reach past the border)."""
    x0 = float(np.clip(box_xywh[0], -box_xywh[2] + margin, width - margin))
    y0 = float(np.clip(box_xywh[1], -box_xywh[3] + margin, height - margin))
    w = float(np.clip(box_xywh[2], margin, 2 * width))
    return np.array([x0, y0, w, float(np.clip(box_xywh[3], margin, 2 * height))])


def pixel_rect(box_xywh: Box, width: int, height: int, pad: float = 0.0) -> tuple[int, int, int, int]:
    """The whole pixels ``x0, y0, x1, y1`` (exclusive ends) the box, grown by ``pad`` on each side,
    covers inside the image; empty (``x1 <= x0``) when it lies outside."""
    x0 = max(0, int(np.floor(box_xywh[0] - pad)))
    y0 = max(0, int(np.floor(box_xywh[1] - pad)))
    x1 = min(width, int(np.ceil(box_xywh[0] + box_xywh[2] + pad)))
    y1 = min(height, int(np.ceil(box_xywh[1] + box_xywh[3] + pad)))
    return x0, y0, x1, y1


def crop(img: np.ndarray, box_xywh: Box) -> np.ndarray:
    """The image under the box, at least one pixel (a box outside gives the nearest border pixel)."""
    h, w = img.shape[:2]
    x0 = int(np.clip(np.floor(box_xywh[0]), 0, w - 1))
    y0 = int(np.clip(np.floor(box_xywh[1]), 0, h - 1))
    x1 = int(np.clip(np.ceil(box_xywh[0] + box_xywh[2]), x0 + 1, w))
    y1 = int(np.clip(np.ceil(box_xywh[1] + box_xywh[3]), y0 + 1, h))
    return img[y0:y1, x0:x1]
