"""MOT Challenge ground truth: ``gt.txt`` with ``frame,id,x,y,w,h,conf,class,visibility`` per line.

Frames are 1-based; one line per track per frame where the object is present (interpolated frames
included). ``conf`` is 1 (the frame counts), ``class`` is the track's index in the sorted label
names plus one (``labels.txt`` beside ``gt.txt`` lists them), ``visibility`` is ``cover / 8``. A frame
missing inside a track is absent. Keyframe and machine-made flags are not carried; the importer
recovers the fewest keys that reproduce each track.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from app.atomic import Outputs
from app.labels.boxes import FrameLabel, LabelError, format_number, keys_from_labels
from app.labels.formats import (
    ImageBounds,
    RecordingInfo,
    TrackLabels,
    as_int,
    as_number,
    box_of,
    check_frame,
    label_of,
    read_text,
    track_id_of,
)

GT = "gt.txt"
LABELS = "labels.txt"


def export_mot(tracks: Sequence[TrackLabels], info: RecordingInfo, out: Path) -> list[Path]:
    """Write ``out/gt.txt`` and ``out/labels.txt`` (``out`` is a folder, or a path ending in ``.txt``)."""
    gt_path = out if out.suffix == ".txt" else out / GT
    gt_path.parent.mkdir(parents=True, exist_ok=True)
    names = sorted({t.label for t in tracks}) or ["object"]
    lines = []
    rows = []
    for t in tracks:
        cls = names.index(t.label) + 1
        for lab in t.frames(info.n_frames):
            if lab is None or lab.absent or lab.box_xywh is None:
                continue
            rows.append((lab.frame, t.track_id, lab.box_xywh, cls, lab.cover))
    rows.sort(key=lambda r: (r[0], r[1]))
    for frame, tid, box, cls, cover in rows:
        xywh = ",".join(format_number(v) for v in box)
        lines.append(f"{frame + 1},{tid},{xywh},1,{cls},{format_number(cover / 8)}")
    labels_path = gt_path.parent / LABELS
    with Outputs() as outs:
        outs.write_text(gt_path, "\n".join(lines) + ("\n" if lines else ""))
        outs.write_text(labels_path, "\n".join(names) + "\n")
        outs.commit()
    return [gt_path, labels_path]


def import_mot(path: Path, info: RecordingInfo) -> list[TrackLabels]:
    """Read a MOT ``gt.txt`` (or a folder holding it, or ``gt/gt.txt`` of a MOT sequence)."""
    gt_path = path
    if path.is_dir():
        gt_path = path / GT if (path / GT).is_file() else path / "gt" / GT
    if not gt_path.is_file():
        raise LabelError(f"{path}: no MOT {GT} found")
    names: list[str] = []
    labels_path = gt_path.parent / LABELS
    if labels_path.is_file():
        lines = read_text(labels_path, f"MOT {LABELS}").split("\n")
        names = [label_of(ln, f"{labels_path}:{i + 1}") for i, ln in enumerate(lines) if ln.strip()]
    bounds = ImageBounds(gt_path, info)
    per_track: dict[int, dict[int, FrameLabel]] = {}
    line_of: dict[tuple[int, int], int] = {}
    classes: dict[int, int] = {}
    for i, line in enumerate(read_text(gt_path, f"MOT {GT}").split("\n")):
        if not line.strip():
            continue
        parts = [p.strip() for p in line.split(",")]
        where = f"{gt_path}:{i + 1}"
        if not 6 <= len(parts) <= 10:
            raise LabelError(
                f"{where}: expected frame,id,x,y,w,h[,conf,class,visibility], got {len(parts)} values"
            )
        frame = as_int(parts[0], where, "frame") - 1
        tid = track_id_of(parts[1], where)
        conf = as_number(parts[6], where, "conf") if len(parts) > 6 else 1.0
        cls = as_int(parts[7], where, "class", -1, 10_000) if len(parts) > 7 else 1
        vis = as_number(parts[8], where, "visibility") if len(parts) > 8 else 1.0
        if conf == 0:  # MOT's "ignore this box"
            continue
        check_frame(frame, info, where)
        box = box_of(parts[2:6], where)
        bounds.check(box, where)
        if (frame, tid) in line_of:
            raise LabelError(
                f"{where}: track {tid} frame {frame + 1} is given twice (lines {line_of[frame, tid]} and {i + 1})"
            )
        line_of[frame, tid] = i + 1
        cover = int(round(min(max(vis, 0.0), 1.0) * 8))
        per_track.setdefault(tid, {})[frame] = FrameLabel(frame, box, False, cover, False, False)
        classes.setdefault(tid, cls)
    if not per_track:
        raise LabelError(f"{gt_path}: no boxes in it (no line with a box and conf other than 0)")
    bounds.report()
    out = []
    for tid in sorted(per_track):
        frames = per_track[tid]
        first = min(frames)
        labels: list[FrameLabel | None] = [None] * info.n_frames
        for f in range(first, info.n_frames):
            labels[f] = frames.get(f) or FrameLabel(f, None, True, 0, False, False)
        cls = classes[tid]
        label = names[cls - 1] if 0 < cls <= len(names) else ("object" if cls == 1 else f"class{cls}")
        out.append(TrackLabels(tid, label, keys_from_labels(labels)))
    return out
