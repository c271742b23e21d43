"""Import and export of ground-truth boxes: GOT-10k, MOT, COCO, CVAT for video 1.1, MCAP sidecar.

Every exporter writes every frame of the recording that has a label (interpolated frames included,
never only the keyframes). Every importer returns :class:`TrackLabels` whose keys :func:`resolve`
back to exactly the labels that were written: exporting, importing and exporting again gives the
same files. What a format cannot carry (keyframe flags in GOT-10k and MOT, the machine-made flag in
MOT) is recovered as well as the format allows and said in each module's docstring.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.labels.boxes import BoxKey, FrameLabel, LabelError, resolve


@dataclass(frozen=True)
class RecordingInfo:
    """What the formats need to know about a recording: its name, frame count, image size, frame times."""

    name: str
    n_frames: int
    width: int
    height: int
    timeline_ns: np.ndarray | None = None  # int64 (n_frames,), log time of each colour frame

    def frame_time_ns(self, frame: int) -> int:
        if self.timeline_ns is not None and len(self.timeline_ns) > frame:
            return int(self.timeline_ns[frame])
        return int(round(frame * 1e9 / 30.0))  # no timeline: 30 fps from zero


@dataclass
class TrackLabels:
    """One labelled object: its id, its label name, its keys sorted by frame."""

    track_id: int
    label: str
    keys: list[BoxKey] = field(default_factory=list)

    def frames(self, n_frames: int) -> list[FrameLabel | None]:
        return resolve(self.keys, n_frames)


Exporter = Callable[[Sequence[TrackLabels], RecordingInfo, Path], list[Path]]
Importer = Callable[[Path, RecordingInfo], list[TrackLabels]]


def _exporters() -> dict[str, Exporter]:
    from app.labels.formats import coco, cvat, got10k, mcap_sidecar, mot

    return {
        "got10k": got10k.export_got10k,
        "mot": mot.export_mot,
        "coco": coco.export_coco,
        "cvat": cvat.export_cvat,
        "mcap": mcap_sidecar.export_mcap,
    }


def _importers() -> dict[str, Importer]:
    from app.labels.formats import coco, cvat, got10k, mcap_sidecar, mot

    return {
        "got10k": got10k.import_got10k,
        "mot": mot.import_mot,
        "coco": coco.import_coco,
        "cvat": cvat.import_cvat,
        "mcap": mcap_sidecar.import_mcap,
    }


EXPORT_FORMATS = ("got10k", "mot", "coco", "cvat", "mcap")
IMPORT_FORMATS = ("got10k", "mot", "coco", "cvat", "mcap")


def export_labels(
    fmt: str, tracks: Sequence[TrackLabels], info: RecordingInfo, out: str | Path
) -> list[Path]:
    """Write ``tracks`` in format ``fmt`` to ``out`` (a folder for got10k/mot, a file otherwise)."""
    table = _exporters()
    if fmt not in table:
        raise LabelError(f"unknown label format {fmt!r}; valid: {', '.join(EXPORT_FORMATS)}")
    return table[fmt](list(tracks), info, Path(out))


def import_labels(fmt: str, path: str | Path, info: RecordingInfo) -> list[TrackLabels]:
    """Read labels of format ``fmt`` from ``path`` for the recording described by ``info``."""
    table = _importers()
    if fmt not in table:
        raise LabelError(f"unknown label format {fmt!r}; valid: {', '.join(IMPORT_FORMATS)}")
    p = Path(path)
    if not p.exists():
        raise LabelError(f"{fmt} labels {p} not found")
    return table[fmt](p, info)


def check_frame(frame: int, info: RecordingInfo, where: str) -> None:
    if not 0 <= frame < info.n_frames:
        raise LabelError(
            f"{where}: frame {frame} is outside the recording {info.name} (0..{info.n_frames - 1})"
        )
