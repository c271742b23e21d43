"""Glue between the store, the formats and recordings: what the CLIs and the panels call."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.labels.boxes import LabelError
from app.labels.formats import FrameJpeg, RecordingInfo, TrackLabels, import_labels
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
            frame0 = recording.frame(0)
            color = frame0.color
            if color is None:
                why = (frame0.extras.get("errors") or {}).get("color")  # e.g. an image refused as too large
                if why:
                    topic = getattr(recording, "roles", {}).get("color")
                    raise LabelError(f"recording {path} [topic {topic}]: frame 0 has no colour image: {why}")
                raise LabelError(f"recording {path}: frame 0 has no colour image and no camera_info")
            height, width = int(color.shape[0]), int(color.shape[1])
        from app.constants import META_SCENARIO

        scenario = getattr(recording, "metadata", {}).get(META_SCENARIO, {})
        return RecordingInfo(
            Path(path).name,
            n,
            width,
            height,
            np.asarray(recording.timeline_ns, dtype=np.int64),
            {str(k): str(v) for k, v in scenario.items()} if isinstance(scenario, dict) else {},
        )
    finally:
        if own:
            recording.close()


def frame_jpegs(recording: Any) -> FrameJpeg:
    """Frame ``i`` of an open recording as JPEG bytes: the recorded bytes when the colour stream is JPEG,
    else the decoded frame encoded at quality 95 (what a GOT-10k sequence folder holds)."""
    import cv2

    from app.constants import ROLE_COLOR

    topic = recording.roles.get(ROLE_COLOR, "")
    direct = bool(topic) and topic == recording.timeline_topic

    def jpeg(i: int) -> bytes:
        if direct:
            enc = recording.encoded_image(topic, i)
            if enc is not None and bytes(enc[2][:3]) == b"\xff\xd8\xff":  # JPEG as recorded
                return bytes(enc[2])
        color = recording.frame(i).color
        if color is None:
            raise LabelError(f"{recording.path}: frame {i} has no colour image to write as {i + 1:08d}.jpg")
        img = cv2.cvtColor(color, cv2.COLOR_RGB2BGR) if color.ndim == 3 else color
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        if not ok:
            raise LabelError(f"{recording.path}: frame {i} could not be encoded as JPEG")
        return buf.tobytes()

    return jpeg


def tracks_from_store(store: LabelStore, recording: str) -> list[TrackLabels]:
    return [
        TrackLabels(t.track_id, t.label, store.keys(recording, t.track_id)) for t in store.tracks(recording)
    ]


def write_tracks(
    store: LabelStore, recording: str, tracks: Sequence[TrackLabels], *, op: str = "import"
) -> None:
    """Replace the recording's tracks with ``tracks`` (same ids) in one edit: one undo reverts an import."""
    with store.edit(recording, op) as tx:
        _put_tracks(store, tx, recording, tracks)


def _put_tracks(store: LabelStore, tx: Any, recording: str, tracks: Sequence[TrackLabels]) -> None:
    for t in tracks:
        tx.put("tracks", {"recording": recording, "track_id": t.track_id}, {"label": t.label})
        new = {k.frame for k in t.keys}
        for old in store.keys(recording, t.track_id, db=tx.db):
            if old.frame not in new:
                tx.put("box_keys", {"recording": recording, "track_id": t.track_id, "frame": old.frame}, None)
        for k in t.keys:
            store.put_key(tx, t.track_id, k)


@dataclass(frozen=True)
class ImportedTrack:
    """What an import did to one track: keys added (new frames), replaced (a frame's key changed),
    removed (keys the file does not have), unchanged, and whether its label name changed."""

    track_id: int
    label: str
    keys: int
    added: int
    replaced: int
    removed: int
    unchanged: int
    relabelled: bool

    @property
    def overwrites(self) -> bool:
        return bool(self.replaced or self.removed or self.relabelled)


def import_recording(
    store: LabelStore,
    recording: str,
    info: RecordingInfo,
    fmt: str,
    path: str | Path,
    *,
    replace: bool = False,
) -> list[ImportedTrack]:
    """Read ``path`` and write its tracks into the store in one undoable edit.

    A file with no box is refused (it would only delete keys). Keys already in the store that the import
    would change or remove are refused unless ``replace``; nothing is written when anything is refused.
    """
    tracks = [t for t in import_labels(fmt, path, info) if t.keys]
    if not any(k.box_xywh is not None for t in tracks for k in t.keys):
        raise LabelError(f"{path}: no boxes in it; nothing imported")
    labels = {t.track_id: t.label for t in store.tracks(recording)}
    done: list[ImportedTrack] = []
    with store.edit(recording, f"import {fmt}") as tx:
        for t in tracks:
            old = {k.frame: k for k in store.keys(recording, t.track_id, db=tx.db)}
            new = {k.frame: k for k in t.keys}
            both = old.keys() & new.keys()
            same = sum(1 for f in both if old[f] == new[f])
            relabelled = t.track_id in labels and labels[t.track_id] != t.label and bool(old)
            done.append(
                ImportedTrack(
                    t.track_id,
                    t.label,
                    len(new),
                    len(new.keys() - old.keys()),
                    len(both) - same,
                    len(old.keys() - new.keys()),
                    same,
                    relabelled,
                )
            )
        clash = [d for d in done if d.overwrites]
        if clash and not replace:
            parts = []
            for d in clash:
                what = [f"{n} {w}" for n, w in ((d.replaced, "replaced"), (d.removed, "removed")) if n]
                if d.relabelled:
                    what.append(f"label {labels[d.track_id]!r} -> {d.label!r}")
                parts.append(f"track {d.track_id}: {', '.join(what)}")
            raise LabelError(
                f"{path}: the import would overwrite keys already in {store.db_path.name} for {recording} "
                f"({'; '.join(parts)}); pass --replace to overwrite them (nothing imported)"
            )
        _put_tracks(store, tx, recording, tracks)
    return done
