"""NanoTrack v2 run directly through ``cv2.dnn``: the Siamese matcher THOR's memory needs.

``cv2.TrackerNano`` keeps one template and its own search state, so a THOR memory built on it needs a
tracker per template, each searching around wherever *it* last was. Here the two ONNX networks run
directly (the same files and the same pre/post-processing as OpenCV's ``tracker_nano.cpp``, which
follows the NanoTrack / pysot reference):

- ``template_features``: the exemplar crop (127 px, context 0.5) -> backbone -> ``1x48x8x8``; a template
  is just this array, so THOR can keep, swap and compare as many as it likes;
- ``search_features``: one 255 px search crop around the *caller's* hint (the Kalman filter's box, with
  flow and depth in it) -> backbone once per frame, shared by every template (THOR's shared search);
- ``head`` (template, search) -> classification ``1x2x16x16`` and box regression ``1x4x16x16``, decoded
  by :func:`decode` with the scale / ratio penalty, the cosine window and the size learning rate.

The one deliberate difference to OpenCV: its scale penalty divides by the size of the target *position*
(``sizeCal(targetPos[0], targetPos[1])``, a known slip); here it is the scaled target size, as in pysot.
The score returned is the classification score at the chosen peak (without the window term), a
confidence the filter can use.

Size: the reference blends the new size into the old with ``lr = penalty x score x 0.37`` every frame.
Here the matcher runs on every 3rd frame and the Kalman filter does the smoothing, so the default
``size_lr`` is 3.0 (``lr`` capped at 1: a confident match gives its own size). On the generated approaches
(objects growing from ~40 to ~250 px in two seconds) the reference rate left THOR-f's box at a fraction
of the object (IoU 0.29 vs 0.64 on ``simple`` seed 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipelines.common.boxes import crop as crop_box
from pipelines.common.boxes import cxcywh_to_xywh
from pipelines.common.detectors import find_model
from pipelines.common.errors import HandoverStudioError, MissingDependencyError

EXEMPLAR_SIZE = 127
INSTANCE_SIZE = 255
STRIDE = 16
SCORE_SIZE = (INSTANCE_SIZE - EXEMPLAR_SIZE) // STRIDE + 8  # 16
CONTEXT_AMOUNT = 0.5
WINDOW_INFLUENCE = 0.455
PENALTY_K = 0.055
SIZE_LR = 0.37  # the reference's size learning rate (tracking every frame)
THOR_SIZE_LR = 3.0  # ours: the Siamese runs every 3rd frame behind a Kalman filter (capped at 1)


def context_side(w: float, h: float, context: float = CONTEXT_AMOUNT) -> float:
    """Side of the square exemplar region around a ``w x h`` target (pysot's ``s_z``)."""
    p = context * (w + h)
    return float(np.sqrt((w + p) * (h + p)))


def mean_colour(img: np.ndarray) -> np.ndarray:
    """The image's mean colour per channel: numpy's ``img.reshape(-1, C).mean(axis=0)``, bit for bit (the
    channel sums of 8-bit pixels are exact in float64, and both divide them by the pixel count), from
    OpenCV's channel sums, ~15x faster on a 640x480 frame (~0.7 ms against ~10)."""
    n_ch = img.shape[2]
    if n_ch > 4 or img.dtype != np.uint8:
        return img.reshape(-1, n_ch).mean(axis=0)
    return np.array(cv2.sumElems(img)[:n_ch]) / (img.shape[0] * img.shape[1])


def subwindow(img: np.ndarray, center_xy: tuple[float, float], side: int, out_side: int) -> np.ndarray:
    """The ``side``-pixel square centred at ``center_xy`` resized to ``out_side``; outside the image it
    is filled with the image's mean colour (as the reference does)."""
    H, W = img.shape[:2]
    side = max(int(side), 2)
    c = (side + 1) // 2
    x0, y0 = int(center_xy[0]) - c, int(center_xy[1]) - c
    x1, y1 = x0 + side, y0 + side
    pl, pt = max(0, -x0), max(0, -y0)
    pr, pb = max(0, x1 - W), max(0, y1 - H)
    if pl or pt or pr or pb:
        if x1 <= 0 or y1 <= 0 or x0 >= W or y0 >= H:  # wholly outside: a flat crop
            colour = mean_colour(img)
            return np.broadcast_to(colour.astype(img.dtype), (out_side, out_side, img.shape[2])).copy()
        mean = [float(v) for v in mean_colour(img)]
        crop = img[max(y0, 0) : min(y1, H), max(x0, 0) : min(x1, W)]
        crop = cv2.copyMakeBorder(crop, pt, pb, pl, pr, cv2.BORDER_CONSTANT, value=mean)
    else:
        crop = img[y0:y1, x0:x1]
    return cv2.resize(crop, (out_side, out_side), interpolation=cv2.INTER_LINEAR)


def _grids() -> tuple[np.ndarray, np.ndarray]:
    r = (np.arange(SCORE_SIZE, dtype=np.float32) - SCORE_SIZE // 2) * STRIDE + INSTANCE_SIZE // 2
    gx, gy = np.meshgrid(r, r)  # x varies along columns, y along rows
    return gx, gy


GRID_X, GRID_Y = _grids()
HANNING = np.outer(np.hanning(SCORE_SIZE), np.hanning(SCORE_SIZE)).astype(np.float32)


def _size(w: np.ndarray | float, h: np.ndarray | float) -> np.ndarray | float:
    pad = (w + h) * 0.5
    return np.sqrt((w + pad) * (h + pad))


def _softmax_fg(cls: np.ndarray) -> np.ndarray:
    c = cls.reshape(2, SCORE_SIZE, SCORE_SIZE).astype(np.float64)
    m = c.max(axis=0)
    e = np.exp(c - m)
    return (e[1] / (e[0] + e[1])).astype(np.float32)


@dataclass(frozen=True)
class Decoded:
    """The best candidate of one search: centre offset and size in search-crop pixels, its scores."""

    dx: float
    dy: float
    w: float
    h: float
    score: float  # classification score at the peak
    pscore: float  # penalised and windowed score that chose the peak
    lr: float  # size learning rate (penalty x score x SIZE_LR)


def decode(
    cls: np.ndarray,
    loc: np.ndarray,
    target_wh_search: tuple[float, float],
    *,
    window_influence: float = WINDOW_INFLUENCE,
    penalty_k: float = PENALTY_K,
    size_lr: float = SIZE_LR,
) -> Decoded:
    """Pick the best anchor-free candidate of NanoTrack's head outputs.

    ``cls`` ``(1, 2, S, S)`` logits, ``loc`` ``(1, 4, S, S)`` left/top/right/bottom distances in search
    pixels, ``target_wh_search`` the expected size in search pixels (scale and ratio penalties)."""
    score = _softmax_fg(cls)
    d = loc.reshape(4, SCORE_SIZE, SCORE_SIZE)
    x1, y1 = GRID_X - d[0], GRID_Y - d[1]
    x2, y2 = GRID_X + d[2], GRID_Y + d[3]
    pw, ph = np.maximum(x2 - x1, 1e-3), np.maximum(y2 - y1, 1e-3)
    tw, th = max(float(target_wh_search[0]), 1e-3), max(float(target_wh_search[1]), 1e-3)
    sc = _size(pw, ph) / _size(tw, th)
    sc = np.maximum(sc, 1 / sc)
    rc = (tw / th) / (pw / ph)
    rc = np.maximum(rc, 1 / rc)
    penalty = np.exp(-(rc * sc - 1) * penalty_k)
    pscore = penalty * score
    pscore = pscore * (1 - window_influence) + HANNING * window_influence
    i = int(np.argmax(pscore))
    r, c = divmod(i, SCORE_SIZE)
    return Decoded(
        dx=float((x1[r, c] + x2[r, c]) / 2 - INSTANCE_SIZE // 2),
        dy=float((y1[r, c] + y2[r, c]) / 2 - INSTANCE_SIZE // 2),
        w=float(pw[r, c]),
        h=float(ph[r, c]),
        score=float(score[r, c]),
        pscore=float(pscore[r, c]),
        lr=float(min(1.0, penalty[r, c] * score[r, c] * size_lr)),
    )


class NanoTrackNets:
    """The NanoTrack v2 backbone and head (RGB input 0-255, as TrackerNano feeds them).

    The search crop (255 px) and the head run through onnxruntime on one thread (~6x faster than
    ``cv2.dnn`` here); the exemplar crop (127 px) through ``cv2.dnn``, which reshapes the backbone to
    any input size while onnxruntime keeps the file's fixed 255 px input. Templates are made rarely."""

    def __init__(
        self,
        *,
        models_dir: str | Path | None = None,
        backbone: str = "nanotrack_v2_backbone.onnx",
        head: str = "nanotrack_v2_head.onnx",
        threads: int = 1,
    ) -> None:
        self.backbone_path = find_model(backbone, models_dir, what="NanoTrack backbone")
        self.head_path = find_model(head, models_dir, what="NanoTrack head")
        try:
            self.backbone = cv2.dnn.readNet(str(self.backbone_path))
        except cv2.error as e:
            raise HandoverStudioError(f"cannot load NanoTrack backbone {self.backbone_path}: {e}") from e
        try:
            import onnxruntime as ort
        except ImportError as e:  # a dependency of the project; say what is missing
            raise MissingDependencyError("the nanotrack-thor matcher needs onnxruntime") from e
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        try:
            self._search_sess = ort.InferenceSession(
                str(self.backbone_path), so, providers=["CPUExecutionProvider"]
            )
            self._head_sess = ort.InferenceSession(
                str(self.head_path), so, providers=["CPUExecutionProvider"]
            )
        except Exception as e:  # onnxruntime raises its own exception types
            raise HandoverStudioError(
                f"cannot load NanoTrack ONNX ({self.backbone_path}, {self.head_path}): {e}"
            ) from e
        self._search_input = self._search_sess.get_inputs()[0].name

    def template_features(self, crop_rgb: np.ndarray) -> np.ndarray:
        """Backbone features of the 127 px exemplar crop: ``1x48x8x8``."""
        blob = cv2.dnn.blobFromImage(np.ascontiguousarray(crop_rgb), 1.0)
        self.backbone.setInput(blob)
        return np.array(self.backbone.forward(), np.float32, copy=True)

    def search_features(self, crop_rgb: np.ndarray) -> np.ndarray:
        """Backbone features of the 255 px search crop: ``1x48x16x16``."""
        blob = cv2.dnn.blobFromImage(np.ascontiguousarray(crop_rgb), 1.0)
        return np.asarray(self._search_sess.run(None, {self._search_input: blob})[0], np.float32)

    def head(self, z: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cls, loc = self._head_sess.run(["output1", "output2"], {"input1": z, "input2": x})
        return np.asarray(cls), np.asarray(loc)


@dataclass(eq=False)
class NanoTemplate:
    """A template: its backbone features and the box it was cut from."""

    z: np.ndarray
    box_xywh: np.ndarray


class SharedSearchNanoTrack:
    """THOR's matcher on NanoTrack v2: templates are feature arrays, every template of a step is matched
    in one search region around the caller's hint (its backbone features computed once)."""

    name = "nanotrack-thor"
    stateful = False

    def __init__(
        self,
        *,
        models_dir: str | Path | None = None,
        size_lr: float = THOR_SIZE_LR,
        window_influence: float = WINDOW_INFLUENCE,
        **net_kwargs: Any,
    ) -> None:
        self.nets = NanoTrackNets(models_dir=models_dir, **net_kwargs)
        self.size_lr = size_lr
        self.window_influence = window_influence
        self._search: tuple[np.ndarray, tuple[float, ...], np.ndarray, float] | None = None

    def init(self, rgb: np.ndarray, box_xywh: np.ndarray) -> NanoTemplate:
        x, y, w, h = (float(v) for v in box_xywh)
        w, h = max(w, 2.0), max(h, 2.0)
        crop = subwindow(rgb, (x + w / 2, y + h / 2), int(context_side(w, h)), EXEMPLAR_SIZE)
        return NanoTemplate(self.nets.template_features(crop), np.array([x, y, w, h]))

    def verify_feature(self, rgb: np.ndarray, box_xywh: np.ndarray) -> np.ndarray:
        """The backbone's features of the box's own pixels (no context), resized to the exemplar's 127
        px: what THOR's verification compares (``thor.verification_vector``)."""
        x, y, w, h = (float(v) for v in box_xywh)
        w, h = max(w, 2.0), max(h, 2.0)
        patch = np.ascontiguousarray(crop_box(rgb, np.array([x, y, w, h])))
        patch = cv2.resize(patch, (EXEMPLAR_SIZE, EXEMPLAR_SIZE), interpolation=cv2.INTER_AREA)
        return self.nets.template_features(patch).ravel()

    def _search_features(self, rgb: np.ndarray, hint: np.ndarray) -> tuple[np.ndarray, float]:
        key = tuple(float(v) for v in hint)
        if self._search is not None and self._search[0] is rgb and self._search[1] == key:
            return self._search[2], self._search[3]
        x, y, w, h = key
        s_z = context_side(w, h)
        scale = EXEMPLAR_SIZE / s_z
        s_x = s_z * INSTANCE_SIZE / EXEMPLAR_SIZE
        crop = subwindow(rgb, (x + w / 2, y + h / 2), int(round(s_x)), INSTANCE_SIZE)
        feats = self.nets.search_features(crop)
        self._search = (rgb, key, feats, scale)
        return feats, scale

    def match(self, handle: Any, rgb: np.ndarray, hint_xywh: np.ndarray) -> tuple[np.ndarray | None, float]:
        t: NanoTemplate = handle
        hint = np.asarray(hint_xywh, float).copy()
        hint[2:] = np.maximum(hint[2:], 4.0)
        x_feats, scale = self._search_features(rgb, hint)
        cls, loc = self.nets.head(t.z, x_feats)
        d = decode(
            cls,
            loc,
            (hint[2] * scale, hint[3] * scale),
            size_lr=self.size_lr,
            window_influence=self.window_influence,
        )
        cx = hint[0] + hint[2] / 2 + d.dx / scale
        cy = hint[1] + hint[3] / 2 + d.dy / scale
        w = d.w / scale * d.lr + (1 - d.lr) * hint[2]
        h = d.h / scale * d.lr + (1 - d.lr) * hint[3]
        H, W = rgb.shape[:2]
        cx, cy = float(np.clip(cx, 0, W)), float(np.clip(cy, 0, H))
        w, h = float(np.clip(w, 10, W)), float(np.clip(h, 10, H))
        return cxcywh_to_xywh(np.array([cx, cy, w, h])), d.score
