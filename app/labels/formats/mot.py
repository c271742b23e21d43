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

from app.labels.boxes import FrameLabel, LabelError, format_number, keys_from_labels, quantize_box
from app.labels.formats import RecordingInfo, TrackLabels, check_frame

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
    gt_path.write_text("\n".join(lines) + ("\n" if lines else ""))
    labels_path = gt_path.parent / LABELS
    labels_path.write_text("\n".join(names) + "\n")
    return [gt_path, labels_path]


def import_mot(path: Path, info: RecordingInfo) -> list[TrackLabels]:
    """Read a MOT ``gt.txt`` (or a folder holding it, or ``gt/gt.txt`` of a MOT sequence)."""
    gt_path = path
    if path.is_dir():
        gt_path = path / GT if (path / GT).is_file() else path / "gt" / GT
    if not gt_path.is_file():
        raise LabelError(f"{path}: no MOT {GT} found")
    names: list[str] = []
    if (gt_path.parent / LABELS).is_file():
        names = [ln.strip() for ln in (gt_path.parent / LABELS).read_text().split("\n") if ln.strip()]
    per_track: dict[int, dict[int, FrameLabel]] = {}
    classes: dict[int, int] = {}
    for i, line in enumerate(gt_path.read_text().split("\n")):
        if not line.strip():
            continue
        parts = [p.strip() for p in line.split(",")]
        where = f"{gt_path}:{i + 1}"
        if len(parts) < 6:
            raise LabelError(f"{where}: expected frame,id,x,y,w,h[,conf,class,visibility], got {line!r}")
        try:
            frame, tid = int(float(parts[0])) - 1, int(float(parts[1]))
            box = tuple(float(v) for v in parts[2:6])
            conf = float(parts[6]) if len(parts) > 6 else 1.0
            cls = int(float(parts[7])) if len(parts) > 7 else 1
            vis = float(parts[8]) if len(parts) > 8 else 1.0
        except ValueError:
            raise LabelError(f"{where}: not numbers: {line!r}") from None
        if conf == 0:  # MOT's "ignore this box"
            continue
        check_frame(frame, info, where)
        cover = int(round(min(max(vis, 0.0), 1.0) * 8))
        per_track.setdefault(tid, {})[frame] = FrameLabel(
            frame, quantize_box(box), False, cover, False, False
        )
        classes.setdefault(tid, cls)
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
