"""Initialisation (fast-perception paper, section 3.1): a detector first, then the skeleton fallback.

The detector's best handover-class detection (nearest the wrist when keypoints are known) gives the
box. When nothing is detected the object is assumed hidden by the hand or unknown to the detector,
and a box is drawn around the wrist: centred a little beyond it along the forearm, sized from the
forearm length. Keypoints come from ``Frame.keypoints`` (a recorded topic) when present, else from a
keypoint backend of ``pipelines.common.keypoints.KEYPOINT_BACKENDS`` by name (imported lazily).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.common.boxes import centre as box_centre
from pipelines.common.detectors import DETECTORS, HANDOVER_CLASSES, Detection
from pipelines.common.errors import HandoverStudioError, MissingDependencyError
from pipelines.common.types import Frame, Keypoints

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class InitResult:
    """The initial box (None = nothing found), where it came from and its score."""

    box_xywh: np.ndarray | None
    source: str  # "detector" | "skeleton" | "given" | "none"
    score: float = 0.0
    label: str = ""
    reason: str = ""


def wrist_box(
    keypoints: Keypoints, width: int, height: int, *, min_confidence: float = 0.3, scale: float = 0.9
) -> tuple[np.ndarray, str] | None:
    """A box around the more confident wrist: ``(box_xywh, side)`` or None.

    Centre: the wrist pushed 40 % of the forearm further out (the held object is past the wrist);
    side: ``scale`` x the forearm length (at least 24 px), clipped to the image.
    """
    best: tuple[float, str] | None = None
    for side in ("right", "left"):
        if keypoints.get(f"{side}_wrist", min_confidence) is None:
            continue
        conf = float(keypoints.confidence[keypoints.index(f"{side}_wrist")])
        if best is None or conf > best[0]:
            best = (conf, side)
    if best is None:
        return None
    side = best[1]
    wrist = np.asarray(keypoints.get(f"{side}_wrist", min_confidence), float)
    elbow = keypoints.get(f"{side}_elbow", min_confidence)
    if elbow is not None:
        forearm = wrist - np.asarray(elbow, float)
        length = float(np.linalg.norm(forearm))
        centre = wrist + 0.4 * forearm
    else:
        length = 0.08 * max(width, height)
        centre = wrist
    s = max(scale * length, 24.0)
    x0, y0 = np.clip(centre - s / 2, 0, [width - 2, height - 2])
    x1, y1 = np.clip(centre + s / 2, [x0 + 2, y0 + 2], [width, height])
    return np.array([x0, y0, x1 - x0, y1 - y0]), side


def pick_detection(
    detections: list[Detection],
    wrist_xy: np.ndarray | None = None,
    *,
    classes: frozenset[str] = HANDOVER_CLASSES,
    min_score: float = 0.2,
    max_wrist_distance_px: float | None = None,
) -> Detection | None:
    """The handover-class detection to track: the best scoring, or with a wrist, the best of
    score / (1 + distance to the wrist in box diagonals) among those whose centre is within
    ``max_wrist_distance_px`` of the wrist (the object is in the hand; a detection elsewhere is not it)."""
    cands = [d for d in detections if d.label in classes and d.score >= min_score]
    if wrist_xy is not None and max_wrist_distance_px is not None:
        cands = [
            d
            for d in cands
            if float(np.linalg.norm(box_centre(d.box_xywh) - wrist_xy)) <= max_wrist_distance_px
        ]
    if not cands:
        return None
    if wrist_xy is None:
        return max(cands, key=lambda d: d.score)

    def rank(d: Detection) -> float:
        c = box_centre(d.box_xywh)
        diag = float(np.hypot(*d.box_xywh[2:])) or 1.0
        return d.score / (1.0 + float(np.linalg.norm(c - wrist_xy)) / diag)

    return max(cands, key=rank)


class Initialiser:
    """Stateful wrapper: builds the detector and the keypoint backend on first use."""

    def __init__(
        self,
        *,
        detector: str | None = "yolox",
        keypoints: str | None = "mediapipe",
        models_dir: str | Path | None = None,
        min_score: float = 0.2,
    ) -> None:
        self.detector_name = detector
        self.keypoints_name = keypoints
        self.models_dir = models_dir
        self.min_score = min_score
        self._detector: Any = None
        self._keypoints: Any = None
        self.unavailable: dict[str, str] = {}

    def _get_detector(self) -> Any:
        if self._detector is None and self.detector_name and "detector" not in self.unavailable:
            try:
                self._detector = DETECTORS.create(self.detector_name, models_dir=self.models_dir)
            except MissingDependencyError as e:
                self.unavailable["detector"] = str(e)
                log.warning("initialisation without a detector: %s", e)
        return self._detector

    def _get_keypoints(self, frame: Frame) -> Keypoints | None:
        if frame.keypoints is not None:
            return frame.keypoints
        if not self.keypoints_name or "keypoints" in self.unavailable or frame.color is None:
            return None
        if self._keypoints is None:
            try:
                from pipelines.common.keypoints import KEYPOINT_BACKENDS

                self._keypoints = KEYPOINT_BACKENDS.create(self.keypoints_name)
            except (ImportError, HandoverStudioError) as e:
                self.unavailable["keypoints"] = str(e)
                log.warning("initialisation without keypoints: %s", e)
                return None
        return self._keypoints(frame.color, frame)

    def __call__(self, frame: Frame) -> InitResult:
        if frame.color is None:
            return InitResult(None, "none", reason="frame has no colour image")
        h, w = frame.color.shape[:2]
        kp = self._get_keypoints(frame)
        wb = wrist_box(kp, w, h) if kp is not None else None
        wrist_xy = None if wb is None else box_centre(wb[0])
        reach = None if wb is None else 2.0 * float(max(wb[0][2], wb[0][3]))
        det = self._get_detector()
        if det is not None:
            d = pick_detection(
                det(frame.color), wrist_xy, min_score=self.min_score, max_wrist_distance_px=reach
            )
            if d is not None:
                return InitResult(d.box_xywh.copy(), "detector", d.score, d.label)
        if wb is not None:
            return InitResult(wb[0], "skeleton", 0.0, f"{wb[1]}_wrist")
        return InitResult(None, "none", reason="no detection and no wrist keypoint")

    def close(self) -> None:
        close = getattr(self._keypoints, "close", None)
        if callable(close):
            close()
