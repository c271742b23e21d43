"""GOT-10k sequences: the files of a sequence folder as the official toolkit (``got10k`` 0.1.3) loads them.

- ``groundtruth.txt``: ``x,y,w,h`` a line per frame (pixels, top-left origin);
- ``absence.label``: 0/1 a line (1 = the object is not in the picture);
- ``cover.label``: visible eighths 0..8 a line (0 = fully covered or absent: frames the official
  evaluation skips);
- ``cut_by_image.label``: 0/1 a line (1 = the box crosses the image's edge);
- ``meta_info.ini``: ``[METAINFO]`` and the toolkit's keys, ``object_class`` (the track's label; the
  default name ``object`` is ``unknown``; the importer reads it back as the label), ``motion_class``,
  ``major_class``, ``root_class``, ``motion_adverb`` (from the recording's scenario metadata where it
  names them, else ``unknown``), ``resolution`` (``(width, height)``: the bound the
  official IoU clips to) and ``anno_fps`` (the recording's frame rate, ``30Hz``);
- with ``images`` (the CLI passes the recording's frames), the frames as ``00000001.jpg``...: a
  sequence ``got10k.datasets.GOT10k`` lists (it wants one JPEG per line of ``groundtruth.txt``).

When the folder sits in a ``train``, ``val`` or ``test`` folder, that folder's ``list.txt`` is rewritten
to name every sequence in it: ``handover-studio labels export A.mcap --format got10k --out ROOT/val/A``
for each recording makes ``ROOT`` a GOT-10k root that ``GOT10k(ROOT, subset="val")`` and
``ExperimentGOT10k(ROOT, subset="val")`` load unmodified.

One object per sequence: the first track (or the one asked for). Absent frames, and frames before the
first label, are written as ``0,0,0,0`` with absence 1 and cover 0 (GOT-10k's convention), so an
unlabelled head comes back absent. Keyframe flags are not in the format: the importer recovers the
fewest keys that reproduce every line exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from app import atomic
from app.atomic import Outputs
from app.labels.boxes import FrameLabel, LabelError, format_number, keys_from_labels, quantize_box
from app.labels.formats import (
    FrameJpeg,
    ImageBounds,
    RecordingInfo,
    TrackLabels,
    as_int,
    as_number,
    box_of,
    label_of,
    outside_image,
    read_text,
)

GROUNDTRUTH = "groundtruth.txt"
ABSENCE = "absence.label"
COVER = "cover.label"
CUT_BY_IMAGE = "cut_by_image.label"
META_INFO = "meta_info.ini"
LIST = "list.txt"
SUBSETS = ("train", "val", "test")
UNKNOWN = "unknown"
# meta_info.ini keys the official toolkit and GOT-10k's own files carry (in GOT-10k's order)
META_KEYS = (
    "object_class",
    "motion_class",
    "major_class",
    "root_class",
    "motion_adverb",
    "resolution",
    "anno_fps",
)


def image_name(frame: int) -> str:
    """GOT-10k's name of frame ``frame`` (0-based): ``00000001.jpg`` for frame 0."""
    return f"{frame + 1:08d}.jpg"


def _meta_value(value: object) -> str:
    """One line of text without the toolkit's separator ``": "`` (it splits each line on it)."""
    text = " ".join(str(value).split()).replace(": ", " - ")
    return text or UNKNOWN


def meta_info(track: TrackLabels, info: RecordingInfo) -> dict[str, str]:
    """The ``meta_info.ini`` values: what the recording knows, ``unknown`` elsewhere."""
    attrs = info.attributes
    label = track.label if track.label != "object" else ""  # the default name says nothing: unknown
    fps = info.fps()
    meta = {
        "object_class": label,
        "motion_class": attrs.get("motion_class", ""),
        "major_class": attrs.get("major_class", ""),
        "root_class": attrs.get("root_class", ""),
        "motion_adverb": attrs.get("motion_adverb", ""),
        "resolution": f"({info.width}, {info.height})" if info.width > 0 and info.height > 0 else "",
        "anno_fps": f"{format_number(round(fps, 3))}Hz" if fps else "",
    }
    return {k: _meta_value(v) for k, v in meta.items()}


def export_got10k(
    tracks: Sequence[TrackLabels],
    info: RecordingInfo,
    out: Path,
    *,
    track_id: int | None = None,
    images: FrameJpeg | None = None,
) -> list[Path]:
    """Write a GOT-10k sequence into folder ``out`` (created); see the module docstring."""
    if not tracks:
        raise LabelError(f"{info.name}: no labelled track to export")
    track = tracks[0]
    if track_id is not None:
        found = [t for t in tracks if t.track_id == track_id]
        if not found:
            raise LabelError(f"{info.name}: no track {track_id}; tracks: {[t.track_id for t in tracks]}")
        track = found[0]
    out.mkdir(parents=True, exist_ok=True)
    gt, absent, cover, cut = [], [], [], []
    for lab in track.frames(info.n_frames):
        if lab is None or lab.absent or lab.box_xywh is None:
            gt.append("0,0,0,0")
            absent.append("1")
            cover.append("0")
            cut.append("0")
        else:
            gt.append(",".join(format_number(v) for v in lab.box_xywh))
            absent.append("0")
            cover.append(str(lab.cover))
            cut.append("1" if outside_image(lab.box_xywh, info) else "0")
    meta = meta_info(track, info)
    files = {
        GROUNDTRUTH: gt,
        ABSENCE: absent,
        COVER: cover,
        CUT_BY_IMAGE: cut,
        META_INFO: ["[METAINFO]"] + [f"{k}: {meta[k]}" for k in META_KEYS],
    }
    paths = [out / name for name in files]
    with Outputs() as outs:  # the files appear together or not at all
        for p, lines in zip(paths, files.values(), strict=True):
            outs.write_text(p, "\n".join(lines) + "\n")
        if images is not None:
            for f in range(info.n_frames):
                p = out / image_name(f)
                outs.path(p).write_bytes(images(f))
                paths.append(p)
        outs.commit()
    if out.parent.name in SUBSETS:
        paths.append(update_list(out.parent))
    return paths


def update_list(subset_dir: Path) -> Path:
    """Rewrite ``subset_dir/list.txt`` to name every sequence folder there (sorted)."""
    names = sorted(d.name for d in subset_dir.iterdir() if d.is_dir() and (d / GROUNDTRUTH).is_file())
    path = subset_dir / LIST
    atomic.write_text(path, "\n".join(names) + "\n")
    return path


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


def read_cover(path: Path, n: int) -> np.ndarray | None:
    """``(n,)`` int visible eighths of a ``cover.label`` with ``n`` lines; ``None`` when there is none."""
    vals = _read_column(path, n, "cover", range(9))
    return None if vals is None else np.asarray(vals, dtype=np.int64)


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
    label = read_meta(folder / META_INFO).get("object_class", UNKNOWN) if gt_path.name == GROUNDTRUTH else ""
    return [TrackLabels(1, label if label and label != UNKNOWN else "object", keys_from_labels(labels))]


def read_meta(path: Path) -> dict[str, str]:
    """``meta_info.ini``'s ``key: value`` lines (``{}`` when there is no such file); the label name it
    gives is checked like every label name."""
    if not path.is_file():
        return {}
    out: dict[str, str] = {}
    for i, line in enumerate(read_text(path, "GOT-10k meta_info.ini").split("\n")):
        key, sep, value = line.partition(": ")
        if sep:
            out[key.strip()] = value.strip()
            if key.strip() == "object_class" and value.strip() != UNKNOWN:
                label_of(value, f"{path}:{i + 1}")
    return out
