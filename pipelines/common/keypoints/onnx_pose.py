"""``onnx-pose``: a user-supplied ONNX pose model (YOLO-pose or RTMPose export) run with onnxruntime.

Nothing is downloaded: pass ``weights=PATH`` (``--keypoint-weights`` on the CLI). Two output layouts are
decoded, chosen from the model's outputs:

- ``yolo``: ultralytics YOLO-pose export, one output ``(1, 5 + 3*17, N)`` (or transposed): box centre/size,
  person score, then 17 COCO keypoints ``(x, y, conf)`` in letterboxed input pixels. Input RGB 0..1,
  letterboxed (centred, pad 114).
- ``simcc``: RTMPose (mmpose export), outputs ``simcc_x (1, 17, Wi*r)`` and ``simcc_y (1, 17, Hi*r)``
  (split ratio ``r`` = 2). A top-down model: the person box is the previous detection grown by 25%, or
  the whole image at first. Input RGB normalised by ImageNet mean/std (0..255 scale).

Keypoints come out as COCO-17 mapped onto BlazePose-33 names (:func:`coco17_to_blazepose`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipelines.common.errors import HandoverStudioError, MissingDependencyError
from pipelines.common.keypoints.base import coco17_to_blazepose
from pipelines.common.types import Frame, Keypoints

RTMPOSE_MEAN = np.array([123.675, 116.28, 103.53], np.float32)
RTMPOSE_STD = np.array([58.395, 57.12, 57.375], np.float32)


def letterbox(
    rgb: np.ndarray, size: tuple[int, int], pad_value: int = 114
) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Resize keeping aspect into ``size = (w, h)``, centred; returns image, scale and ``(pad_x, pad_y)``."""
    tw, th = size
    h, w = rgb.shape[:2]
    s = min(tw / w, th / h)
    nw, nh = round(w * s), round(h * s)
    px, py = (tw - nw) / 2.0, (th - nh) / 2.0
    out = np.full((th, tw, 3), pad_value, np.uint8)
    x0, y0 = int(round(px - 0.1)), int(round(py - 0.1))
    out[y0 : y0 + nh, x0 : x0 + nw] = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    return out, s, (float(x0), float(y0))


def decode_yolo_pose(
    output: np.ndarray, *, scale: float, pad: tuple[float, float], min_score: float = 0.25
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """Decode a YOLO-pose output ``(1, 56, N)`` / ``(1, N, 56)`` / ``(56, N)`` to the best person.

    Returns ``(xy (17, 2) image px, conf (17,), box_xyxy (4,) image px, score)`` or ``None`` when no
    detection reaches ``min_score``. ``scale``/``pad`` undo the letterbox: ``image = (input - pad) / scale``.
    """
    out = np.asarray(output, dtype=np.float32)
    if out.ndim == 3:
        out = out[0]
    if out.ndim != 2 or 56 not in out.shape:
        raise HandoverStudioError(
            f"onnx-pose: YOLO-pose output must have 56 = 5 + 3*17 rows, got {output.shape}"
        )
    if out.shape[0] != 56:
        out = out.T
    scores = out[4]
    best = int(np.argmax(scores))
    score = float(scores[best])
    if score < min_score:
        return None
    cx, cy, bw, bh = out[:4, best]
    px, py = pad
    box = np.array([cx - bw / 2 - px, cy - bh / 2 - py, cx + bw / 2 - px, cy + bh / 2 - py]) / scale
    kp = out[5:, best].reshape(17, 3)
    xy = np.stack([(kp[:, 0] - px) / scale, (kp[:, 1] - py) / scale], axis=1)
    return xy.astype(np.float64), kp[:, 2].astype(np.float64), box.astype(np.float64), score


def decode_simcc(
    simcc_x: np.ndarray, simcc_y: np.ndarray, *, split_ratio: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Decode RTMPose SimCC outputs ``(1, K, Wx)``, ``(1, K, Hy)`` to ``(K, 2)`` input px and ``(K,)`` scores."""
    sx = np.asarray(simcc_x, np.float32).reshape(-1, np.shape(simcc_x)[-1])
    sy = np.asarray(simcc_y, np.float32).reshape(-1, np.shape(simcc_y)[-1])
    ix, iy = sx.argmax(axis=1), sy.argmax(axis=1)
    vx, vy = sx.max(axis=1), sy.max(axis=1)
    xy = np.stack([ix, iy], axis=1).astype(np.float64) / split_ratio
    conf = np.clip(np.minimum(vx, vy), 0.0, 1.0).astype(np.float64)
    return xy, conf


def box_affine(box_xyxy: np.ndarray, input_wh: tuple[int, int], padding: float = 1.25) -> np.ndarray:
    """The 2x3 affine from image px to the model input for a top-down crop of ``box_xyxy`` (aspect kept)."""
    iw, ih = input_wh
    x0, y0, x1, y1 = (float(v) for v in box_xyxy)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    bw, bh = (x1 - x0) * padding, (y1 - y0) * padding
    aspect = iw / ih
    if bw > bh * aspect:
        bh = bw / aspect
    else:
        bw = bh * aspect
    s = iw / bw
    return np.array([[s, 0, iw / 2 - s * cx], [0, s, ih / 2 - s * cy]], np.float64)


class OnnxPose:
    """An ONNX pose model by path (YOLO-pose or RTMPose); keypoints mapped onto BlazePose names."""

    def __init__(
        self, *, weights: str | Path | None = None, min_score: float = 0.25, threads: int = 1
    ) -> None:
        if weights is None or not Path(weights).is_file():
            raise MissingDependencyError(
                f"onnx-pose keypoints need an ONNX pose model file (got {weights!r}): export one elsewhere, e.g. "
                "`yolo export model=yolov8n-pose.pt format=onnx` or an RTMPose mmdeploy ONNX, and pass its path "
                "(--keypoint-weights PATH / weights=PATH); nothing is downloaded here"
            )
        try:
            import onnxruntime as ort  # type: ignore[import-untyped]
        except ImportError as e:
            raise MissingDependencyError(
                "onnx-pose keypoints need onnxruntime: .venv/bin/pip install onnxruntime"
            ) from e
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        try:
            self._session: Any = ort.InferenceSession(str(weights), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise HandoverStudioError(f"onnx-pose: {weights} is not a loadable ONNX model: {e}") from e
        inp = self._session.get_inputs()[0]
        self._input_name = inp.name
        shape = inp.shape
        self.input_wh = (
            int(shape[3]) if isinstance(shape[3], int) else 640,
            int(shape[2]) if isinstance(shape[2], int) else 640,
        )
        outputs = self._session.get_outputs()
        self.layout = "simcc" if len(outputs) >= 2 else "yolo"
        self.min_score = min_score
        self._box: np.ndarray | None = None
        self.last_person_mask: np.ndarray | None = None

    def __call__(self, rgb: np.ndarray, frame: Frame | None = None) -> Keypoints | None:
        if self.layout == "yolo":
            img, s, pad = letterbox(rgb, self.input_wh)
            x = (img.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
            out = self._session.run(None, {self._input_name: x})[0]
            dec = decode_yolo_pose(out, scale=s, pad=pad, min_score=self.min_score)
            if dec is None:
                return None
            xy, conf, _, _ = dec
            return coco17_to_blazepose(xy, conf)
        h, w = rgb.shape[:2]
        box = self._box if self._box is not None else np.array([0, 0, w, h], np.float64)
        a = box_affine(box, self.input_wh)
        crop = cv2.warpAffine(rgb, a, self.input_wh, flags=cv2.INTER_LINEAR)
        x = ((crop.astype(np.float32) - RTMPOSE_MEAN) / RTMPOSE_STD).transpose(2, 0, 1)[None]
        sx, sy = self._session.run(None, {self._input_name: x})[:2]
        xy_in, conf = decode_simcc(sx, sy)
        inv = cv2.invertAffineTransform(a)
        xy = xy_in @ inv[:, :2].T + inv[:, 2]
        if float(np.mean(conf)) < self.min_score:
            self._box = None
            return None
        ok = conf > self.min_score
        self._box = np.concatenate([xy[ok].min(axis=0), xy[ok].max(axis=0)]) if ok.sum() >= 4 else None
        return coco17_to_blazepose(xy, conf)


class UltralyticsPose:
    """An ultralytics YOLO-pose ``.pt`` by path (lazy import); the highest-scoring person."""

    def __init__(self, *, weights: str | Path | None = None, conf: float = 0.25) -> None:
        if weights is None or not Path(weights).is_file():
            raise MissingDependencyError(
                f"ultralytics keypoints need a YOLO-pose weights file (got {weights!r}), e.g. yolov8n-pose.pt "
                "fetched elsewhere; pass --keypoint-weights PATH / weights=PATH; nothing is downloaded here"
            )
        try:
            from ultralytics import YOLO  # type: ignore[import-not-found]
        except ImportError as e:
            raise MissingDependencyError(
                "ultralytics keypoints need ultralytics: .venv/bin/pip install ultralytics (keep numpy<2)"
            ) from e
        self._model: Any = YOLO(str(weights))
        self.conf = conf
        self.last_person_mask: np.ndarray | None = None

    def __call__(self, rgb: np.ndarray, frame: Frame | None = None) -> Keypoints | None:
        res = self._model(np.ascontiguousarray(rgb[:, :, ::-1]), conf=self.conf, verbose=False)
        if not res or res[0].keypoints is None or len(res[0].keypoints) == 0:
            return None
        boxes = res[0].boxes
        best = int(np.argmax(boxes.conf.cpu().numpy())) if boxes is not None and len(boxes) else 0
        xy = res[0].keypoints.xy.cpu().numpy()[best]
        c = res[0].keypoints.conf
        conf = c.cpu().numpy()[best] if c is not None else np.ones(17)
        return coco17_to_blazepose(xy, conf)
