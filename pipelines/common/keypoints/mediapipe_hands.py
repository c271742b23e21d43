"""Hands from mediapipe 0.10.21's bundled palm detector and hand landmark model (``solutions.hands``).

``MediaPipeHands()(rgb) -> list[Hand]``: 21 landmarks per hand in pixels of ``rgb``, image mode (every
call detects, so a frame's hands do not depend on the frames before). Only ``model_complexity=1``
(``hand_landmark_full``) and 0 (``hand_landmark_lite``) ship in the wheel; both are allowed.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import cv2
import numpy as np

from pipelines.common.errors import HandoverStudioError
from pipelines.common.mediapipe_solutions import quiet_graph
from pipelines.common.mediapipe_solutions import solutions as mediapipe_solutions

#: Landmark indices of mediapipe's hand model.
WRIST, THUMB_TIP, INDEX_MCP, INDEX_TIP, MIDDLE_MCP, PINKY_MCP = 0, 4, 5, 8, 9, 17
FINGERTIPS = (4, 8, 12, 16, 20)


@dataclass(frozen=True)
class Hand:
    """One hand: ``xy (21, 2)`` pixels, ``score`` (handedness confidence), ``label`` ("Left"/"Right" as
    mediapipe names it for an unmirrored image)."""

    xy: np.ndarray
    score: float
    label: str

    @property
    def size_px(self) -> float:
        """Wrist to middle-finger knuckle, the hand's scale (about 0.4 of its length)."""
        return float(np.linalg.norm(self.xy[MIDDLE_MCP] - self.xy[WRIST]))

    def hull_mask(self, shape: tuple[int, int], dilate_px: int = 0) -> np.ndarray:
        """The convex hull of the 21 landmarks as a bool mask of ``shape`` (grown by ``dilate_px``)."""
        m = np.zeros(shape, np.uint8)
        hull = cv2.convexHull(np.round(self.xy).astype(np.int32).reshape(-1, 1, 2))
        cv2.fillConvexPoly(m, hull, (1,))
        if dilate_px > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1))
            return np.asarray(cv2.dilate(m, k)).astype(bool)
        return m.astype(bool)


class MediaPipeHands:
    """``solutions.hands.Hands`` in image mode; calls are serialised (one graph, one thread at a time)."""

    def __init__(
        self, *, max_hands: int = 2, model_complexity: int = 1, min_detection_confidence: float = 0.3
    ) -> None:
        if model_complexity not in (0, 1):
            raise HandoverStudioError(
                f"mediapipe hands: model_complexity must be 0 or 1, got {model_complexity}"
            )
        solutions = mediapipe_solutions("mediapipe hands")
        self._hands = quiet_graph(
            lambda: solutions.hands.Hands(
                static_image_mode=True,
                max_num_hands=max_hands,
                model_complexity=model_complexity,
                min_detection_confidence=min_detection_confidence,
            )
        )
        self._lock = threading.Lock()

    def __call__(self, rgb: np.ndarray) -> list[Hand]:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise HandoverStudioError(f"mediapipe hands need HxWx3 uint8 RGB, got {rgb.shape} {rgb.dtype}")
        h, w = rgb.shape[:2]
        with self._lock:
            r = self._hands.process(np.ascontiguousarray(rgb))
        out: list[Hand] = []
        for i, lm in enumerate(r.multi_hand_landmarks or []):
            xy = np.array([[p.x * w, p.y * h] for p in lm.landmark], np.float64)
            cls = r.multi_handedness[i].classification[0] if r.multi_handedness else None
            out.append(Hand(xy, float(cls.score) if cls else 0.0, str(cls.label) if cls else ""))
        return out

    def close(self) -> None:
        with self._lock:
            self._hands.close()
