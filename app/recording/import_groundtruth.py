"""Ground-truth boxes that come with an image sequence, read and written as the project finds them.

Read: an OTB ``groundtruth_rect.txt`` (``x,y,w,h`` a line, OTB's 1-based pixels, separated by commas, tabs or
spaces) or a GOT-10k ``groundtruth.txt`` (0-based ``x,y,w,h``) with the optional ``absence.label`` and
``cover.label``; a one-line ``groundtruth.txt`` (the test split's first box) labels frame 0 only.

Written: as GOT-10k files in ``NAME.gt/`` beside ``NAME.mcap`` (``groundtruth.txt`` 0-based ``x,y,w,h``,
``absence.label``, ``cover.label``; :func:`groundtruth_texts`) and as the ``gt_box`` topic inside the
recording (:func:`gt_box_payload`), so ``track NAME.mcap --init-box gt``, ``eval`` and the dashboard use it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.recording.errors import RecordingError

OTB_GROUNDTRUTH = "groundtruth_rect.txt"
GOT10K_GROUNDTRUTH = "groundtruth.txt"
GOT10K_ABSENCE = "absence.label"
GOT10K_COVER = "cover.label"
GOT10K_FILES = (GOT10K_GROUNDTRUTH, GOT10K_ABSENCE, GOT10K_COVER)  # what NAME.gt/ holds


@dataclass(frozen=True)
class GroundTruthBoxes:
    """Boxes of one sequence in 0-based pixels (``x,y,w,h``); ``absent`` frames hold ``0,0,0,0``."""

    boxes: np.ndarray  # (N, 4) float
    absent: np.ndarray  # (N,) bool
    cover: np.ndarray  # (N,) int 0..8 (visible eighths)
    labelled: int  # frames 0..labelled-1 are labelled (N for a full file, 1 for a first-box-only file)
    source: str  # e.g. "groundtruth_rect.txt (OTB, 1-based)"


def _text_lines(path: Path) -> list[str]:
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as e:
        raise RecordingError(path, f"cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise RecordingError(path, f"not UTF-8 text (byte {e.start})") from None
    return text.splitlines()


def _label_column(path: Path, n: int, lo: int, hi: int) -> np.ndarray | None:
    if not path.is_file():
        return None
    vals = []
    for i, line in enumerate(_text_lines(path)):
        s = line.strip()
        if not s:
            continue
        try:
            v = float(s)
        except ValueError:
            raise RecordingError(path, f"line {i + 1}: expected an integer, got {s[:40]!r}") from None
        if not (math.isfinite(v) and v == int(v) and lo <= v <= hi):
            raise RecordingError(path, f"line {i + 1}: expected an integer {lo}..{hi}, got {s[:40]!r}")
        vals.append(int(v))
    if len(vals) != n:
        raise RecordingError(path, f"has {len(vals)} lines but the ground truth has {n} boxes")
    return np.asarray(vals, np.int64)


def read_groundtruth(path: Path, layout: str, n_frames: int) -> GroundTruthBoxes:
    """Boxes of an OTB ``groundtruth_rect.txt`` (1-based: x and y lose 1) or a GOT-10k ``groundtruth.txt``
    (0-based, with ``absence.label`` / ``cover.label`` beside it when present), one per frame."""
    rows: list[tuple[float, float, float, float] | None] = []
    for i, line in enumerate(_text_lines(path)):
        s = line.strip()
        if not s:
            continue
        parts = [p for p in re.split(r"[,\s]+", s) if p]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise RecordingError(path, f"line {i + 1}: not numbers: {s[:60]!r}") from None
        if len(vals) != 4:
            raise RecordingError(path, f"line {i + 1}: expected x,y,w,h, got {len(vals)} values")
        ok = all(math.isfinite(v) for v in vals) and vals[2] > 0 and vals[3] > 0
        rows.append((vals[0], vals[1], vals[2], vals[3]) if ok else None)
    n = len(rows)
    if n == 0:
        raise RecordingError(path, "holds no boxes")
    first_only = layout == "got10k" and n == 1 and n_frames > 1
    if n != n_frames and not first_only:
        raise RecordingError(
            path, f"has {n} boxes but the sequence has {n_frames} images; expected one per image"
        )
    shift = 1.0 if layout == "otb" else 0.0
    absence = cover = None
    if layout == "got10k":
        absence = _label_column(path.parent / GOT10K_ABSENCE, n, 0, 1)
        cover = _label_column(path.parent / GOT10K_COVER, n, 0, 8)
    boxes = np.zeros((n_frames, 4))
    absent = np.ones(n_frames, bool)
    cov = np.zeros(n_frames, np.int64)
    for f, row in enumerate(rows):
        is_absent = row is None or (absence is not None and absence[f] == 1)
        if not is_absent:
            assert row is not None
            boxes[f] = (row[0] - shift, row[1] - shift, row[2], row[3])
            absent[f] = False
        cov[f] = cover[f] if cover is not None else (0 if is_absent else 8)
    what = "OTB, 1-based, x and y less 1" if layout == "otb" else "GOT-10k, 0-based"
    if first_only:
        what += ", first frame only"
    return GroundTruthBoxes(boxes, absent, cov, n, f"{path.name} ({what})")


def gt_box_payload(box: np.ndarray, absent: bool, cover: int) -> dict[str, Any]:
    """The ``SCHEMA_GT_BOX`` payload of one imported ground-truth box."""
    if absent:
        return {"box_xywh": [0, 0, 0, 0], "absent": True, "cover": int(cover)}
    return {"box_xywh": [round(float(v), 4) for v in box], "absent": False, "cover": int(cover)}


def check_boxes(gt: GroundTruthBoxes, width: int, height: int, warnings: list[str], where: str) -> None:
    """Boxes entirely outside the image become absent; those partly outside are kept. Both are counted."""
    outside, partly = [], []
    for f in range(gt.labelled):
        if gt.absent[f]:
            continue
        x, y, w, h = gt.boxes[f]
        if x >= width or y >= height or x + w <= 0 or y + h <= 0:
            outside.append(f)
            gt.absent[f] = True
            gt.boxes[f] = 0.0
            gt.cover[f] = 0
        elif x < 0 or y < 0 or x + w > width or y + h > height:
            partly.append(f)
    if outside:
        warnings.append(
            f"{where}: {len(outside)} boxes lie wholly outside the {width}x{height} image (first at frame "
            f"{outside[0]}); imported as absent"
        )
    if partly:
        warnings.append(
            f"{where}: {len(partly)} boxes reach past the {width}x{height} image's edge (first at frame "
            f"{partly[0]}); kept as given"
        )


def groundtruth_texts(gt: GroundTruthBoxes) -> tuple[str, str, str]:
    """The text of the three files of :data:`GOT10K_FILES`: boxes, absence and cover, a line a frame."""

    def num(v: float) -> str:
        return f"{v:.4f}".rstrip("0").rstrip(".")

    boxes, absence, cover = [], [], []
    for f in range(len(gt.boxes)):
        if gt.absent[f]:
            boxes.append("0,0,0,0")
        else:
            boxes.append(",".join(num(v) for v in gt.boxes[f]))
        absence.append("1" if gt.absent[f] else "0")
        cover.append(str(int(gt.cover[f])))
    return tuple("".join(s + "\n" for s in col) for col in (boxes, absence, cover))  # type: ignore[return-value]
