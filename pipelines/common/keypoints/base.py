"""The keypoint-backend contract and the COCO-17 -> BlazePose-33 name mapping."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from pipelines.common.types import BLAZEPOSE_33, Frame, Keypoints

#: COCO-17 keypoint order (YOLO-pose, RTMPose, AlphaPose COCO models); all are BlazePose-33 names too.
COCO_17: tuple[str, ...] = (
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
)


class KeypointBackend(Protocol):
    """``backend(rgb, frame) -> Keypoints | None`` (``None``: no person found).

    ``last_person_mask`` is the person mask (HxW float 0..1, image pixels) of the last call, or ``None``
    when the backend gives none.
    """

    last_person_mask: np.ndarray | None

    def __call__(self, rgb: np.ndarray, frame: Frame | None = None) -> Keypoints | None: ...


def coco17_to_blazepose(xy: np.ndarray, confidence: np.ndarray) -> Keypoints:
    """Place COCO-17 keypoints (``(17, 2)`` px, ``(17,)``) at their BlazePose-33 slots; the rest get NaN / 0."""
    xy = np.asarray(xy, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    if xy.shape != (17, 2) or confidence.shape != (17,):
        raise ValueError(
            f"COCO-17 keypoints must be (17, 2) and (17,), got {xy.shape} and {confidence.shape}"
        )
    out_xy = np.full((len(BLAZEPOSE_33), 2), np.nan)
    out_c = np.zeros(len(BLAZEPOSE_33))
    for i, name in enumerate(COCO_17):
        j = BLAZEPOSE_33.index(name)
        out_xy[j] = xy[i]
        out_c[j] = confidence[i]
    return Keypoints(names=BLAZEPOSE_33, xy=out_xy, confidence=out_c)
