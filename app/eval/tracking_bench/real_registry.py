"""The real sequences the benchmark runs: one entry a labelled sequence, found from the project's
labels (``recordings/labels/``, GOT-10k folders) and the shared data root (``../shared/data``).

Sets (the labels' and the data's folder are both named after the set):

- ``corsmal``, ``corsmal_benchmark``: ``labels/<set>/<clip>/groundtruth.txt`` -> ``data/<set>/<clip>.mp4``
  (CORSMAL handovers to a KUKA arm, labelled with the project's tools), one entry a labelled clip;
- ``rgbd_mug``: ``labels/rgbd_mug/groundtruth.txt`` -> the RGB-D folder ``data/rgbd_mug`` (colour, depth
  in mm, K), imported with ``import-rgbd`` into the cache, once its labels exist;
- ``otb_coke``: OTB's Coke, ``data/otb_coke`` with its own ``groundtruth_rect.txt``, imported with
  ``import-video``'s image-folder support into the cache.

A sequence with labels whose data is missing is left out with a warning; so is every one when the data
root is missing. The cache is a folder tagged ``CACHEDIR.TAG``; an import there is re-used.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from app.cache_dir import mark_cache_dir
from app.eval.tracking_bench.data import Sequence_, load_recording
from pipelines.common.errors import HandoverStudioError

log = logging.getLogger(__name__)

LABELS_ROOT = Path(__file__).resolve().parents[3] / "recordings" / "labels"
"""The project's labels of real sequences, one folder a set (see each set's README)."""

GROUNDTRUTH = "groundtruth.txt"


@dataclass(frozen=True)
class RealSet:
    name: str  # the set: the name of its labels' folder and of its data's folder
    kind: str  # "videos" (a labelled clip a labels subfolder), "rgbd" or "images" (one sequence)
    about: str


REAL_SETS = (
    RealSet("corsmal", "videos", "CORSMAL red-cup handover to a KUKA arm, two views"),
    RealSet("corsmal_benchmark", "videos", "CORSMAL benchmark handovers to a KUKA arm"),
    RealSet("rgbd_mug", "rgbd", "RGB-D: a hand grasping and tilting a mug"),
    RealSet("otb_coke", "images", "OTB Coke: a hand-held can under a lamp and behind leaves"),
)


@dataclass(frozen=True)
class RealClip:
    name: str  # unique over the sets: the clip's file stem, or the set's name for a one-sequence set
    set: str
    kind: str
    source: Path  # the video, RGB-D folder or image folder in the shared data
    labels: Path | None  # the GOT-10k labels folder; None: the sequence's own ground truth


def find_real_clips(data_root: str | Path, labels_root: Path = LABELS_ROOT) -> list[RealClip]:
    """Every labelled real sequence whose data is in ``data_root``, in the order of ``REAL_SETS``."""
    root = Path(data_root)
    if not root.is_dir():
        log.warning("%s not found: the real sequences are left out (pass --real DIR, or --real none)", root)
        return []
    out: list[RealClip] = []
    for s in REAL_SETS:
        labels, data = labels_root / s.name, root / s.name
        if s.kind == "videos":
            for lab in sorted(p for p in labels.glob("*") if (p / GROUNDTRUTH).is_file()):
                video = data / f"{lab.name}.mp4"
                if video.is_file():
                    out.append(RealClip(lab.name, s.name, s.kind, video, lab))
                else:
                    log.warning("%s/%s has labels but %s is missing: left out", s.name, lab.name, video)
        elif s.kind == "rgbd":
            if not (labels / GROUNDTRUTH).is_file():
                log.info("%s: no labels in %s yet: left out", s.name, labels)
            elif data.is_dir():
                out.append(RealClip(s.name, s.name, s.kind, data, labels))
            else:
                log.warning("%s has labels but %s is missing: left out", s.name, data)
        else:
            if (data / "groundtruth_rect.txt").is_file():
                out.append(RealClip(s.name, s.name, s.kind, data, None))
            else:
                log.warning("%s: %s/groundtruth_rect.txt is missing: left out", s.name, data)
    return out


def select_clips(clips: list[RealClip], wanted: tuple[str, ...]) -> list[RealClip]:
    """The clips named in ``wanted`` (clip or set names; none: all), in registry order; a name that
    matches nothing is refused with the names there are."""
    if not wanted:
        return clips
    known = {c.name for c in clips} | {c.set for c in clips}
    unknown = [w for w in wanted if w not in known]
    if unknown:
        have = ", ".join(c.name for c in clips) or "none (no labelled real sequence was found)"
        raise HandoverStudioError(f"--clips {','.join(unknown)}: no such real clip or set; there are: {have}")
    return [c for c in clips if c.name in wanted or c.set in wanted]


def load_clip(clip: RealClip, cache: Path, max_frames: int | None) -> Sequence_:
    """The clip decoded with its labels; an RGB-D or image-folder sequence is imported into ``cache``
    first (once: an import already there is re-used)."""
    if clip.kind == "videos":
        assert clip.labels is not None
        return load_recording(clip.source, "real", max_frames, str(clip.labels))
    mark_cache_dir(cache, "handover-studio bench-tracking (the real sequences, imported)")
    rec = cache / f"{clip.name}.mcap"
    if not rec.is_file():
        if clip.kind == "rgbd":
            from app.recording.import_rgbd import import_rgbd

            warnings = import_rgbd(clip.source, rec).warnings
        else:
            from app.recording.import_video import import_sequence

            warnings = import_sequence(clip.source, rec).warnings
        for w in warnings:
            log.warning("%s", w)
        print(f"imported {clip.source} into {rec}", flush=True)
    return load_recording(rec, "real", max_frames, None if clip.labels is None else str(clip.labels))
