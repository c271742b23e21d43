"""``topic``: the keypoints recorded with the images (``Frame.keypoints``)."""

from __future__ import annotations

import numpy as np

from pipelines.common.types import Frame, Keypoints


class TopicKeypoints:
    """Reads ``frame.keypoints`` (the recording's keypoint topic); ``None`` when the frame has none."""

    def __init__(self) -> None:
        self.last_person_mask: np.ndarray | None = None

    def __call__(self, rgb: np.ndarray, frame: Frame | None = None) -> Keypoints | None:
        if frame is None or frame.keypoints is None:
            return None
        kp = frame.keypoints
        if len(kp.names) == 0 or not np.any(np.asarray(kp.confidence) > 0):
            return None
        return kp
