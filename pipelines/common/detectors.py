"""Object detectors by name (``DETECTORS``), and where model weights are found.

``yolox``: YOLOX (Nano by default, ``yolox_nano.onnx``; any YOLOX ONNX of the same family by path)
through onnxruntime, or ``cv2.dnn`` when onnxruntime is missing. FACTS.md: input ``1x3xSxS`` float32
BGR 0..255, letterboxed at the top-left with pad 114, no normalisation; output ``1xNx85`` with
``centre = (raw + grid) * stride``, ``size = exp(raw) * stride``, ``score = obj * cls``.
Weights come from ``--models-dir`` or ``$HANDOVER_STUDIO_MODELS``; nothing is downloaded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from pipelines.common.boxes import cxcywh_to_xyxy, iou_xyxy
from pipelines.common.errors import HandoverStudioError, MissingDependencyError
from pipelines.common.registry import Registry

ENV_MODELS_DIR = "HANDOVER_STUDIO_MODELS"  # same spelling as app.constants.ENV_MODELS_DIR

COCO_CLASSES: tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat", "traffic light",
    "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog", "horse", "sheep", "cow",
    "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella", "handbag", "tie", "suitcase", "frisbee",
    "skis", "snowboard", "sports ball", "kite", "baseball bat", "baseball glove", "skateboard", "surfboard",
    "tennis racket", "bottle", "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple",
    "sandwich", "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch",
    "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard",
    "cell phone", "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase",
    "scissors", "teddy bear", "hair drier", "toothbrush",
)  # fmt: skip

# Things a person hands over (COCO names); furniture, vehicles and people are never the object.
HANDOVER_CLASSES: frozenset[str] = frozenset(
    {
        "bottle", "cup", "wine glass", "bowl", "book", "cell phone", "remote", "sports ball", "banana",
        "apple", "orange", "scissors", "teddy bear", "mouse", "knife", "fork", "spoon", "vase",
        "toothbrush", "frisbee", "handbag", "donut", "sandwich", "carrot", "keyboard", "clock",
    }
)  # fmt: skip


SHARED_MODELS = Path(__file__).resolve().parents[2].parent / "shared" / "models"
"""The project's convention: ``../shared/models`` beside the repository (the weights are third-party)."""


def models_dir_from(models_dir: str | Path | None = None) -> Path | None:
    """``models_dir`` if given, else ``$HANDOVER_STUDIO_MODELS``, else :data:`SHARED_MODELS` when it is
    there, else None."""
    if models_dir is not None:
        return Path(models_dir)
    env = os.environ.get(ENV_MODELS_DIR)
    if env:
        return Path(env)
    return SHARED_MODELS if SHARED_MODELS.is_dir() else None


def find_model(filename: str, models_dir: str | Path | None = None, *, what: str = "model") -> Path:
    """The path of a weights file: ``filename`` itself if it exists, else inside the models folder.

    Raises MissingDependencyError saying how to supply it (``--models-dir`` / ``$HANDOVER_STUDIO_MODELS``).
    """
    p = Path(filename)
    if p.is_file():
        return p
    d = models_dir_from(models_dir)
    if d is not None and (d / p.name).is_file():
        return d / p.name
    where = f"not found in {d}" if d is not None else "not found (no models folder given)"
    raise MissingDependencyError(
        f"{what} weights {p.name!r} {where}; pass --models-dir DIR or set {ENV_MODELS_DIR} "
        f"to a folder holding {p.name}"
    )


@dataclass(frozen=True)
class Detection:
    """One detection: ``box_xywh`` pixels of the input image, ``score`` 0..1, COCO ``label``."""

    box_xywh: np.ndarray
    score: float
    class_id: int
    label: str


class Detector(Protocol):
    def __call__(self, rgb: np.ndarray) -> list[Detection]: ...


DETECTORS: Registry[Detector] = Registry("detector")


def _nms(boxes_xyxy: np.ndarray, scores: np.ndarray, thr: float) -> list[int]:
    order = np.argsort(-scores)
    keep: list[int] = []
    while len(order):
        i = int(order[0])
        keep.append(i)
        rest = order[1:]
        order = rest[iou_xyxy(boxes_xyxy[i], boxes_xyxy[rest]) <= thr]
    return keep


def yolox_decode(
    raw: np.ndarray, input_size: int, ratio: float, *, score_threshold: float, nms_threshold: float = 0.45
) -> list[Detection]:
    """Decode a YOLOX output ``(N, 5 + C)`` (one image) into detections in original-image pixels."""
    grids, strides = [], []
    for stride in (8, 16, 32):
        g = input_size // stride
        yv, xv = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
        grids.append(np.stack([xv, yv], axis=-1).reshape(-1, 2))
        strides.append(np.full((g * g, 1), stride))
    grid = np.concatenate(grids).astype(np.float32)
    stride_arr = np.concatenate(strides).astype(np.float32)
    if raw.shape[0] != grid.shape[0]:
        raise HandoverStudioError(
            f"YOLOX output has {raw.shape[0]} rows, expected {grid.shape[0]} for input size {input_size}"
        )
    xy = (raw[:, :2] + grid) * stride_arr
    wh = np.exp(raw[:, 2:4]) * stride_arr
    cls = raw[:, 5:]
    cid = np.argmax(cls, axis=1)
    score = raw[:, 4] * cls[np.arange(len(cls)), cid]
    ok = score >= score_threshold
    if not ok.any():
        return []
    xy, wh, cid, score = xy[ok] / ratio, wh[ok] / ratio, cid[ok], score[ok]
    xyxy = cxcywh_to_xyxy(np.concatenate([xy, wh], axis=1))
    out = []
    for c in np.unique(cid):
        idx = np.flatnonzero(cid == c)
        for j in _nms(xyxy[idx], score[idx], nms_threshold):
            i = idx[j]
            label = COCO_CLASSES[c] if c < len(COCO_CLASSES) else str(int(c))
            out.append(
                Detection(
                    np.array([*(xy[i] - wh[i] / 2), *wh[i]], np.float64), float(score[i]), int(c), label
                )
            )
    return sorted(out, key=lambda d: -d.score)


class YoloxDetector:
    """YOLOX ONNX detector. ``model`` is a file name in the models folder or a path."""

    def __init__(
        self,
        model: str | Path = "yolox_nano.onnx",
        *,
        models_dir: str | Path | None = None,
        score_threshold: float = 0.2,
        nms_threshold: float = 0.45,
        engine: str = "auto",
    ) -> None:
        self.path = find_model(str(model), models_dir, what="YOLOX detector")
        self.score_threshold = score_threshold
        self.nms_threshold = nms_threshold
        self._session = None
        self._net = None
        self.input_size = 416
        if engine in ("auto", "onnxruntime"):
            try:
                import onnxruntime as ort

                opts = ort.SessionOptions()
                opts.intra_op_num_threads = 1
                self._session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
                shape = self._session.get_inputs()[0].shape
                if isinstance(shape[-1], int):
                    self.input_size = int(shape[-1])
            except ImportError:
                if engine == "onnxruntime":
                    raise MissingDependencyError(
                        "onnxruntime is not installed: pip install onnxruntime"
                    ) from None
        if self._session is None:
            self._net = cv2.dnn.readNetFromONNX(str(self.path))

    def __call__(self, rgb: np.ndarray) -> list[Detection]:
        s = self.input_size
        h, w = rgb.shape[:2]
        r = min(s / h, s / w)
        img = np.full((s, s, 3), 114, np.uint8)
        img[: int(h * r), : int(w * r)] = cv2.resize(
            rgb[..., ::-1], (int(w * r), int(h * r)), interpolation=cv2.INTER_LINEAR
        )
        blob = img.transpose(2, 0, 1)[None].astype(np.float32)
        if self._session is not None:
            name = self._session.get_inputs()[0].name
            raw = self._session.run(None, {name: blob})[0]
        else:
            assert self._net is not None
            self._net.setInput(blob)
            raw = self._net.forward()
        return yolox_decode(
            np.asarray(raw)[0], s, r, score_threshold=self.score_threshold, nms_threshold=self.nms_threshold
        )


@DETECTORS.register("yolox", help="YOLOX-Nano ONNX (COCO-80), or any YOLOX ONNX by path")
def _make_yolox(**kwargs: object) -> Detector:
    return YoloxDetector(**kwargs)  # type: ignore[arg-type]
