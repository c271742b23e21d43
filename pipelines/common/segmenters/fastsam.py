"""``fastsam``: FastSAM (the segmenter the occlusion paper used) through ultralytics, user-supplied weights.

No FastSAM weights can be downloaded at run time; pass ``weights=PATH`` to a ``FastSAM-s.pt`` /
``FastSAM-x.pt`` file (``--segmenter-weights`` on the CLI).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipelines.common.errors import MissingDependencyError
from pipelines.common.segmenters.base import SegmentSet


class FastSAMSegmenter:
    """FastSAM "everything" masks as candidates (ultralytics, weights by path)."""

    def __init__(
        self, *, weights: str | Path | None = None, imgsz: int = 640, conf: float = 0.4, iou: float = 0.9
    ) -> None:
        if weights is None or not Path(weights).is_file():
            raise MissingDependencyError(
                f"fastsam segmenter needs a FastSAM weights file (got {weights!r}); download FastSAM-s.pt "
                "elsewhere and pass its path (--segmenter-weights PATH / weights=PATH); nothing is downloaded here"
            )
        try:
            from ultralytics import FastSAM  # type: ignore[import-not-found]
        except ImportError as e:
            raise MissingDependencyError(
                "fastsam segmenter needs ultralytics: .venv/bin/pip install ultralytics (keep numpy<2)"
            ) from e
        self._model: Any = FastSAM(str(weights))
        self.imgsz, self.conf, self.iou = imgsz, conf, iou

    def __call__(
        self,
        rgb: np.ndarray,
        *,
        depth_m: np.ndarray | None = None,
        person_mask: np.ndarray | None = None,
        image_borders: tuple[bool, bool, bool, bool] = (True, True, True, True),
    ) -> SegmentSet:
        h, w = rgb.shape[:2]
        results = self._model(
            np.ascontiguousarray(rgb[:, :, ::-1]),
            imgsz=self.imgsz,
            conf=self.conf,
            iou=self.iou,
            verbose=False,
        )
        masks = masks_from_ultralytics(results, (h, w))
        return SegmentSet(masks, 1.0, (h, w))

    def refine(self, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return mask


def masks_from_ultralytics(results: Any, image_shape: tuple[int, int]) -> np.ndarray:
    """``(K, H, W)`` bool masks from an ultralytics ``Results`` list (masks resized to the image)."""
    h, w = image_shape
    if not results or getattr(results[0], "masks", None) is None:
        return np.zeros((0, h, w), bool)
    data = results[0].masks.data
    arr = data.cpu().numpy() if hasattr(data, "cpu") else np.asarray(data)
    out = np.zeros((arr.shape[0], h, w), bool)
    for i, m in enumerate(arr):
        out[i] = cv2.resize(m.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) > 0.5
    return out
