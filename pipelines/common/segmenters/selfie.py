"""The person's silhouette from mediapipe 0.10.21's bundled selfie segmentation (``solutions``).

``SelfieSilhouette()(rgb) -> HxW float 0..1`` (1: person). Model 0 is the square general model, 1 the
landscape one; both ship in the wheel. It runs on every call (no state between frames). A held object
usually falls outside the silhouette while the hand holding it is inside, which is what the object
mask uses it for; on some scenes it also covers furniture next to the person (a wooden table).
"""

from __future__ import annotations

import threading

import numpy as np

from pipelines.common.errors import HandoverStudioError
from pipelines.common.mediapipe_solutions import quiet_graph
from pipelines.common.mediapipe_solutions import solutions as mediapipe_solutions


class SelfieSilhouette:
    def __init__(self, *, model_selection: int = 0) -> None:
        if model_selection not in (0, 1):
            raise HandoverStudioError(f"selfie segmentation model must be 0 or 1, got {model_selection}")
        solutions = mediapipe_solutions("the person silhouette and its selfie segmentation")
        self._seg = quiet_graph(
            lambda: solutions.selfie_segmentation.SelfieSegmentation(model_selection=model_selection)
        )
        self._lock = threading.Lock()

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise HandoverStudioError(
                f"selfie segmentation needs HxWx3 uint8 RGB, got {rgb.shape} {rgb.dtype}"
            )
        with self._lock:
            r = self._seg.process(np.ascontiguousarray(rgb))
        return np.asarray(r.segmentation_mask, np.float32)

    def close(self) -> None:
        with self._lock:
            self._seg.close()
