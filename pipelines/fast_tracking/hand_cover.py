"""How much of a box the hands cover: evidence that a Siamese box has moved onto the hand holding the
object, for the learned weighing of each Siamese result (``siamese_quality.HAND_FEATURES``).

On real handovers the Siamese's template holds the hand from the first frame, and the hand matches it
as well as a clear cup or a wine glass does: the Siamese box slides onto the fingers. The weighing's
other evidence (the verification margins, the geometry of the Siamese box against the filter's) does
not say where the hand is.

- :func:`box_cover` (pure): the share of a box's area that a mask covers.
- :func:`crop_around`: the crop the hand model sees, the two boxes' union grown by its longer side
  each way (a hand holding the object lies beside it; a crop makes it larger for the palm detector
  than the whole frame would).
- :class:`HandCover`: mediapipe's bundled hand model (``pipelines.common.keypoints.mediapipe_hands``)
  on that crop, and each box's share under the hands' hulls. The Siamese worker calls it on the frame
  the Siamese searched.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def box_cover(mask: np.ndarray, box_xywh: np.ndarray, origin: tuple[int, int] = (0, 0)) -> float:
    """The share of ``box_xywh``'s area (pixels of the full image) that ``mask`` covers, the mask's top
    left at ``origin`` in the image; the box's part outside the mask counts as uncovered."""
    x, y, w, h = (float(v) for v in box_xywh)
    area = max(w, 0.0) * max(h, 0.0)
    if area < 1.0 or mask.size == 0:
        return 0.0
    ox, oy = origin
    mh, mw = mask.shape[:2]
    x0, y0 = int(np.clip(np.floor(x - ox), 0, mw)), int(np.clip(np.floor(y - oy), 0, mh))
    x1, y1 = int(np.clip(np.ceil(x + w - ox), 0, mw)), int(np.clip(np.ceil(y + h - oy), 0, mh))
    if x1 <= x0 or y1 <= y0:
        return 0.0
    return float(min(np.count_nonzero(mask[y0:y1, x0:x1]) / area, 1.0))


def crop_around(boxes: list[np.ndarray], width: int, height: int) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)``: the union of ``boxes`` grown by its longer side each way, inside the image."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    ux0, uy0 = float(b[:, 0].min()), float(b[:, 1].min())
    ux1, uy1 = float((b[:, 0] + b[:, 2]).max()), float((b[:, 1] + b[:, 3]).max())
    grow = max(ux1 - ux0, uy1 - uy0, 1.0)
    x0, y0 = int(np.clip(np.floor(ux0 - grow), 0, width)), int(np.clip(np.floor(uy0 - grow), 0, height))
    x1, y1 = int(np.clip(np.ceil(ux1 + grow), 0, width)), int(np.clip(np.ceil(uy1 + grow), 0, height))
    return x0, y0, x1, y1


class HandCover:
    """``cover(rgb, box, hint) -> (share of box, share of hint)`` under the hands found around them.

    ``hands``: a callable ``rgb -> list[Hand]`` (default: :class:`MediaPipeHands`, built here, which
    needs ``mediapipe==0.10.21``)."""

    def __init__(self, hands: Any = None) -> None:
        if hands is None:
            from pipelines.common.keypoints.mediapipe_hands import MediaPipeHands

            hands = MediaPipeHands()
        self.hands = hands

    def __call__(self, rgb: np.ndarray, box_xywh: np.ndarray, hint_xywh: np.ndarray) -> tuple[float, float]:
        h, w = rgb.shape[:2]
        x0, y0, x1, y1 = crop_around([box_xywh, hint_xywh], w, h)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return 0.0, 0.0
        crop = np.ascontiguousarray(rgb[y0:y1, x0:x1])
        mask = np.zeros(crop.shape[:2], bool)
        for hand in self.hands(crop):
            mask |= hand.hull_mask(crop.shape[:2])
        return box_cover(mask, box_xywh, (x0, y0)), box_cover(mask, hint_xywh, (x0, y0))

    def close(self) -> None:
        close = getattr(self.hands, "close", None)
        if close is not None:
            close()
