"""``mediapipe``: BlazePose-33 from ``mediapipe==0.10.21`` (legacy ``solutions.pose``), offline.

Only ``model_complexity=1`` has its weights inside the wheel (0 and 2 download at run time and fail), so
that is the only one allowed. Visibility becomes the confidence; with ``enable_segmentation`` the
person mask of the last call is kept in ``last_person_mask``. One graph is not safe to call from two
threads at once, so calls are serialised by a lock.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from pipelines.common.errors import HandoverStudioError, MissingDependencyError
from pipelines.common.types import BLAZEPOSE_33, Frame, Keypoints


class MediaPipePose:
    """BlazePose via mediapipe's legacy ``solutions.pose.Pose(model_complexity=1)``."""

    def __init__(
        self,
        *,
        model_complexity: int = 1,
        static_image_mode: bool = False,
        enable_segmentation: bool = True,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
    ) -> None:
        if model_complexity != 1:
            raise HandoverStudioError(
                f"mediapipe keypoints: model_complexity={model_complexity} would download weights; only 1 "
                "ships inside mediapipe==0.10.21"
            )
        try:
            import mediapipe as mp  # type: ignore[import-untyped]

            solutions: Any = mp.solutions
        except (ImportError, AttributeError) as e:
            raise MissingDependencyError(
                "mediapipe keypoints need mediapipe==0.10.21 (the last with solutions.pose and bundled "
                'weights): .venv/bin/pip install --no-deps mediapipe==0.10.21 absl-py attrs flatbuffers "protobuf<5"'
            ) from e
        self._pose = solutions.pose.Pose(
            static_image_mode=static_image_mode,
            model_complexity=1,
            enable_segmentation=enable_segmentation,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )
        self._lock = threading.Lock()
        self.last_person_mask: np.ndarray | None = None

    def __call__(self, rgb: np.ndarray, frame: Frame | None = None) -> Keypoints | None:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise HandoverStudioError(
                f"mediapipe keypoints need HxWx3 uint8 RGB, got {rgb.shape} {rgb.dtype}"
            )
        h, w = rgb.shape[:2]
        with self._lock:
            result = self._pose.process(np.ascontiguousarray(rgb))
        mask = getattr(result, "segmentation_mask", None)
        self.last_person_mask = None if mask is None else np.asarray(mask, dtype=np.float32)
        if result.pose_landmarks is None:
            return None
        lm = result.pose_landmarks.landmark
        arr = np.array([[p.x * w, p.y * h, p.visibility] for p in lm], dtype=np.float64)
        xyz = None
        if result.pose_world_landmarks is not None:
            xyz = np.array([[p.x, p.y, p.z] for p in result.pose_world_landmarks.landmark], dtype=np.float64)
        return Keypoints(
            names=BLAZEPOSE_33,
            xy=arr[:, :2],
            confidence=np.clip(arr[:, 2], 0.0, 1.0),
            xyz_m=xyz,
            xyz_frame="mediapipe_hip_world" if xyz is not None else "",
        )

    def close(self) -> None:
        with self._lock:
            self._pose.close()
