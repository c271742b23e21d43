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
back to the frame. Where no crop does either (the face is out of the image or too small for the
detector), BlazePose's landmark model runs without its detector, on regions of interest placed from the
person box (:data:`ROI_RETRIES`), each refined once from the landmarks' own alignment points, as
mediapipe's tracking does from one frame to the next, but here within one frame: the region may reach
beyond the image (the landmark model sees the missing head as padding). Last, where no person box
gives a skeleton (or the person detector finds nobody), the same regions are placed from a box built on
each face that mediapipe's bundled full-range face detector finds (:func:`person_box_from_face`; the
pose detector can miss a person whose face the face detector finds, e.g. a small face over an object
that hides the body). ``last_retry`` says which try found the person (``""``: the whole frame;
``"face_roi<k>"``: a face's box). Every retry's skeleton must fit its box
(:func:`plausible_in_box`, :func:`upper_body_in_box`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from pipelines.common.errors import HandoverStudioError
from pipelines.common.mediapipe_solutions import quiet_graph
from pipelines.common.mediapipe_solutions import solutions as mediapipe_solutions
from pipelines.common.types import BLAZEPOSE_33, Frame, Keypoints

#: ``(name, grow, head_room)`` of each crop retry, in order: the person box grown by ``grow`` of its
#: size on every side, on a square canvas whose height adds ``head_room`` x the crop height above it.
CROP_RETRIES: tuple[tuple[str, float, float], ...] = (
    ("crop", 0.1, 0.0),
    ("crop_wide", 0.3, 0.0),
    ("crop_headroom", 0.1, 0.3),
    ("crop_wide_headroom", 0.3, 0.6),  # shoulders at the top edge
)

#: ``(centre, side)`` of each landmark-model region of interest, in order: an upright square centred
#: horizontally on the person box, ``centre`` x the box height below its top (the hips, where the
#: landmark model wants the centre, lie near the bottom of an upper-body box), ``side`` x the box height
#: wide (mediapipe's own regions, on the frames where its detector finds the person, are 1.8-2.2 box
#: heights wide, centred 0.6-1.0 box heights down).
ROI_RETRIES: tuple[tuple[float, float], ...] = ((1.0, 2.2), (0.7, 1.8), (1.0, 1.6), (0.7, 2.4))

#: The graph of the landmark model on a given region (mediapipe's own ``PoseLandmarkByRoiCpu``
#: subgraph, the one its ``Pose`` runs after the detector; the same weights and pre-processing).
_BY_ROI_GRAPH = """
input_stream: "image"
input_stream: "roi"
output_stream: "landmarks"
output_stream: "aux_landmarks"
output_stream: "world_landmarks"
output_stream: "segmentation_mask"
input_side_packet: "model_complexity"
input_side_packet: "enable_segmentation"
node {
  calculator: "PoseLandmarkByRoiCpu"
  input_stream: "IMAGE:image"
  input_stream: "ROI:roi"
  output_stream: "LANDMARKS:landmarks"
  output_stream: "AUXILIARY_LANDMARKS:aux_landmarks"
  output_stream: "WORLD_LANDMARKS:world_landmarks"
  output_stream: "SEGMENTATION_MASK:segmentation_mask_image"
  input_side_packet: "MODEL_COMPLEXITY:model_complexity"
  input_side_packet: "ENABLE_SEGMENTATION:enable_segmentation"
}
node {
  calculator: "FromImageCalculator"
  input_stream: "IMAGE:segmentation_mask_image"
  output_stream: "IMAGE_CPU:segmentation_mask"
}
"""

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
        face_retry: bool = True,
    ) -> None:
        if model_complexity != 1:
            raise HandoverStudioError(
                f"mediapipe keypoints: model_complexity={model_complexity} would download weights; only 1 "
                "ships inside mediapipe==0.10.21"
            )
        solutions = mediapipe_solutions("mediapipe keypoints")
        self._pose = quiet_graph(
            lambda: solutions.pose.Pose(
                static_image_mode=static_image_mode,
                model_complexity=1,
                enable_segmentation=enable_segmentation,
                min_detection_confidence=min_detection_confidence,
                min_tracking_confidence=min_tracking_confidence,
            )
        )
        self.static_image_mode = static_image_mode
        self._by_roi: Any = None
        self._faces: Any = None
        if face_retry:
            self._faces = quiet_graph(
                lambda: solutions.face_detection.FaceDetection(
                    model_selection=1, min_detection_confidence=0.5
                )
            )
        if person_boxes is not None or face_retry:
            from mediapipe.python.solution_base import PacketDataType, SolutionBase  # type: ignore[import-untyped]

            self._by_roi = quiet_graph(
                lambda: SolutionBase(
                    graph_config=_BY_ROI_GRAPH,
                    side_inputs={"model_complexity": 1, "enable_segmentation": enable_segmentation},
                    outputs=["landmarks", "aux_landmarks", "world_landmarks", "segmentation_mask"],
                    stream_type_hints={"roi": PacketDataType.PROTO},
                )
            )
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
            if self.person_boxes is not None:
                boxes = self.person_boxes(rgb)[: self.max_person_boxes]
                kp = self._crop_retries(rgb, boxes) or self._roi_retries(rgb, boxes)
                if kp is not None:
                    return kp
            if self._faces is None:
                return None
            return self._roi_retries(rgb, self._face_person_boxes(rgb), prefix="face_", head_cut=False)

    def _face_person_boxes(self, rgb: np.ndarray) -> list[np.ndarray]:
        """Person boxes built on the faces the face detector finds, best first."""
        h, w = rgb.shape[:2]
        found = self._faces.process(np.ascontiguousarray(rgb)).detections or []
        found = sorted(found, key=lambda d: -float(d.score[0]))[: self.max_person_boxes]
        boxes = []
        for d in found:
            b = d.location_data.relative_bounding_box
            boxes.append(person_box_from_face(np.array([b.xmin * w, b.ymin * h, b.width * w, b.height * h])))
        return boxes

    def _crop_retries(self, rgb: np.ndarray, boxes: list[np.ndarray]) -> Keypoints | None:
        """The whole graph (detector and landmarks) on crops around the person boxes."""
        h, w = rgb.shape[:2]
        for box in boxes:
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

    def _roi_retries(
        self, rgb: np.ndarray, boxes: list[np.ndarray], *, prefix: str = "", head_cut: bool | None = None
    ) -> Keypoints | None:
        """The landmark model alone on regions placed from the person boxes (:data:`ROI_RETRIES`), each
        refined once from its own alignment points; the first whose skeleton fits its box wins."""
        if self._by_roi is None:
            return None
        h, w = rgb.shape[:2]
        image = np.ascontiguousarray(rgb)
        for box in boxes:
            for k, (centre, side) in enumerate(ROI_RETRIES):
                result = self._landmarks_in(image, roi_from_box(box, centre, side))
                if result is None:
                    continue
                aux = [(p.x * w, p.y * h) for p in result.aux_landmarks.landmark[:2]]
                result = self._landmarks_in(image, roi_from_alignment(np.asarray(aux[0]), np.asarray(aux[1])))
                if result is None:
                    continue
                kp = _keypoints(result, (w, h), (0.0, 0.0), landmarks="landmarks", world="world_landmarks")
                if not upper_body_in_box(kp, box, head_cut=head_cut):
                    continue
                mask = getattr(result, "segmentation_mask", None)
                if mask is not None:
                    self.last_person_mask = np.asarray(mask, dtype=np.float32)
                self.last_retry = f"{prefix}roi{k}"
                return kp
        return None

    def _landmarks_in(self, image: np.ndarray, roi: tuple[float, float, float, float]) -> Any:
        """The landmark model's result on the square region ``(cx, cy, side, rotation)`` (pixels,
        radians) of ``image``, or ``None`` where it sees no person there (its presence score)."""
        from mediapipe.framework.formats import rect_pb2  # type: ignore[import-untyped]

        h, w = image.shape[:2]
        cx, cy, side, rotation = roi
        rect = rect_pb2.NormalizedRect(
            x_center=cx / w, y_center=cy / h, width=side / w, height=side / h, rotation=rotation
        )
        result = self._by_roi.process({"image": image, "roi": rect})
        return None if result.landmarks is None else result

    def close(self) -> None:
        with self._lock:
            self._pose.close()
            if self._by_roi is not None:
                self._by_roi.close()
            if self._faces is not None:
                self._faces.close()


def person_box_from_face(face_xywh: np.ndarray) -> np.ndarray:
    """The upper-body box ``(x, y, w, h)`` of the person whose face box is ``face_xywh``: 4 face widths
    wide, centred on the face, from 0.3 face heights above the face to 5 face heights down (the head
    and the torso to the hips)."""
    fx, fy, fw, fh = (float(v) for v in face_xywh)
    return np.array([fx + fw / 2.0 - 2.0 * fw, fy - 0.3 * fh, 4.0 * fw, 5.0 * fh])


def roi_from_box(box_xywh: np.ndarray, centre: float, side: float) -> tuple[float, float, float, float]:
    """An upright square region ``(cx, cy, side, rotation)`` from a person box: centred horizontally on
    it, ``centre`` x its height below its top, ``side`` x its height wide."""
    x, y, w, h = (float(v) for v in box_xywh)
    return x + w / 2.0, y + centre * h, side * h, 0.0


def roi_from_alignment(hip_centre: np.ndarray, body_point: np.ndarray) -> tuple[float, float, float, float]:
    """mediapipe's region from BlazePose's two alignment points (pixels), as its ``PoseLandmarksToRoi``
    makes it: centred on the hips, 2 x 1.25 x their distance to the body's scale point wide, rotated so
    that the hips-to-scale-point direction points up."""
    d = np.asarray(body_point, float) - np.asarray(hip_centre, float)
    rotation = np.pi / 2.0 - np.arctan2(-d[1], d[0])
    rotation = float((rotation + np.pi) % (2.0 * np.pi) - np.pi)
    return float(hip_centre[0]), float(hip_centre[1]), 2.5 * float(np.hypot(d[0], d[1])), rotation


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


def upper_body_in_box(kp: Keypoints, box_xywh: np.ndarray, *, head_cut: bool | None = None) -> bool:
    """A landmark-model retry's skeleton is the upper body its person box holds. Its shoulders lie in the
    upper part of the box (the top 35 % where the box starts at the top of the image: the head is cut
    off there and the box starts at the shoulders; the top 60 % where the head is in the box), its nose
    above them by at least a twentieth of the box height (even when the nose is outside the image,
    where the landmark model places it; a person bowed over the table holds the head little above the
    shoulders), and its hips below them by at least a third of the box height (a torso, not a sliver).

    Refused: where the shoulders are cut off, a small skeleton in the lower torso (shoulders half-way
    down the box); on a face, a skeleton fitted into the head (hips at the chin, nose level with the
    shoulders). Not required, unlike :func:`plausible_in_box`: a shoulder width, which a person seen from
    the side does not have. The regions are placed for an upper-body box (a person behind a table);
    a whole standing person's box is left to the crops. ``head_cut``: whether the box starts at the
    shoulders (default: where it starts at the top of the image)."""
    x, y, w, h = (float(v) for v in box_xywh)
    ls, rs = kp.xy[kp.index("left_shoulder")], kp.xy[kp.index("right_shoulder")]
    lh, rh = kp.xy[kp.index("left_hip")], kp.xy[kp.index("right_hip")]
    nose = kp.xy[kp.index("nose")]
    if not np.all(np.isfinite([ls, rs, lh, rh, nose])) or h <= 0:
        return False
    sh_y, hip_y = (ls[1] + rs[1]) / 2.0, (lh[1] + rh[1]) / 2.0
    top = 0.35 if (y <= 2.0 if head_cut is None else head_cut) else 0.6
    return bool(sh_y - y <= top * h and sh_y - nose[1] >= h / 20.0 and hip_y - sh_y >= h / 3.0)


def _keypoints(
    result: Any,
    scale: tuple[float, float],
    offset: tuple[float, float],
    *,
    landmarks: str = "pose_landmarks",
    world: str = "pose_world_landmarks",
) -> Keypoints:
    """Normalised landmarks -> pixels: ``x * scale[0] + offset[0]``, ``y * scale[1] + offset[1]``."""
    lm = getattr(result, landmarks).landmark[:33]  # the landmark model alone also gives 6 auxiliary ones
    arr = np.array(
        [[p.x * scale[0] + offset[0], p.y * scale[1] + offset[1], p.visibility] for p in lm], dtype=np.float64
    )
    xyz = None
    world_lm = getattr(result, world, None)
    if world_lm is not None:
        xyz = np.array([[p.x, p.y, p.z] for p in world_lm.landmark[:33]], dtype=np.float64)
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
