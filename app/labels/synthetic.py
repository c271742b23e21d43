"""A synthetic labelling scene with a known box: for the propagation benchmark and the tests.

A textured object moves over a textured background along a smooth curve, growing and shrinking a
little, so trackers have something honest to follow and the truth is exact.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.constants import META_SCENARIO, TOPIC_COLOR
from pipelines.common.boxes import cxcywh_to_xywh


def scene_truth(n_frames: int, width: int, height: int) -> np.ndarray:
    """``(n, 4)`` true ``box_xywh`` per frame: a Lissajous path, size breathing by +-15 %."""
    t = np.arange(n_frames) / max(n_frames - 1, 1)
    base_w, base_h = width * 0.14, height * 0.16
    s = 1.0 + 0.15 * np.sin(2 * np.pi * t)
    w, h = base_w * s, base_h * s
    cx = width * (0.5 + 0.3 * np.sin(2 * np.pi * t * 1.3))
    cy = height * (0.5 + 0.25 * np.sin(2 * np.pi * t * 0.9 + 0.6))
    return cxcywh_to_xywh(np.stack([cx, cy, w, h], axis=1)).round(2)


def scene_frames(n_frames: int = 300, width: int = 640, height: int = 480, seed: int = 0):  # noqa: ANN201
    """Yield ``(rgb uint8 HxWx3, box_xywh)`` per frame."""
    import cv2

    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur((rng.random((height, width, 3)) * 255).astype(np.uint8), (0, 0), 3)
    bg = (noise * 0.5 + 40).astype(np.uint8)
    tex = np.asarray(
        cv2.GaussianBlur((rng.random((64, 64, 3)) * 255).astype(np.uint8), (0, 0), 1.2), np.uint8
    )
    tex[:, :, 0] = np.clip(tex[:, :, 0].astype(int) + 90, 0, 255).astype(np.uint8)
    for box in scene_truth(n_frames, width, height):
        x, y, w, h = box
        img = bg.copy()
        obj = cv2.resize(tex, (int(round(w)), int(round(h))), interpolation=cv2.INTER_LINEAR)
        x0, y0 = int(round(x)), int(round(y))
        img[y0 : y0 + obj.shape[0], x0 : x0 + obj.shape[1]] = obj[: height - y0, : width - x0]
        yield img, box


def write_scene(
    path: str | Path, n_frames: int = 300, width: int = 640, height: int = 480, fps: float = 30.0
) -> np.ndarray:
    """Write the scene as a recording (JPEG colour stream + scenario metadata); return the truth boxes."""
    from app.recording.writer import RecordingWriter

    truth = []
    with RecordingWriter(path) as w:
        for i, (img, box) in enumerate(scene_frames(n_frames, width, height)):
            w.write_compressed_image(TOPIC_COLOR, int(round(i * 1e9 / fps)), img, quality=90)
            truth.append(box)
        w.add_metadata(
            META_SCENARIO, {"scenario": "synthetic", "object": "box", "pose": "", "height": "", "depth": ""}
        )
    return np.asarray(truth)
