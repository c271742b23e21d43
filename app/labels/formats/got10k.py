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

import numpy as np

from app.atomic import Outputs
from app.labels.boxes import FrameLabel, LabelError, format_number, keys_from_labels, quantize_box
from app.labels.formats import ImageBounds, RecordingInfo, TrackLabels, as_int, as_number, box_of, read_text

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
    with Outputs() as outs:  # the three files appear together or not at all
        for p, lines in zip(paths, (gt, absent, cover), strict=True):
            outs.write_text(p, "\n".join(lines) + "\n")
        outs.commit()
    return paths


def _read_column(path: Path, n: int, name: str, valid: range) -> list[int] | None:
    if not path.is_file():
        return None
    vals = []
    for i, line in enumerate(read_text(path, f"GOT-10k {name}").split("\n")):
        if not line.strip():
            continue
        v = as_int(line, f"{path}:{i + 1}", name)
        if v not in valid:
            raise LabelError(f"{path}:{i + 1}: {name} {v} is not {valid.start}..{valid.stop - 1}")
        vals.append(v)
    if len(vals) != n:
        raise LabelError(f"{path} has {len(vals)} lines but {GROUNDTRUTH} has {n}")
    return vals


def _gt_line(line: str, where: str) -> tuple[float, float, float, float] | None:
    """One ``groundtruth.txt`` line: a box, or ``None`` for an absent frame (``0,0,0,0``, a zero size,
    or ``nan,nan,nan,nan``, as trackers' result files write it)."""
    parts = [p for p in line.replace("\t", ",").replace(" ", ",").split(",") if p]
    if len(parts) != 4:
        raise LabelError(f"{where}: expected x,y,w,h, got {len(parts)} values")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise LabelError(f"{where}: not numbers: {line.strip()!r}") from None
    if all(math.isnan(v) for v in vals):
        return None
    x, y, w, h = (as_number(v, where, name) for v, name in zip(vals, ("x", "y", "w", "h"), strict=True))
    if w < 0 or h < 0:
        raise LabelError(f"{where}: negative size w={w:g}, h={h:g}")
    if w == 0 or h == 0:
        return None
    return (x, y, w, h)


def read_box_rows(path: Path, what: str = "box file", *, extra_columns: bool = False) -> np.ndarray:
    """``(N, 4)`` float rows of a GOT-10k-style ``x,y,w,h`` file (comma, space or tab separated), as the
    evaluation reads ground truth and tracker results (``extra_columns``: columns past the fourth are
    ignored): NaN is kept (a lost or absent frame); a line of
    another width, text, infinity or a file that is not UTF-8 is refused, naming the line."""
    rows = []
    for i, line in enumerate(read_text(path, what).split("\n")):
        if not line.strip():
            continue
        where = f"{path}:{i + 1}"
        parts = [p for p in line.replace("\t", ",").replace(" ", ",").split(",") if p]
        if len(parts) < 4 or (len(parts) > 4 and not extra_columns):
            raise LabelError(f"{where}: expected x,y,w,h, got {len(parts)} values")
        try:
            vals = [float(p) for p in parts[:4]]
        except ValueError:
            raise LabelError(f"{where}: not numbers: {line.strip()!r}") from None
        if any(math.isinf(v) or (not math.isnan(v) and abs(v) >= 1e9) for v in vals):
            raise LabelError(f"{where}: {line.strip()!r} holds an infinite or huge value")
        rows.append(vals)
    return np.asarray(rows, dtype=np.float64).reshape(-1, 4)


def read_flags(path: Path, n: int, name: str = "absence") -> np.ndarray:
    """``(n,)`` bool of a 0/1-per-line file (``absence.label``) that must have ``n`` lines."""
    vals = _read_column(path, n, name, range(2))
    return np.zeros(n, bool) if vals is None else np.asarray(vals, dtype=bool)


def import_got10k(path: Path, info: RecordingInfo) -> list[TrackLabels]:
    """Read a GOT-10k sequence folder (or its ``groundtruth.txt``); absence/cover files are optional."""
    gt_path = path / GROUNDTRUTH if path.is_dir() else path
    if not gt_path.is_file():
        raise LabelError(f"{path}: no {GROUNDTRUTH} found")
    folder = gt_path.parent
    bounds = ImageBounds(gt_path, info)
    boxes: list[tuple[float, ...] | None] = []
    lines = read_text(gt_path, f"GOT-10k {GROUNDTRUTH}").split("\n")
    n_lines = sum(1 for ln in lines if ln.strip())
    if n_lines > info.n_frames:
        raise LabelError(
            f"{gt_path} has {n_lines} lines but the recording {info.name} has {info.n_frames} frames"
        )
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        box = _gt_line(line, f"{gt_path}:{i + 1}")
        if box is not None:
            box = box_of(box, f"{gt_path}:{i + 1}")
            bounds.check(box, f"{gt_path}:{i + 1}")
        boxes.append(box)
    n = len(boxes)
    absence = _read_column(folder / ABSENCE, n, "absence", range(2)) if gt_path.name == GROUNDTRUTH else None
    cover = _read_column(folder / COVER, n, "cover", range(9)) if gt_path.name == GROUNDTRUTH else None
    labels: list[FrameLabel | None] = []
    for f, fbox in enumerate(boxes):
        is_absent = fbox is None or (absence is not None and absence[f] == 1)
        c = cover[f] if cover is not None else (0 if is_absent else 8)
        if is_absent:
            labels.append(FrameLabel(f, None, True, c, False, False))
        else:
            assert fbox is not None
            labels.append(FrameLabel(f, quantize_box(fbox), False, c, False, False))
    if not any(lab is not None and not lab.absent for lab in labels):
        raise LabelError(f"{gt_path}: no boxes in it ({n} lines, every frame absent or empty)")
    bounds.report()
    labels += [None] * (info.n_frames - n)
    # frames past the end of the file stay unlabelled only if the file ended with a box: hold it
    return [TrackLabels(1, "object", keys_from_labels(labels))]
