"""Initialisation (fast-perception paper, section 3.1): a detector first, then the skeleton fallback.

The hands come from mediapipe's hand model (palm detector and hand landmarks, which need no body in
view) at their measured size (``hand_model_box``), and from the skeleton's wrists (``merge_hands``), a
wrist box sized from the forearm: a skeleton placed on an arm alone gets that a third of the hand's
size, but on a whole person it scales the reach to an object on the table. With neither on a frame, the
box a start from the wrist is tracking stands for the hand, at the hand's last measured size
(``tracked_hand``). With a hand, the object is a handover-class detection near one, no more than two
hand sides across (``near_hand``, ``pick_near_hand``): first one touching a hand, in the whole frame,
else in a detector-sized crop around each hand at the camera's own resolution (``hand_crops``:
YOLOX-Nano sees a 1280x720 frame shrunk to 416 px, where a clear cup is a dozen pixels wide), else one
within two hand sides of a hand in the whole frame (the object on the table before the hand takes it).
Without a hand, the best-scoring handover-class detection. When nothing is detected the object is
assumed hidden by the hand or unknown to the detector, and a box is drawn around the skeleton's more
confident wrist: centred a little beyond it along the forearm, sized from the forearm length. Keypoints
come from ``Frame.keypoints`` (a recorded topic) when present, else from a keypoint backend of
``pipelines.common.keypoints.KEYPOINT_BACKENDS`` by name (imported lazily); the hand model from
``pipelines.common.keypoints.mediapipe_hands``.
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


def hand_boxes(
    keypoints: Keypoints, width: int, height: int, *, min_confidence: float = 0.3, scale: float = 0.9
) -> list[tuple[np.ndarray, str]]:
    """A box around each wrist seen with ``min_confidence``, the more confident first:
    ``[(box_xywh, side), ...]`` (``_hand_box``)."""
    seen = []
    for side in ("right", "left"):
        if keypoints.get(f"{side}_wrist", min_confidence) is not None:
            seen.append((float(keypoints.confidence[keypoints.index(f"{side}_wrist")]), side))
    seen.sort(key=lambda cs: -cs[0])  # stable: right first on a tie
    return [(_hand_box(keypoints, side, width, height, min_confidence, scale), side) for _, side in seen]


def wrist_box(
    keypoints: Keypoints, width: int, height: int, *, min_confidence: float = 0.3, scale: float = 0.9
) -> tuple[np.ndarray, str] | None:
    """A box around the more confident wrist: ``(box_xywh, side)`` or None (``hand_boxes``' first)."""
    hands = hand_boxes(keypoints, width, height, min_confidence=min_confidence, scale=scale)
    return hands[0] if hands else None


def _hand_box(
    keypoints: Keypoints, side: str, width: int, height: int, min_confidence: float, scale: float
) -> np.ndarray:
    """The box around one wrist. Centre: the wrist pushed 40 % of the forearm further out (the held
    object is past the wrist); side: ``scale`` x the forearm length (at least 24 px), clipped to the
    image."""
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
    return np.array([x0, y0, x1 - x0, y1 - y0])


def box_gap(a_xywh: np.ndarray, b_xywh: np.ndarray) -> float:
    """The distance between two boxes (px): 0 when they touch or overlap."""
    dx = max(a_xywh[0] - (b_xywh[0] + b_xywh[2]), b_xywh[0] - (a_xywh[0] + a_xywh[2]), 0.0)
    dy = max(a_xywh[1] - (b_xywh[1] + b_xywh[3]), b_xywh[1] - (a_xywh[1] + a_xywh[3]), 0.0)
    return float(np.hypot(dx, dy))


def near_hand(
    det_xywh: np.ndarray, hand_xywh: np.ndarray, *, reach: float | None = None, max_size: float = 2.0
) -> bool:
    """A detection can be the object in (or reached for by) this hand: its box touches the hand's box
    (``reach`` None), or its centre is within ``reach`` hand sides of the hand box's centre; and it is
    at most ``max_size`` hand sides across (what one hand holds: a keyboard, a chessboard on the
    table or a shelf the hand passes are larger)."""
    side = float(max(hand_xywh[2], hand_xywh[3]))
    if float(max(det_xywh[2], det_xywh[3])) > max_size * side:
        return False
    if reach is None:
        return box_gap(det_xywh, hand_xywh) == 0.0
    return float(np.linalg.norm(box_centre(det_xywh) - box_centre(hand_xywh))) <= reach * side


def pick_near_hand(
    detections: list[Detection],
    hands_xywh: list[np.ndarray],
    *,
    reach: float | None = None,
    classes: frozenset[str] = HANDOVER_CLASSES,
    min_score: float = 0.2,
    max_size: float = 2.0,
) -> Detection | None:
    """The handover-class detection near a hand (``near_hand``: touching it, or within ``reach``),
    the best of score / (1 + its centre's distance to that hand's centre in hand sides); None when
    none is. Near the hand is the evidence that a detection is the handed object: a detection
    elsewhere, however confident, is something on the table or in the room."""
    best: tuple[float, Detection] | None = None
    for d in detections:
        if d.label not in classes or d.score < min_score:
            continue
        for hand in hands_xywh:
            if not near_hand(d.box_xywh, hand, reach=reach, max_size=max_size):
                continue
            side = float(max(hand[2], hand[3])) or 1.0
            rank = d.score / (1.0 + float(np.linalg.norm(box_centre(d.box_xywh) - box_centre(hand))) / side)
            if best is None or rank > best[0]:
                best = (rank, d)
    return None if best is None else best[1]


def hand_crops(
    hands_xywh: list[np.ndarray], width: int, height: int, size: int
) -> list[tuple[int, int, int, int]]:
    """Crops ``x0, y0, x1, y1`` of ``size`` px (the detector's input, at the image's own resolution)
    centred on each hand and kept inside the image; a hand already inside an earlier crop adds none.
    None at all when the image is no larger than ``size`` (the detector sees it whole, unshrunk)."""
    if max(width, height) <= size:
        return []
    out: list[tuple[int, int, int, int]] = []
    for hand in hands_xywh:
        hx0, hy0 = float(hand[0]), float(hand[1])
        hx1, hy1 = hx0 + float(hand[2]), hy0 + float(hand[3])
        if any(x0 <= hx0 and y0 <= hy0 and hx1 <= x1 and hy1 <= y1 for x0, y0, x1, y1 in out):
            continue
        cx, cy = box_centre(hand)
        sw, sh = min(size, width), min(size, height)
        x0 = int(np.clip(round(cx - sw / 2), 0, width - sw))
        y0 = int(np.clip(round(cy - sh / 2), 0, height - sh))
        out.append((x0, y0, x0 + sw, y0 + sh))
    return out


def hand_model_box(xy: np.ndarray, width: int, height: int, *, scale: float = 2.0) -> np.ndarray:
    """The box of one hand from the hand model's 21 landmarks ``xy (21, 2)`` px: a square on the
    landmarks' centre, its side ``scale`` x the wrist-to-middle-knuckle length (the palm, which curled
    fingers do not shorten; 2 of them are about a hand's length), at least the landmarks' own extent,
    clipped to the image. The hand's size is measured here, not guessed from a forearm: a skeleton that
    mediapipe's pose model places on an arm alone (no body in view) can be a third of the real size."""
    xy = np.asarray(xy, float)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    palm = float(np.linalg.norm(xy[9] - xy[0]))
    s = max(scale * palm, float(np.max(hi - lo)), 24.0)
    centre = (lo + hi) / 2
    x0, y0 = np.clip(centre - s / 2, 0, [width - 2, height - 2])
    x1, y1 = np.clip(centre + s / 2, [x0 + 2, y0 + 2], [width, height])
    return np.array([x0, y0, x1 - x0, y1 - y0])


def merge_hands(measured_xywh: list[np.ndarray], wrists_xywh: list[np.ndarray]) -> list[np.ndarray]:
    """The hands to look near: the hand model's boxes (the hand at its measured size) first, then the
    skeleton's wrist boxes, each kept with its own size. The two sizes answer two questions: what one
    hand holds (the measured hand) and how far from the hand an object on the table can be before it is
    taken (the wrist box, sized from the forearm: about an arm's reach at two of its sides). A detection
    near either is near the hand."""
    return [np.asarray(b, float) for b in measured_xywh] + [np.asarray(b, float) for b in wrists_xywh]


def tracked_hand(box_xywh: np.ndarray, hand_side_px: float | None) -> np.ndarray:
    """The tracked box standing for the hand (a start from the wrist, followed): on its centre, its
    side at least ``hand_side_px``, the hand's size last measured by the hand model (the box's own size
    is the skeleton's guess at the start)."""
    b = np.asarray(box_xywh, float)
    s = max(float(b[2]), float(b[3]), hand_side_px or 0.0)
    c = box_centre(b)
    return np.array([c[0] - s / 2, c[1] - s / 2, s, s])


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
        reach: float = 2.0,
        hands: str | None = "mediapipe",
    ) -> None:
        self.detector_name = detector
        self.keypoints_name = keypoints
        self.hands_name = hands  # the hand model that measures the hands ("mediapipe": its palm model)
        self.models_dir = models_dir
        self.min_score = min_score
        self.reach = reach  # hand sides from the hand box's centre (pick_near_hand)
        self._detector: Any = None
        self._keypoints: Any = None
        self._hands: Any = None
        self.hand_side_px: float | None = None  # the hand's size, last measured by the hand model
        self.unavailable: dict[str, str] = {}

    def forget(self) -> None:
        """Start a new sequence: the last measured hand size is another sequence's."""
        self.hand_side_px = None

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

    def _measure_hands(self, rgb: np.ndarray) -> list[np.ndarray]:
        """The hand model's box of each hand in ``rgb`` (``hand_model_box``), the most confident first;
        the first's side is kept as the hand's size. None without the hand model."""
        if not self.hands_name or "hands" in self.unavailable:
            return []
        if self._hands is None:
            if self.hands_name != "mediapipe":
                raise HandoverStudioError(f"hands {self.hands_name!r}: the hand model is 'mediapipe' or none")
            try:
                from pipelines.common.keypoints.mediapipe_hands import MediaPipeHands

                self._hands = MediaPipeHands()
            except (ImportError, HandoverStudioError) as e:
                self.unavailable["hands"] = str(e)
                log.warning("initialisation without the hand model: %s", e)
                return []
        h, w = rgb.shape[:2]
        found = sorted(self._hands(rgb), key=lambda hand: -hand.score)
        boxes = [hand_model_box(hand.xy, w, h) for hand in found]
        if boxes:
            self.hand_side_px = float(max(boxes[0][2], boxes[0][3]))
        return boxes

    def __call__(self, frame: Frame, hand_xywh: np.ndarray | None = None) -> InitResult:
        """The initial box of ``frame``. ``hand_xywh``: where the hand is when neither the skeleton nor
        the hand model sees one this frame (the box a start from the wrist is tracking); a detection
        must then be near it, taken at the hand's last measured size (``tracked_hand``)."""
        if frame.color is None:
            return InitResult(None, "none", reason="frame has no colour image")
        h, w = frame.color.shape[:2]
        kp = self._get_keypoints(frame)
        hands = hand_boxes(kp, w, h) if kp is not None else []
        det = self._get_detector()
        if det is not None:
            near = merge_hands(self._measure_hands(frame.color), [b for b, _ in hands])
            if not near and hand_xywh is not None:
                near = [tracked_hand(np.asarray(hand_xywh, float), self.hand_side_px)]
            # with no box to fall back on (no skeleton wrist, nothing tracked), the best detection
            # anywhere rather than none: the near-hand rule chooses between a detection and the wrist
            d = self._detect(det, frame.color, near, anywhere=not hands and hand_xywh is None)
            if d is not None:
                return InitResult(d.box_xywh.copy(), "detector", d.score, d.label)
        if hands:
            return InitResult(hands[0][0], "skeleton", 0.0, f"{hands[0][1]}_wrist")
        return InitResult(None, "none", reason="no detection and no wrist keypoint")

    def _detect(
        self, det: Any, rgb: np.ndarray, hands: list[np.ndarray], *, anywhere: bool = False
    ) -> Detection | None:
        """Without a hand, the best detection. With one: a detection touching a hand, in the whole
        frame, else in the crops around the hands at the image's own resolution; else one within
        ``reach`` of a hand in the whole frame (the object on the table before the hand takes it); else,
        when ``anywhere``, the best detection."""
        found = det(rgb)
        if not hands:
            return pick_detection(found, min_score=self.min_score)
        d = pick_near_hand(found, hands, min_score=self.min_score)
        if d is None:
            d = pick_near_hand(self._detect_in_crops(det, rgb, hands), hands, min_score=self.min_score)
        if d is None:
            d = pick_near_hand(found, hands, reach=self.reach, min_score=self.min_score)
        if d is None and anywhere:
            d = pick_detection(found, min_score=self.min_score)
        return d

    @staticmethod
    def _detect_in_crops(det: Any, rgb: np.ndarray, hands: list[np.ndarray]) -> list[Detection]:
        """The detections of a crop around each hand at the image's own resolution (``hand_crops``),
        in the frame's pixels; none when the detector's input size is unknown."""
        size = getattr(det, "input_size", None)
        if not isinstance(size, int):
            return []
        out = []
        for x0, y0, x1, y1 in hand_crops(hands, rgb.shape[1], rgb.shape[0], size):
            for d in det(np.ascontiguousarray(rgb[y0:y1, x0:x1])):
                box = d.box_xywh + np.array([x0, y0, 0.0, 0.0])
                out.append(Detection(box, d.score, d.class_id, d.label))
        return out

    def close(self) -> None:
        for backend in (self._keypoints, self._hands):
            close = getattr(backend, "close", None)
            if callable(close):
                close()
