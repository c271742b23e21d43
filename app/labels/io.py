"""Glue between the store, the formats and recordings: what the CLIs and the panels call."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.labels.boxes import LabelError
from app.labels.formats import RecordingInfo, TrackLabels, export_labels, import_labels
from app.labels.store import LabelStore


def recording_info(path: str | Path, recording: Any | None = None) -> RecordingInfo:
    """Frame count, image size and frame times of a recording (opened with ``app.recording.Recording``)."""
    from app.constants import ROLE_CAMERA_INFO

    own = recording is None
    if recording is None:
        from app.recording.reader import Recording

        recording = Recording.open(path)
    try:
        n = len(recording)
        if n == 0:
            raise LabelError(f"recording {path} has no colour frames to label")
        width = height = 0
        if ROLE_CAMERA_INFO in getattr(recording, "roles", {}):
            for _t, cam in recording.messages(ROLE_CAMERA_INFO):
                width, height = int(cam.width), int(cam.height)
                break
        if not width:
            color = recording.frame(0).color
            if color is None:
                raise LabelError(f"recording {path}: frame 0 has no colour image and no camera_info")
            height, width = int(color.shape[0]), int(color.shape[1])
        return RecordingInfo(
            Path(path).name, n, width, height, np.asarray(recording.timeline_ns, dtype=np.int64)
        )
    finally:
        if own:
            recording.close()


def tracks_from_store(store: LabelStore, recording: str) -> list[TrackLabels]:
    return [
        TrackLabels(t.track_id, t.label, store.keys(recording, t.track_id)) for t in store.tracks(recording)
    ]


def write_tracks(
    store: LabelStore, recording: str, tracks: Sequence[TrackLabels], *, op: str = "import"
) -> None:
    """Replace the recording's tracks with ``tracks`` (same ids) in one edit: one undo reverts an import."""
    with store.edit(recording, op) as tx:
        for t in tracks:
            tx.put("tracks", {"recording": recording, "track_id": t.track_id}, {"label": t.label})
            new = {k.frame for k in t.keys}
            for old in store.keys(recording, t.track_id, db=tx.db):
                if old.frame not in new:
                    tx.put(
                        "box_keys", {"recording": recording, "track_id": t.track_id, "frame": old.frame}, None
                    )
            for k in t.keys:
                store.put_key(tx, t.track_id, k)


def export_recording(
    store: LabelStore, recording: str, info: RecordingInfo, fmt: str, out: str | Path
) -> list[Path]:
    tracks = tracks_from_store(store, recording)
    if not tracks:
        raise LabelError(f"no labels for {recording} in {store.db_path}")
    return export_labels(fmt, tracks, info, out)


def import_recording(
    store: LabelStore, recording: str, info: RecordingInfo, fmt: str, path: str | Path
) -> list[TrackLabels]:
    tracks = import_labels(fmt, path, info)
    if not tracks:
        raise LabelError(f"{path}: no labels found")
    write_tracks(store, recording, tracks, op=f"import {fmt}")
    return tracks
