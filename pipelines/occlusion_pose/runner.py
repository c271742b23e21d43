"""``PosePipeline``: the occlusion paper's whole pipeline, one frame at a time.

de-fisheye -> keypoints -> arm correction + angles (branch 1) -> object mask refinement (branch 2) ->
Fourier descriptor + pose vector (branch 3) -> the three-branch DNN -> 14 joint angles.

Every geometric output of :class:`PoseResult` is in the frame's own pixels (the de-fisheye is undone), so
the dashboard can draw it over the recorded image. ``features`` holds the model inputs (in the rectified
image), which is what training caches. ``step`` is safe to call from a worker thread (one lock).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipelines.common.errors import HandoverStudioError, warn_or_raise
from pipelines.common.keypoints import KEYPOINT_BACKENDS, KeypointBackend
from pipelines.common.segmenters import SEGMENTERS, Segmenter
from pipelines.common.types import Frame, Keypoints
from pipelines.occlusion_pose.arm_correction import ANGLE_NAMES, arm_angles, correct_arm
from pipelines.occlusion_pose.defisheye import DeFisheye
from pipelines.occlusion_pose.descriptors import (
    POSE_VECTOR_KEYPOINTS,
    combined_descriptor,
    fourier_descriptor,
    mask_contour,
    pose_vector,
)
from pipelines.occlusion_pose.mask_refinement import (
    ObjectCues,
    finalize_mask,
    grasp_point,
    head_mask,
    limbs_mask,
    lower_chest_point,
    object_from_cues,
    person_colors,
    polygon_mask,
    rgb_to_lab,
    select_object_segment,
    upper_body_polygon,
    upsample_mask,
)
from pipelines.occlusion_pose.model import PoseModel

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "weights" / "default.pt"
#: ``../shared/models`` beside the repository: the models folder when none is given (as ``serve``'s).
SHARED_MODELS = Path(__file__).resolve().parents[3] / "shared" / "models"


def default_models_dir(given: Path | str | None = None) -> Path | None:
    """``given``, else ``$HANDOVER_STUDIO_MODELS``, else ``../shared/models`` when it exists."""
    from pipelines.common.detectors import models_dir_from

    d = models_dir_from(given)
    if d is not None:
        return d
    return SHARED_MODELS if SHARED_MODELS.is_dir() else None


#: The keypoints the pipeline needs (a neck is the mid-shoulder point; BlazePose has none).
REQUIRED_KEYPOINTS: tuple[str, ...] = (
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
)


CHEST_SIDES: tuple[str, ...] = ("left", "right", "mean")
"""eq. (11)'s shoulder / elbow pairings for the lower-chest point (``lower_chest_point``)."""


@dataclass(frozen=True)
class PoseConfig:
    """Settings of the pose pipeline (field comments are the CLI help)."""

    keypoints: str = "mediapipe"  # keypoint backend: mediapipe, topic, onnx-pose, ultralytics
    keypoint_weights: str | None = None  # weights path for onnx-pose / ultralytics
    segmenter: str = "default"  # segmentation backend: default, fastsam
    segmenter_weights: str | None = None  # weights path for fastsam
    tolerance: float = 0.1  # eq. (3) tolerance as a fraction of the rectified image width
    min_confidence: float = 0.3  # a keypoint below this confidence counts as not found
    min_found: int = 4  # frames with fewer of the 8 required keypoints found (or no shoulders) are filtered
    chest_side: str = "mean"  # eq. (11) pairing: left, right or mean
    max_person_iou: float = 0.5  # a segment with a larger IoU with the torso / arms is the person
    max_person_share: float = 0.6  # ... or with more of it inside the person region
    max_color_distance: float = 14.0  # ... and a mean Lab colour this close to the clothing / skin
    min_object_area: float = 0.1  # smallest object segment, in squared shoulder widths
    max_wrist_distance: float = 0.3  # segments this close to a wrist (x shoulder width) rank first
    border_px: int = 5  # border dilation of the final mask
    mask_size: int = 32  # side of the resized mask crop
    contour_points: int = 64  # contour resampling for the Fourier descriptor
    fd_coefficients: int = 8  # kept frequencies each side (descriptor = 4 x this, real-valued)
    roi_margin: float = 0.6  # segment only the upper-body box grown by this share of its size
    refine: bool = True  # the segmenter's refinement (GrabCut for default) of the chosen mask
    object_cues: bool = (
        True  # object mask from the hand, the silhouette, the tracker's box, depth (default segmenter)
    )
    hand_crop: float = 1.6  # hands are sought in a square of this x the forearm each side of the wrist
    object_detector: bool = True  # without a tracker box: YOLOX's box of a cup, bottle... by the hand
    object_min_score: float = 0.15  # ... of at least this score
    object_reach: float = 1.5  # ... centred within this many hand lengths of the grasp point
    object_box_min_share: float = 0.5  # GrabCut keeps less of the box: box less hand and person is the mask
    defisheye: bool = True
    balance: float = 0.0  # de-fisheye balance (0: valid pixels only, 1: whole fisheye view)
    fov_scale: float = 0.6  # < 1 zooms in: the person, not the periphery, gets the pixels
    static_image_mode: bool = True  # mediapipe: detect on every frame (off: track, results depend on history)
    person_detector: str = "yolox_nano.onnx"  # mediapipe: person boxes for the crop retry ("" = none)

    @property
    def descriptor_dim(self) -> int:
        return 4 * self.fd_coefficients + len(POSE_VECTOR_KEYPOINTS)

    def check(self) -> None:
        """Raise :class:`HandoverStudioError` naming the field when ``chest_side`` is not one of eq. (11)'s
        pairings (the backends' names are checked by their registries when they are built)."""
        if self.chest_side not in CHEST_SIDES:
            raise HandoverStudioError(
                f"unknown chest_side {self.chest_side!r}; valid: {', '.join(CHEST_SIDES)}"
            )


@dataclass(frozen=True)
class PoseFeatures:
    """The model inputs of one frame: ``angles (4,)`` deg, ``mask (S, S)`` 0..1, ``descriptor (D,)``."""

    angles: np.ndarray
    mask: np.ndarray
    descriptor: np.ndarray
    mask_found: bool


@dataclass(frozen=True)
class PoseResult:
    """Per-frame output of :class:`PosePipeline` (geometry in frame pixels)."""

    index: int
    t_ns: int
    keypoints_raw: Keypoints | None
    keypoints_corrected: Keypoints | None
    correction_applied: dict[str, bool]
    angles_deg: dict[str, float]
    upper_body_polygon: np.ndarray | None
    chest_point_xy: np.ndarray | None
    mask: np.ndarray | None
    mask_box_xywh: np.ndarray | None
    joints_deg: dict[str, float] | None
    filtered: bool
    reason: str
    latency_ms: dict[str, float]
    keypoints_found: int = 0
    features: PoseFeatures | None = None
    defisheye_applied: bool = False
    extras: dict[str, Any] = field(default_factory=dict)


def _points_from(kp: Keypoints, min_conf: float) -> tuple[dict[str, np.ndarray], int, list[str]]:
    """The required keypoints as a dict, how many were found, and which were imputed.

    A keypoint below ``min_conf`` keeps its (low-confidence) position when it has one; a missing elbow
    becomes the shoulder-wrist midpoint (eq. 4), a missing wrist continues the upper arm, a missing hip
    drops straight below its shoulder by 1.5 shoulder widths.
    """
    pts: dict[str, np.ndarray] = {}
    found = 0
    for n in REQUIRED_KEYPOINTS:
        p = kp.get(n)
        if p is not None:
            pts[n] = np.asarray(p, np.float64)
            if float(kp.confidence[kp.index(n)]) >= min_conf:
                found += 1
    imputed: list[str] = []
    if "left_shoulder" not in pts or "right_shoulder" not in pts:
        return pts, found, imputed
    sw = float(np.linalg.norm(pts["left_shoulder"] - pts["right_shoulder"]))
    for side in ("left", "right"):
        s, e, w = f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"
        if e not in pts and w in pts:
            pts[e] = (pts[s] + pts[w]) / 2.0
            imputed.append(e)
        if e not in pts:
            pts[e] = pts[s] + np.array([0.0, 0.8 * sw])
            imputed.append(e)
        if w not in pts:
            pts[w] = pts[e] + (pts[e] - pts[s])
            imputed.append(w)
        h = f"{side}_hip"
        if h not in pts:
            pts[h] = pts[s] + np.array([0.0, 1.5 * sw])
            imputed.append(h)
    return pts, found, imputed


def _with_points(kp: Keypoints, pts: dict[str, np.ndarray], map_xy: Any) -> Keypoints:
    xy = np.array(kp.xy, dtype=np.float64, copy=True)
    for n, p in pts.items():
        if n in kp.names:
            xy[kp.index(n)] = p
    ok = np.all(np.isfinite(xy), axis=1)
    if ok.any():
        xy[ok] = map_xy(xy[ok])
    return Keypoints(names=kp.names, xy=xy, confidence=kp.confidence, xyz_m=kp.xyz_m, xyz_frame=kp.xyz_frame)


class _Clock:
    """A step's stage latencies: ``tick(name)`` records the milliseconds since the last tick."""

    def __init__(self, lat: dict[str, float]) -> None:
        self.lat = lat
        self.t = time.perf_counter()

    def tick(self, name: str) -> None:
        t1 = time.perf_counter()
        self.lat[name] = (t1 - self.t) * 1000.0
        self.t = t1


class PosePipeline:
    """The occlusion-robust handover pose predictor; ``step(frame) -> PoseResult``.

    ``model_path=None`` loads the project's default model when it exists (``load_model=False``: features
    only, as training needs). ``keypoint_backend`` / ``segmenter`` override the ones named in the config.
    """

    def __init__(
        self,
        config: PoseConfig = PoseConfig(),
        *,
        model_path: Path | None = None,
        load_model: bool = True,
        keypoint_backend: KeypointBackend | None = None,
        segmenter: Segmenter | None = None,
        models_dir: Path | None = None,
    ) -> None:
        config.check()
        self.config = config
        self._detector: Any = None
        self._det_cache: tuple[np.ndarray, list[Any]] | None = None
        self.models_dir = default_models_dir(models_dir)
        self.person_detector_missing = ""
        if keypoint_backend is None:
            kw: dict[str, Any] = {}
            if config.keypoints == "mediapipe":
                kw["static_image_mode"] = config.static_image_mode
                kw["person_boxes"] = self._person_boxes()
            elif config.keypoints in ("onnx-pose", "ultralytics"):
                kw["weights"] = config.keypoint_weights
            keypoint_backend = KEYPOINT_BACKENDS.create(config.keypoints, **kw)
        self.keypoints = keypoint_backend
        if segmenter is None:
            skw: dict[str, Any] = (
                {"weights": config.segmenter_weights} if config.segmenter == "fastsam" else {}
            )
            segmenter = SEGMENTERS.create(config.segmenter, **skw)
        self.segmenter = segmenter
        self.defisheye = DeFisheye(
            balance=config.balance, fov_scale=config.fov_scale, enabled=config.defisheye
        )
        self.model: PoseModel | None = None
        if load_model:
            path = Path(model_path) if model_path is not None else DEFAULT_MODEL_PATH
            if path.is_file() or model_path is not None:
                self.model = PoseModel.load(path)
                if (
                    self.model.spec.mask_size != config.mask_size
                    or self.model.spec.descriptor_dim != config.descriptor_dim
                ):
                    raise HandoverStudioError(
                        f"pose model {path} expects mask_size={self.model.spec.mask_size}, descriptor "
                        f"{self.model.spec.descriptor_dim}; the config gives {config.mask_size}, {config.descriptor_dim}"
                    )
            else:
                warn_or_raise(HandoverStudioError(f"no default pose model at {path}: predictions are off"))
        self._hands: Any = None
        self._silhouette: Any = None
        self._lock = threading.Lock()
        # topic keypoints are in the recorded (distorted) image; image backends run on the rectified one
        self._kp_in_frame_pixels = config.keypoints == "topic"

    def _person_boxes(self) -> Any:
        """YOLOX person boxes for mediapipe's crop retry, or ``None`` (weights not found: said in
        ``person_detector_missing`` and in the reason of a frame where nobody is found)."""
        if not self.config.person_detector:
            return None
        from pipelines.common.detectors import YoloxDetector
        from pipelines.common.errors import MissingDependencyError

        try:
            self._detector = YoloxDetector(self.config.person_detector, models_dir=self.models_dir)
        except MissingDependencyError as e:
            self.person_detector_missing = f"no crop retry: {e}"
            return None

        def person_boxes(rgb: np.ndarray) -> list[np.ndarray]:
            found = [d for d in self._detect(rgb) if d.label == "person" and d.score >= 0.3]
            return [np.asarray(d.box_xywh, np.float64) for d in sorted(found, key=lambda d: -d.score)]

        return person_boxes

    def _detect(self, rgb: np.ndarray) -> list[Any]:
        """YOLOX's detections of ``rgb``, run once per image (the crop retry and the object share them)."""
        if self._detector is None:
            return []
        if self._det_cache is None or self._det_cache[0] is not rgb:
            self._det_cache = (rgb, self._detector(rgb))
        return list(self._det_cache[1])

    def _detected_object(
        self, rgb: np.ndarray, hands: list[np.ndarray], pts: dict[str, np.ndarray]
    ) -> np.ndarray | None:
        """The detector's box of a thing people hand over (COCO cup, bottle, ...) whose centre lies
        within ``object_reach`` hand lengths of a hand's grasp point (no hand found: of a wrist, a hand
        length taken as 0.6 forearms); the nearest one."""
        from pipelines.common.detectors import HANDOVER_CLASSES

        anchors = [grasp_point(hand) for hand in hands]
        if not anchors:
            for side in ("left", "right"):
                wr, el = pts[f"{side}_wrist"], pts[f"{side}_elbow"]
                anchors.append((wr, max(0.6 * float(np.linalg.norm(wr - el)), 10.0)))
        best: tuple[float, np.ndarray] | None = None
        for d in self._detect(rgb):
            if d.label not in HANDOVER_CLASSES or d.score < self.config.object_min_score:
                continue
            b = np.asarray(d.box_xywh, float)
            c = b[:2] + b[2:] / 2
            for gp, length in anchors:
                dist = float(np.linalg.norm(c - gp)) / length
                if dist <= self.config.object_reach and (best is None or dist < best[0]):
                    best = (dist, b)
        return None if best is None else best[1]

    def step(self, frame: Frame, object_box: np.ndarray | None = None) -> PoseResult:
        """One frame. ``object_box`` (``x, y, w, h`` frame pixels; else ``frame.extras["object_box"]``)
        is the tracker's box of the held object, when the tracker runs: the mask is sought in it."""
        if object_box is None and frame.extras:
            object_box = frame.extras.get("object_box")
        with self._lock:
            return self._step(frame, None if object_box is None else np.asarray(object_box, float))

    def _hands_near_wrists(self, rgb: np.ndarray, pts: dict[str, np.ndarray]) -> list[np.ndarray]:
        """mediapipe's hand landmarks, sought in a square around each wrist (a whole 1280x720 frame
        leaves a hand too few pixels for the palm detector); the same hand found from both wrists once."""
        h, w = rgb.shape[:2]
        windows = []
        for side in ("left", "right"):
            wr, el = pts[f"{side}_wrist"], pts[f"{side}_elbow"]
            fore = max(float(np.linalg.norm(wr - el)), 20.0)
            c, r = wr + 0.5 * (wr - el), self.config.hand_crop * fore
            x0, y0 = int(max(0, c[0] - r)), int(max(0, c[1] - r))
            x1, y1 = int(min(w, c[0] + r)), int(min(h, c[1] + r))
            windows.append((x0, y0, x1, y1))
        return self._hands_in(rgb, windows)

    def _hands_in(self, rgb: np.ndarray, windows: list[tuple[int, int, int, int]]) -> list[np.ndarray]:
        """mediapipe's hand landmarks (image pixels) found in each window ``(x0, y0, x1, y1)``; a hand
        found in two windows once."""
        if self._hands is None:
            from pipelines.common.keypoints.mediapipe_hands import MediaPipeHands

            self._hands = MediaPipeHands()
        found: list[np.ndarray] = []
        for x0, y0, x1, y1 in windows:
            if x1 - x0 < 16 or y1 - y0 < 16:
                continue
            for hand in self._hands(np.ascontiguousarray(rgb[y0:y1, x0:x1])):
                xy = hand.xy + np.array([x0, y0], float)
                centre, size = xy.mean(axis=0), max(float(np.ptp(xy, axis=0).max()), 1.0)
                if all(np.linalg.norm(centre - o.mean(axis=0)) > 0.3 * size for o in found):
                    found.append(xy)
        return found

    def _rectified_box(self, rect: Any, cam: Any, object_box: np.ndarray | None) -> np.ndarray | None:
        """``object_box`` (frame pixels) as the box around its corners in the rectified image."""
        if object_box is None or not rect.applied:
            return None if object_box is None else np.asarray(object_box, float)
        bx, by, bw, bh = object_box
        corners = np.array([[bx, by], [bx + bw, by], [bx, by + bh], [bx + bw, by + bh]], float)
        rc = self.defisheye.to_rectified(cam, corners)
        return np.array([*rc.min(axis=0), *(rc.max(axis=0) - rc.min(axis=0))], float)

    def _object_cues_mask(
        self, rect: Any, cam: Any, pts: dict[str, np.ndarray] | None, roi: tuple[int, int, int, int],
        object_box: np.ndarray | None,
    ) -> np.ndarray | None:  # fmt: skip
        """The held object's mask in the rectified image from the hand, the silhouette, the box, depth.
        Without the person's keypoints (``pts`` None), the hands and the silhouette are sought in
        ``roi`` (around the tracker's box) and there is no detector's box."""
        h, w = rect.rgb.shape[:2]
        x0, y0, x1, y1 = roi
        hands = self._hands_near_wrists(rect.rgb, pts) if pts is not None else self._hands_in(rect.rgb, [roi])
        if self._silhouette is None:
            from pipelines.common.segmenters.selfie import SelfieSilhouette

            self._silhouette = SelfieSilhouette()
        person = np.zeros((h, w), np.float32)
        person[y0:y1, x0:x1] = self._silhouette(np.ascontiguousarray(rect.rgb[y0:y1, x0:x1]))
        box = self._rectified_box(rect, cam, object_box)
        if box is None and self.config.object_detector and pts is not None:
            box = self._detected_object(rect.rgb, hands, pts)
        cues = ObjectCues(hands=tuple(hands), person=person, box_xywh=box, depth_m=rect.depth_m)
        return object_from_cues(rect.rgb, cues, min_box_share=self.config.object_box_min_share)

    def _step(self, frame: Frame, object_box: np.ndarray | None = None) -> PoseResult:
        cfg = self.config
        lat: dict[str, float] = {}
        t_start = time.perf_counter()

        def done(reason: str, **kw: Any) -> PoseResult:
            lat["total"] = (time.perf_counter() - t_start) * 1000.0
            base: dict[str, Any] = dict(
                index=frame.index, t_ns=frame.t_ns, keypoints_raw=None, keypoints_corrected=None,
                correction_applied={}, angles_deg={}, upper_body_polygon=None, chest_point_xy=None,
                mask=None, mask_box_xywh=None, joints_deg=None, filtered=True, reason=reason, latency_ms=lat,
                extras={} if object_box is None else {"object_box": tuple(float(v) for v in object_box)},
            )  # fmt: skip
            base.update(kw)
            return PoseResult(**base)

        if frame.color is None:
            return done("no colour image")
        cam = frame.camera
        if cam is not None and (cam.width, cam.height) != (frame.color.shape[1], frame.color.shape[0]):
            cam = None  # a camera_info that does not describe this image: skip the de-fisheye
        clock = _Clock(lat)
        rect = self.defisheye.rectify(frame.color, frame.depth_m, cam)
        clock.tick("defisheye")
        kp, retry = self._keypoints_rectified(rect, cam, frame)
        clock.tick("keypoints")

        def to_frame(xy: np.ndarray) -> np.ndarray:
            return self.defisheye.to_frame(cam, xy)

        if kp is None:
            return done(
                self._no_person_reason(frame), defisheye_applied=rect.applied,
                **self._mask_without_person(rect, cam, object_box, clock),
            )  # fmt: skip
        pts, found, imputed = _points_from(kp, cfg.min_confidence)
        kp_raw_frame = _with_points(kp, {}, to_frame)
        if "left_shoulder" not in pts or "right_shoulder" not in pts or found < cfg.min_found:
            return done(
                f"keypoints failed: {found}/{len(REQUIRED_KEYPOINTS)} found",
                keypoints_raw=kp_raw_frame, keypoints_found=found, defisheye_applied=rect.applied,
                **self._mask_without_person(rect, cam, object_box, clock),
            )  # fmt: skip
        applied, angles = self._arm_branch(pts, rect.rgb.shape[1])
        clock.tick("angles")
        polygon = upper_body_polygon(pts)
        chest = lower_chest_point(pts, cfg.chest_side)
        full_mask, final = self._mask_branch(rect, cam, kp, pts, polygon, chest, object_box, clock)
        features = self._features(final, pts, angles)
        clock.tick("descriptor")
        joints = self._predict(features)
        clock.tick("dnn")
        mask_frame, box = self._mask_in_frame(cam, full_mask)
        result = PoseResult(
            index=frame.index,
            t_ns=frame.t_ns,
            keypoints_raw=kp_raw_frame,
            keypoints_corrected=_with_points(kp, pts, to_frame),
            correction_applied=applied,
            angles_deg=angles,
            upper_body_polygon=to_frame(polygon),
            chest_point_xy=to_frame(chest[None])[0],
            mask=mask_frame,
            mask_box_xywh=box,
            joints_deg=joints,
            filtered=False,
            reason="ok" if not imputed else "imputed " + ",".join(imputed),
            latency_ms=lat,
            keypoints_found=found,
            features=features,
            defisheye_applied=rect.applied,
            extras={
                **({"keypoint_retry": retry} if retry else {}),
                **({} if object_box is None else {"object_box": tuple(float(v) for v in object_box)}),
            },
        )
        clock.tick("map_back")
        lat["total"] = (time.perf_counter() - t_start) * 1000.0
        return result

    def _keypoints_rectified(self, rect: Any, cam: Any, frame: Frame) -> tuple[Keypoints | None, str]:
        """The backend's keypoints in the rectified image, and the crop retry it used ('' when none)."""
        kp = self.keypoints(rect.rgb, frame)
        retry = str(getattr(self.keypoints, "last_retry", ""))
        if kp is not None and self._kp_in_frame_pixels and rect.applied:
            ok = np.all(np.isfinite(kp.xy), axis=1)
            xy = np.full_like(np.asarray(kp.xy, float), np.nan)
            xy[ok] = self.defisheye.to_rectified(cam, kp.xy[ok])
            kp = Keypoints(kp.names, xy, kp.confidence, kp.xyz_m, kp.xyz_frame)
        return kp, retry

    def _no_person_reason(self, frame: Frame) -> str:
        reason = f"no person detected by {self.config.keypoints}"
        if self.person_detector_missing:
            reason += f" ({self.person_detector_missing})"
        if frame.keypoints is not None and self.config.keypoints != "topic":
            reason += (
                "; this recording carries a keypoint topic: choose the 'topic' keypoint backend to use it"
            )
        return reason

    def _arm_branch(self, pts: dict[str, np.ndarray], width: int) -> tuple[dict[str, bool], dict[str, float]]:
        """Branch 1: arm correction (eqs. 1-4, ``pts``' elbows corrected in place) and the four angles
        (eqs. 5-10)."""
        tol = self.config.tolerance * width
        applied: dict[str, bool] = {}
        for side in ("left", "right"):
            c = correct_arm(pts[f"{side}_shoulder"], pts[f"{side}_elbow"], pts[f"{side}_wrist"], tol)
            pts[f"{side}_elbow"] = c.elbow_xy
            applied[side] = c.applied
        return applied, arm_angles(pts)

    def _mask_without_person(
        self, rect: Any, cam: Any, object_box: np.ndarray | None, clock: _Clock
    ) -> dict[str, Any]:
        """A filtered frame's object mask from the tracker's box alone (``mask``, ``mask_box_xywh``;
        empty without a box or the object cues): the object is where the tracker says even when the
        person is not found (their head above the image), and the dashboard still shows it. The hands
        and the silhouette are sought around the box (grown by its size each side)."""
        cfg = self.config
        box = self._rectified_box(rect, cam, object_box)
        if box is None or not cfg.object_cues or cfg.segmenter != "default":
            return {}
        h, w = rect.rgb.shape[:2]
        lo, hi = box[:2] - box[2:], box[:2] + 2 * box[2:]
        x0, y0 = int(max(0, np.floor(lo[0]))), int(max(0, np.floor(lo[1])))
        x1, y1 = int(min(w, np.ceil(hi[0]))), int(min(h, np.ceil(hi[1])))
        if x1 - x0 < 8 or y1 - y0 < 8:
            return {}
        full = self._object_cues_mask(rect, cam, None, (x0, y0, x1, y1), object_box)
        clock.tick("mask")
        mask, mask_box = self._mask_in_frame(cam, full)
        return {} if mask is None else {"mask": mask, "mask_box_xywh": mask_box}

    def _mask_branch(
        self, rect: Any, cam: Any, kp: Keypoints, pts: dict[str, np.ndarray], polygon: np.ndarray,
        chest: np.ndarray, object_box: np.ndarray | None, clock: _Clock,
    ) -> tuple[np.ndarray | None, Any]:  # fmt: skip
        """Branch 2: the object mask (III-B) on an ROI around the upper body: from the scene's cues, else
        from the segmenter's segments; ``(full mask, finalized crop)``, both None when there is none."""
        cfg = self.config
        h, w = rect.rgb.shape[:2]
        body = np.array([pts[n] for n in REQUIRED_KEYPOINTS])
        lo, hi = body.min(axis=0), body.max(axis=0)
        grow = cfg.roi_margin * (hi - lo)
        x0, y0 = (int(max(0, np.floor(v))) for v in lo - grow)
        x1, y1 = int(min(w, np.ceil(hi[0] + grow[0]))), int(min(h, np.ceil(hi[1] + grow[1])))
        roi_ok = x1 - x0 >= 8 and y1 - y0 >= 8
        full_mask: np.ndarray | None = None
        final = None
        if cfg.object_cues and cfg.segmenter == "default" and roi_ok:
            full_mask = self._object_cues_mask(rect, cam, pts, (x0, y0, x1, y1), object_box)
            clock.lat["segmentation"] = 0.0
            if full_mask is not None:
                final = finalize_mask(full_mask, border_px=cfg.border_px, size=cfg.mask_size)
        if full_mask is None and roi_ok:
            full_mask, final = self._segmented_mask(rect, kp, pts, polygon, chest, (x0, y0, x1, y1), clock)
        else:
            clock.lat["segmentation"] = 0.0
        clock.tick("mask")
        return full_mask, final

    def _segmented_mask(
        self, rect: Any, kp: Keypoints, pts: dict[str, np.ndarray], polygon: np.ndarray, chest: np.ndarray,
        roi: tuple[int, int, int, int], clock: _Clock,
    ) -> tuple[np.ndarray | None, Any]:  # fmt: skip
        """The segmenter's segments of the ROI, the object's chosen among them (``select_object_segment``)."""
        cfg = self.config
        h, w = rect.rgb.shape[:2]
        x0, y0, x1, y1 = roi
        off = np.array([x0, y0], float)
        roi_rgb = np.ascontiguousarray(rect.rgb[y0:y1, x0:x1])
        roi_depth = None if rect.depth_m is None else rect.depth_m[y0:y1, x0:x1]
        person = getattr(self.keypoints, "last_person_mask", None)
        person_roi = None
        if person is not None and person.shape == (h, w):
            person_roi = person[y0:y1, x0:x1] > 0.5
        borders = (y0 == 0, y1 == h, x0 == 0, x1 == w)
        segs = self.segmenter(roi_rgb, depth_m=roi_depth, person_mask=person_roi, image_borders=borders)
        clock.tick("segmentation")
        shape = segs.shape
        roi_pts = {k: v - off for k, v in pts.items()}
        torso = polygon_mask(polygon - off, shape, segs.scale)
        limbs = limbs_mask(roi_pts, shape, segs.scale)
        pm = None
        if person_roi is not None:
            pm = (
                cv2.resize(person_roi.astype(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
                > 0
            )
        small = (
            roi_rgb
            if shape == roi_rgb.shape[:2]
            else cv2.resize(roi_rgb, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
        )
        lab = rgb_to_lab(small)
        nose = kp.get("nose", cfg.min_confidence)
        shoulder_width = float(np.linalg.norm(pts["left_shoulder"] - pts["right_shoulder"]))
        color_pts = dict(roi_pts, **({"nose": nose - off} if nose is not None else {}))
        sel = select_object_segment(
            segs, chest_xy=chest - off, torso_mask=torso, limb_mask=limbs, person_mask=pm,
            image_lab=lab, person_lab=person_colors(lab, color_pts, segs.scale),
            max_iou=cfg.max_person_iou, max_person_share=cfg.max_person_share,
            max_color_distance=cfg.max_color_distance,
            head_mask=head_mask(color_pts, shape, segs.scale),
            min_area_px=cfg.min_object_area * shoulder_width**2,
            wrists_xy=np.array([roi_pts["left_wrist"], roi_pts["right_wrist"]]),
            max_wrist_distance_px=cfg.max_wrist_distance * shoulder_width,
        )  # fmt: skip
        if sel.index is None:
            return None, None
        roi_mask = upsample_mask(segs.masks[sel.index], (y1 - y0, x1 - x0))
        if cfg.refine:
            roi_mask = self.segmenter.refine(roi_rgb, roi_mask)
        full_mask = np.zeros((h, w), bool)
        full_mask[y0:y1, x0:x1] = roi_mask
        return full_mask, finalize_mask(full_mask, border_px=cfg.border_px, size=cfg.mask_size)

    def _features(self, final: Any, pts: dict[str, np.ndarray], angles: dict[str, float]) -> PoseFeatures:
        """Branch 3: the Fourier descriptor (eq. 12) of the final mask and the pose vector (eq. 13)."""
        cfg = self.config
        crop = final.crop if final is not None else np.zeros((cfg.mask_size, cfg.mask_size), np.float32)
        fd = fourier_descriptor(
            mask_contour(crop > 0.5) if final is not None else None,
            n_points=cfg.contour_points, n_coefficients=cfg.fd_coefficients,
        )  # fmt: skip
        pv = pose_vector(np.array([pts[n] for n in POSE_VECTOR_KEYPOINTS]))
        return PoseFeatures(
            angles=np.array([angles[n] for n in ANGLE_NAMES], np.float32), mask=crop,
            descriptor=combined_descriptor(fd, pv), mask_found=final is not None,
        )  # fmt: skip

    def _predict(self, features: PoseFeatures) -> dict[str, float] | None:
        """The DNN's 14 joint angles (None without a model)."""
        if self.model is None:
            return None
        y = self.model.predict(features.angles[None], features.mask[None], features.descriptor[None])[0]
        return {n: float(v) for n, v in zip(self.model.joint_names, y, strict=True)}

    def _mask_in_frame(
        self, cam: Any, full_mask: np.ndarray | None
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The rectified mask back in the frame's pixels, and its bounding box."""
        if full_mask is None:
            return None, None
        mask_frame = self.defisheye.mask_to_frame(cam, full_mask)
        bx, by, bw, bh = cv2.boundingRect(mask_frame.astype(np.uint8))
        return mask_frame, (np.array([bx, by, bw, bh], np.float64) if bw > 0 and bh > 0 else None)
