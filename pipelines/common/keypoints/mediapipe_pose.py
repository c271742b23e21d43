"""``mediapipe``: BlazePose-33 from ``mediapipe==0.10.21`` (legacy ``solutions.pose``), offline.

Only ``model_complexity=1`` has its weights inside the wheel (0 and 2 download at run time and fail), so
that is the only one allowed. Visibility becomes the confidence; with ``enable_segmentation`` the
person mask of the last call is kept in ``last_person_mask``. One graph is not safe to call from two
threads at once, so calls are serialised by a lock.

A frame's keypoints depend on that frame alone: the graph runs in image mode (``static_image_mode``,
the default), so the person detector runs on every frame and nothing carries over from the frames
before (in tracking mode the landmark ROI comes from the previous frame, and the same frame gives a
person or none depending on what ran first).

BlazePose's detector needs the face; when the head is cut off by the top of the image (a standing
person seen by a low camera) it often finds nobody. With a ``person_boxes`` function (a COCO person
detector, e.g. YOLOX-Nano), a miss on the whole frame is retried on crops around each person box, the
person placed at the bottom of a square canvas so that the body fills it
(:data:`CROP_RETRIES`); the first crop that gives a person wins and its keypoints and mask are mapped
back to the frame. ``last_retry`` says which try found the person (``""``: the whole frame).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from pipelines.common.errors import HandoverStudioError, MissingDependencyError
from pipelines.common.types import BLAZEPOSE_33, Frame, Keypoints

#: ``(name, grow, head_room)`` of each crop retry, in order: the person box grown by ``grow`` of its
#: size on every side, on a square canvas whose height adds ``head_room`` x the crop height above it.
CROP_RETRIES: tuple[tuple[str, float, float], ...] = (
    ("crop", 0.1, 0.0),
    ("crop_wide", 0.3, 0.0),
    ("crop_headroom", 0.1, 0.3),
    ("crop_wide_headroom", 0.3, 0.6),  # shoulders at the top edge
)

PersonBoxes = Callable[[np.ndarray], list[np.ndarray]]
"""``rgb -> person boxes (x, y, w, h)`` in pixels, best first."""


def crop_canvas(
    rgb: np.ndarray, box_xywh: np.ndarray, grow: float, head_room: float
) -> tuple[np.ndarray, tuple[int, int, int, int], tuple[int, int]]:
    """The square canvas of one crop retry, the crop's ``(x0, y0, x1, y1)`` in the frame and its offset
    ``(ox, oy)`` in the canvas (canvas pixel ``(u, v)`` is frame pixel ``(u - ox + x0, v - oy + y0)``)."""
    hh, ww = rgb.shape[:2]
    x, y, w, h = (float(v) for v in box_xywh)
    x0, x1 = int(max(0.0, x - grow * w)), int(min(ww, np.ceil(x + w + grow * w)))
    y0, y1 = int(max(0.0, y - grow * h)), int(min(hh, np.ceil(y + h + grow * h)))
    crop = rgb[y0:y1, x0:x1]
    ch, cw = crop.shape[:2]
    side = int(max(round(ch * (1.0 + head_room)), cw, 1))
    canvas = np.zeros((side, side, 3), np.uint8)
    ox, oy = (side - cw) // 2, side - ch
    canvas[oy : oy + ch, ox : ox + cw] = crop
    return canvas, (x0, y0, x1, y1), (ox, oy)


class MediaPipePose:
    """BlazePose via mediapipe's legacy ``solutions.pose.Pose(model_complexity=1)``."""

    def __init__(
        self,
        *,
        model_complexity: int = 1,
        static_image_mode: bool = True,
        enable_segmentation: bool = True,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        person_boxes: PersonBoxes | None = None,
        max_person_boxes: int = 2,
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
        self.static_image_mode = static_image_mode
        self.person_boxes = person_boxes
        self.max_person_boxes = max_person_boxes
        self._lock = threading.Lock()
        self.last_person_mask: np.ndarray | None = None
        self.last_retry = ""

    def _process(self, rgb: np.ndarray) -> tuple[Any, np.ndarray | None]:
        result = self._pose.process(np.ascontiguousarray(rgb))
        mask = getattr(result, "segmentation_mask", None)
        return result, (None if mask is None else np.asarray(mask, dtype=np.float32))

    def __call__(self, rgb: np.ndarray, frame: Frame | None = None) -> Keypoints | None:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise HandoverStudioError(
                f"mediapipe keypoints need HxWx3 uint8 RGB, got {rgb.shape} {rgb.dtype}"
            )
        h, w = rgb.shape[:2]
        with self._lock:
            result, mask = self._process(rgb)
            self.last_person_mask, self.last_retry = mask, ""
            if result.pose_landmarks is not None:
                return _keypoints(result, (w, h), (0.0, 0.0))
            if self.person_boxes is None:
                return None
            for box in self.person_boxes(rgb)[: self.max_person_boxes]:
                for name, grow, head in CROP_RETRIES:
                    canvas, (x0, y0, x1, y1), (ox, oy) = crop_canvas(rgb, box, grow, head)
                    if canvas.shape[0] < 16:
                        continue
                    result, cmask = self._process(canvas)
                    if result.pose_landmarks is None:
                        continue
                    side = canvas.shape[0]
                    kp = _keypoints(result, (side, side), (x0 - ox, y0 - oy))
                    if not plausible_in_box(kp, box):
                        continue
                    if cmask is not None:
                        full = np.zeros((h, w), np.float32)
                        full[y0:y1, x0:x1] = cmask[oy : oy + y1 - y0, ox : ox + x1 - x0]
                        self.last_person_mask = full
                    self.last_retry = name
                    return kp
            return None

    def close(self) -> None:
        with self._lock:
            self._pose.close()


def plausible_in_box(kp: Keypoints, box_xywh: np.ndarray) -> bool:
    """A crop retry's skeleton fits its person box: the shoulders lie in the top 35% of the box (a
    person box of an upper body whose head is cut off starts at the shoulders), the hips below them, and
    the shoulders span at least a quarter of the box's width. On crops where the shoulders themselves are
    cut off, BlazePose fits a small skeleton into the lower torso; this rejects it."""
    x, y, w, h = (float(v) for v in box_xywh)
    ls, rs = kp.xy[kp.index("left_shoulder")], kp.xy[kp.index("right_shoulder")]
    lh, rh = kp.xy[kp.index("left_hip")], kp.xy[kp.index("right_hip")]
    if not np.all(np.isfinite([ls, rs, lh, rh])):
        return False
    sh_y, hip_y = (ls[1] + rs[1]) / 2.0, (lh[1] + rh[1]) / 2.0
    width = float(np.linalg.norm(ls - rs))
    return bool(sh_y - y <= 0.35 * h and hip_y - sh_y >= 0.5 * width and width >= 0.25 * w)


def _keypoints(result: Any, scale: tuple[float, float], offset: tuple[float, float]) -> Keypoints:
    """Normalised landmarks -> pixels: ``x * scale[0] + offset[0]``, ``y * scale[1] + offset[1]``."""
    lm = result.pose_landmarks.landmark
    arr = np.array(
        [[p.x * scale[0] + offset[0], p.y * scale[1] + offset[1], p.visibility] for p in lm], dtype=np.float64
    )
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


def yolox_person_boxes(
    model: str = "yolox_nano.onnx", models_dir: Any = None, *, min_score: float = 0.3
) -> PersonBoxes:
    """A :data:`PersonBoxes` from the YOLOX detector (weights by name in the models folder, or a path)."""
    from pipelines.common.detectors import YoloxDetector

    det = YoloxDetector(model, models_dir=models_dir)

    def boxes(rgb: np.ndarray) -> list[np.ndarray]:
        found = [d for d in det(rgb) if d.label == "person" and d.score >= min_score]
        found.sort(key=lambda d: -d.score)
        return [np.asarray(d.box_xywh, np.float64) for d in found]

    return boxes
