"""GOT-10k sequence labels: ``groundtruth.txt`` (``x,y,w,h`` a line per frame), ``absence.label``
(0/1 a line) and ``cover.label`` (visible eighths 0..8 a line), the files the got10k toolkit loads.

One object per sequence: the first track (or the one asked for). Absent frames, and frames before
the first label, are written as ``0,0,0,0`` with absence 1 and cover 0, so an unlabelled head comes
back absent. Keyframe flags are not in the format: the importer recovers the fewest keys that
reproduce every line exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from app.labels.boxes import FrameLabel, LabelError, format_number, keys_from_labels, quantize_box
from app.labels.formats import RecordingInfo, TrackLabels

GROUNDTRUTH = "groundtruth.txt"
ABSENCE = "absence.label"
COVER = "cover.label"


def export_got10k(
    tracks: Sequence[TrackLabels], info: RecordingInfo, out: Path, *, track_id: int | None = None
) -> list[Path]:
    """Write the three GOT-10k files into folder ``out`` (created)."""
    if not tracks:
        raise LabelError(f"{info.name}: no labelled track to export")
    track = tracks[0]
    if track_id is not None:
        found = [t for t in tracks if t.track_id == track_id]
        if not found:
            raise LabelError(f"{info.name}: no track {track_id}; tracks: {[t.track_id for t in tracks]}")
        track = found[0]
    out.mkdir(parents=True, exist_ok=True)
    gt, absent, cover = [], [], []
    for lab in track.frames(info.n_frames):
        if lab is None or lab.absent or lab.box_xywh is None:
            gt.append("0,0,0,0")
            absent.append("1")
            cover.append(str(lab.cover if lab is not None else 0))
        else:
            gt.append(",".join(format_number(v) for v in lab.box_xywh))
            absent.append("0")
            cover.append(str(lab.cover))
    paths = [out / GROUNDTRUTH, out / ABSENCE, out / COVER]
    for p, lines in zip(paths, (gt, absent, cover), strict=True):
        p.write_text("\n".join(lines) + "\n")
    return paths


def _read_column(path: Path, n: int) -> list[int] | None:
    if not path.is_file():
        return None
    vals = []
    for i, line in enumerate(path.read_text().split("\n")):
        if not line.strip():
            continue
        try:
            vals.append(int(float(line.strip())))
        except ValueError:
            raise LabelError(f"{path}:{i + 1}: expected an integer, got {line.strip()!r}") from None
    if len(vals) != n:
        raise LabelError(f"{path} has {len(vals)} lines but groundtruth.txt has {n}")
    return vals


def import_got10k(path: Path, info: RecordingInfo) -> list[TrackLabels]:
    """Read a GOT-10k sequence folder (or its ``groundtruth.txt``); absence/cover files are optional."""
    gt_path = path / GROUNDTRUTH if path.is_dir() else path
    if not gt_path.is_file():
        raise LabelError(f"{path}: no {GROUNDTRUTH} found")
    folder = gt_path.parent
    boxes: list[tuple[float, ...] | None] = []
    for i, line in enumerate(gt_path.read_text().split("\n")):
        if not line.strip():
            continue
        parts = line.replace("\t", ",").replace(" ", ",").split(",")
        parts = [p for p in parts if p]
        try:
            vals = tuple(float(p) for p in parts)
        except ValueError:
            raise LabelError(f"{gt_path}:{i + 1}: not numbers: {line.strip()!r}") from None
        if len(vals) != 4:
            raise LabelError(f"{gt_path}:{i + 1}: expected x,y,w,h, got {len(vals)} values")
        ok = all(math.isfinite(v) for v in vals) and vals[2] > 0 and vals[3] > 0
        boxes.append(vals if ok else None)
    n = len(boxes)
    if n > info.n_frames:
        raise LabelError(f"{gt_path} has {n} lines but the recording {info.name} has {info.n_frames} frames")
    absence = _read_column(folder / ABSENCE, n) if gt_path.name == GROUNDTRUTH else None
    cover = _read_column(folder / COVER, n) if gt_path.name == GROUNDTRUTH else None
    labels: list[FrameLabel | None] = []
    for f, box in enumerate(boxes):
        is_absent = box is None or (absence is not None and absence[f] == 1)
        c = cover[f] if cover is not None else (0 if is_absent else 8)
        if not 0 <= c <= 8:
            raise LabelError(f"{folder / COVER}:{f + 1}: cover {c} is not 0..8")
        if is_absent:
            labels.append(FrameLabel(f, None, True, c, False, False))
        else:
            assert box is not None
            labels.append(FrameLabel(f, quantize_box(box), False, c, False, False))
    labels += [None] * (info.n_frames - n)
    # frames past the end of the file stay unlabelled only if the file ended with a box: hold it
    return [TrackLabels(1, "object", keys_from_labels(labels))]
