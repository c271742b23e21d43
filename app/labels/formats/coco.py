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

from app import atomic
from app.labels.boxes import FrameLabel, LabelError, keys_from_labels, quantize
from app.labels.formats import (
    ImageBounds,
    RecordingInfo,
    TrackLabels,
    as_int,
    as_list,
    as_object,
    box_of,
    check_frame,
    cover_of,
    label_of,
    read_text,
    track_id_of,
)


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
    atomic.write_text(path, json.dumps(doc, indent=1))
    return [path]


def import_coco(path: Path, info: RecordingInfo) -> list[TrackLabels]:
    text = read_text(path, "COCO JSON")
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as e:  # JSONDecodeError is a ValueError; so is a 5000-digit number
        raise LabelError(f"{path}: not a COCO JSON file: {e}") from None
    if not isinstance(doc, dict) or "annotations" not in doc or "images" not in doc:
        raise LabelError(f"{path}: a COCO file needs 'images' and 'annotations'")
    frame_of: dict[int, int] = {}
    for i, raw in enumerate(as_list(doc["images"], f"{path}", "'images'")):
        where = f"{path}: images[{i}]"
        img = as_object(raw, where, "an image")
        if "id" not in img:
            raise LabelError(f"{where}: the image has no 'id'")
        frame_of[as_int(img["id"], where, "id")] = as_int(
            img.get("frame_index", img.get("frame_id", i)), where, "frame_index"
        )
    cats: dict[int, str] = {}
    for i, raw in enumerate(as_list(doc.get("categories", []), f"{path}", "'categories'")):
        where = f"{path}: categories[{i}]"
        c = as_object(raw, where, "a category")
        if "id" not in c or "name" not in c:
            raise LabelError(f"{where}: a category needs 'id' and 'name'")
        cats[as_int(c["id"], where, "id")] = label_of(c["name"], where)
    bounds = ImageBounds(path, info)
    per_track: dict[int, dict[int, FrameLabel]] = {}
    keyframes: dict[int, set[int]] = {}
    label_of_track: dict[int, str] = {}
    for i, raw in enumerate(as_list(doc["annotations"], f"{path}", "'annotations'")):
        a = as_object(raw, f"{path}: annotations[{i}]", "an annotation")
        where = f"{path}: annotations[{i}]" + (f" (id {_short(a['id'])})" if "id" in a else "")
        attrs = as_object(a.get("attributes") or {}, where, "'attributes'")
        tid = track_id_of(a.get("track_id", attrs.get("track_id", a.get("id", 0))), where)
        for k in ("image_id", "bbox"):
            if k not in a:
                raise LabelError(f"{where}: the annotation has no {k!r}")
        image_id = as_int(a["image_id"], where, "image_id")
        if image_id not in frame_of:
            raise LabelError(f"{where}: image_id {image_id} is not in 'images'")
        frame = frame_of[image_id]
        check_frame(frame, info, where)
        cover = cover_of(attrs.get("cover", 4 if attrs.get("occluded") else 8), where)
        box = box_of(as_list(a["bbox"], where, "'bbox'"), where)
        bounds.check(box, where)
        lab = FrameLabel(frame, box, False, cover, bool(attrs.get("keyframe")), bool(attrs.get("machine")))
        per_track.setdefault(tid, {})[frame] = lab
        if "keyframe" in attrs:
            keyframes.setdefault(tid, set())
            if attrs["keyframe"]:
                keyframes[tid].add(frame)
        category = as_int(a.get("category_id", 1), where, "category_id")
        label_of_track.setdefault(tid, cats.get(category, "object"))
    if not per_track:
        raise LabelError(f"{path}: no boxes in it ('annotations' is empty)")
    bounds.report()
    out = []
    for tid in sorted(per_track):
        frames = per_track[tid]
        labels: list[FrameLabel | None] = [None] * info.n_frames
        for f in range(min(frames), info.n_frames):
            labels[f] = frames.get(f) or FrameLabel(f, None, True, 0, False, False)
        out.append(
            TrackLabels(tid, label_of_track[tid], keys_from_labels(labels, keyframes=keyframes.get(tid)))
        )
    return out


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
