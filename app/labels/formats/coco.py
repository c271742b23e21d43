"""COCO detection JSON, one image per frame, with CVAT's video extensions.

``images[i]``: ``id = frame + 1``, ``file_name = frame_000000.jpg``, ``width``, ``height`` and the
extra ``frame_index`` and ``t_ns``. ``annotations``: ``bbox = [x, y, w, h]``, ``area``, ``iscrowd 0``,
``track_id`` and ``attributes`` (``occluded``, ``cover``, ``keyframe``, ``machine``, ``track_id``) as
CVAT writes them. Only present frames have an annotation (interpolated ones included); a frame of a
track without one is absent. Keyframe flags come back from ``attributes.keyframe``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from app.labels.boxes import FrameLabel, LabelError, keys_from_labels, quantize, quantize_box
from app.labels.formats import RecordingInfo, TrackLabels, check_frame


def export_coco(tracks: Sequence[TrackLabels], info: RecordingInfo, out: Path) -> list[Path]:
    path = out if out.suffix == ".json" else out / f"{Path(info.name).stem}.coco.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    names = sorted({t.label for t in tracks}) or ["object"]
    doc: dict[str, Any] = {
        "info": {
            "description": f"Handover Studio labels of {info.name}",
            "version": "1.0",
            "recording": info.name,
        },
        "licenses": [],
        "categories": [{"id": i + 1, "name": n, "supercategory": ""} for i, n in enumerate(names)],
        "images": [
            {
                "id": f + 1,
                "file_name": f"frame_{f:06d}.jpg",
                "width": info.width,
                "height": info.height,
                "frame_index": f,
                "t_ns": info.frame_time_ns(f),
            }
            for f in range(info.n_frames)
        ],
        "annotations": [],
    }
    ann_id = 1
    for t in tracks:
        for lab in t.frames(info.n_frames):
            if lab is None or lab.absent or lab.box_xywh is None:
                continue
            x, y, w, h = lab.box_xywh
            doc["annotations"].append(
                {
                    "id": ann_id,
                    "image_id": lab.frame + 1,
                    "category_id": names.index(t.label) + 1,
                    "bbox": [x, y, w, h],
                    "area": quantize(w * h),
                    "iscrowd": 0,
                    "segmentation": [],
                    "track_id": t.track_id,
                    "attributes": {
                        "occluded": lab.occluded,
                        "cover": lab.cover,
                        "keyframe": lab.keyframe,
                        "machine": lab.machine,
                        "track_id": t.track_id,
                    },
                }
            )
            ann_id += 1
    path.write_text(json.dumps(doc, indent=1))
    return [path]


def import_coco(path: Path, info: RecordingInfo) -> list[TrackLabels]:
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise LabelError(f"{path}: not a COCO JSON file: {e}") from e
    if not isinstance(doc, dict) or "annotations" not in doc or "images" not in doc:
        raise LabelError(f"{path}: a COCO file needs 'images' and 'annotations'")
    frame_of: dict[int, int] = {}
    for i, img in enumerate(doc["images"]):
        frame_of[int(img["id"])] = int(img.get("frame_index", img.get("frame_id", i)))
    cats = {int(c["id"]): str(c["name"]) for c in doc.get("categories", [])}
    per_track: dict[int, dict[int, FrameLabel]] = {}
    keyframes: dict[int, set[int]] = {}
    label_of: dict[int, str] = {}
    for a in doc["annotations"]:
        where = f"{path}: annotation {a.get('id')}"
        attrs = a.get("attributes") or {}
        tid = int(a.get("track_id", attrs.get("track_id", a.get("id", 0))))
        if int(a["image_id"]) not in frame_of:
            raise LabelError(f"{where}: image_id {a['image_id']} is not in 'images'")
        frame = frame_of[int(a["image_id"])]
        check_frame(frame, info, where)
        cover = int(attrs.get("cover", 4 if attrs.get("occluded") else 8))
        lab = FrameLabel(
            frame,
            quantize_box(a["bbox"]),
            False,
            cover,
            bool(attrs.get("keyframe")),
            bool(attrs.get("machine")),
        )
        per_track.setdefault(tid, {})[frame] = lab
        if "keyframe" in attrs:
            keyframes.setdefault(tid, set())
            if attrs["keyframe"]:
                keyframes[tid].add(frame)
        label_of.setdefault(tid, cats.get(int(a.get("category_id", 1)), "object"))
    out = []
    for tid in sorted(per_track):
        frames = per_track[tid]
        labels: list[FrameLabel | None] = [None] * info.n_frames
        for f in range(min(frames), info.n_frames):
            labels[f] = frames.get(f) or FrameLabel(f, None, True, 0, False, False)
        out.append(TrackLabels(tid, label_of[tid], keys_from_labels(labels, keyframes=keyframes.get(tid))))
    return out
