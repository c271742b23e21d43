"""Human keypoint backends, chosen by name from :data:`KEYPOINT_BACKENDS`.

Each backend is ``backend(rgb, frame) -> Keypoints | None`` with BlazePose-33 names, pixel ``xy`` and a
confidence; ``backend.last_person_mask`` is a person mask when the backend has one.

- ``mediapipe`` (default): BlazePose from mediapipe 0.10.21, offline.
- ``topic``: the recording's keypoint topic (``Frame.keypoints``).
- ``onnx-pose``: a YOLO-pose / RTMPose ONNX export by path (``weights=PATH``), onnxruntime.
- ``ultralytics``: a YOLO-pose ``.pt`` by path (``weights=PATH``), ultralytics.
"""

from __future__ import annotations

from typing import Any

from pipelines.common.keypoints.base import COCO_17, KeypointBackend, coco17_to_blazepose
from pipelines.common.registry import Registry

KEYPOINT_BACKENDS: Registry[KeypointBackend] = Registry("keypoints")


@KEYPOINT_BACKENDS.register("mediapipe", help="BlazePose-33 from mediapipe 0.10.21 (offline, default)")
def _mediapipe(**kwargs: Any) -> KeypointBackend:
    from pipelines.common.keypoints.mediapipe_pose import MediaPipePose

    return MediaPipePose(**kwargs)


@KEYPOINT_BACKENDS.register("topic", help="keypoints recorded with the images (Frame.keypoints)")
def _topic(**kwargs: Any) -> KeypointBackend:
    from pipelines.common.keypoints.topic import TopicKeypoints

    return TopicKeypoints()


@KEYPOINT_BACKENDS.register("onnx-pose", help="YOLO-pose / RTMPose ONNX model by path (weights=PATH)")
def _onnx(**kwargs: Any) -> KeypointBackend:
    from pipelines.common.keypoints.onnx_pose import OnnxPose

    return OnnxPose(**kwargs)


@KEYPOINT_BACKENDS.register("ultralytics", help="ultralytics YOLO-pose .pt by path (weights=PATH)")
def _ultralytics(**kwargs: Any) -> KeypointBackend:
    from pipelines.common.keypoints.onnx_pose import UltralyticsPose

    return UltralyticsPose(**kwargs)


__all__ = ["COCO_17", "KEYPOINT_BACKENDS", "KeypointBackend", "coco17_to_blazepose"]
