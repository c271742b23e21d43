"""COCO detection JSON, one image per frame, with CVAT's video extensions.

``images[i]``: ``id = frame + 1``, ``file_name = frame_000000.jpg``, ``width``, ``height`` and the
extra ``frame_index`` and ``t_ns``. ``annotations``: ``bbox = [x, y, w, h]``, ``area``, ``iscrowd 0``,
``track_id`` and ``attributes`` (``occluded``, ``cover``, ``keyframe``, ``machine``, ``track_id``) as
CVAT writes them. Only present frames have an annotation (interpolated ones included); a frame of a
track without one is absent. Keyframe flags come back from ``attributes.keyframe``.

Import is keyed, never ordered: an annotation's ``image_id`` is looked up by the image's ``id``, and the
image's frame comes from one rule for the whole file, the first that every image satisfies:
``frame_index`` (ours; ``frame_id`` also read), else the number in ``file_name`` (``frame_000123.jpg``,
``000123.jpg``: the last run of digits in the stem, the 0-based frame as we and CVAT name them), else
the image's position after sorting the images by ``id``. Tools that rewrite the file (datumaro writes its
images in its own order and drops ``frame_index``) therefore keep every box on its frame. The rule used
is logged; images whose frame is outside the recording, or two images on one frame, are an error naming
them.
"""

from __future__ import annotations

import json
import logging
import re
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
    cover_of,
    label_of,
    read_text,
    snap_to_keyframes,
    track_id_of,
)

log = logging.getLogger(__name__)

FRAME_RULES = ("frame_index", "file_name", "id order")
_DIGITS = re.compile(r"(\d+)(?!.*\d)")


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
    frame_of, rule = image_frames(path, as_list(doc["images"], f"{path}", "'images'"), info)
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
    # said once the whole file has read: a file refused is one line
    log.info("%s: the frames of %d images from their %s (rules in turn: %s)", path, len(frame_of), rule,
             ", ".join(FRAME_RULES))  # fmt: skip
    bounds.report()
    out = []
    for tid in sorted(per_track):
        frames = per_track[tid]
        labels: list[FrameLabel | None] = [None] * info.n_frames
        for f in range(min(frames), info.n_frames):
            labels[f] = frames.get(f) or FrameLabel(f, None, True, 0, False, False)
        out.append(
            TrackLabels(
                tid,
                label_of_track[tid],
                keys_from_labels(snap_to_keyframes(labels, keyframes.get(tid)), keyframes=keyframes.get(tid)),
            )
        )
    return out


def image_frames(path: Path, images: list[Any], info: RecordingInfo) -> tuple[dict[int, int], str]:
    """``{image id: frame}`` of a COCO file's images by the first rule of :data:`FRAME_RULES` that every
    image satisfies (see the module docstring), and that rule. Images on no frame of the recording,
    repeated ids and two images on one frame are a :class:`LabelError` naming them."""
    ids: list[int] = []
    indexed: list[int | None] = []
    numbered: list[int | None] = []
    names: list[str] = []
    for i, raw in enumerate(images):
        where = f"{path}: images[{i}]"
        img = as_object(raw, where, "an image")
        if "id" not in img:
            raise LabelError(f"{where}: the image has no 'id'")
        image_id = as_int(img["id"], where, "id")
        if image_id in ids:
            raise LabelError(f"{where}: image id {image_id} appears twice in 'images'")
        ids.append(image_id)
        fi = img.get("frame_index", img.get("frame_id"))
        indexed.append(None if fi is None else as_int(fi, where, "frame_index"))
        name = img.get("file_name")
        names.append(name if isinstance(name, str) else "")
        m = _DIGITS.search(Path(name).stem) if isinstance(name, str) else None
        numbered.append(int(m.group(1)) if m else None)
    if not ids:
        raise LabelError(f"{path}: 'images' is empty; no frame to put a box on")
    if all(v is not None for v in indexed):
        rule, frames = FRAME_RULES[0], [int(v) for v in indexed if v is not None]
    elif all(v is not None for v in numbered):
        rule, frames = FRAME_RULES[1], [int(v) for v in numbered if v is not None]
    else:
        rule = FRAME_RULES[2]
        rank = {image_id: k for k, image_id in enumerate(sorted(ids))}
        frames = [rank[image_id] for image_id in ids]
    outside = [
        f"id {image_id} {names[i]!r} -> frame {f}".replace(" ''", "")
        for i, (image_id, f) in enumerate(zip(ids, frames, strict=True))
        if not 0 <= f < info.n_frames
    ]
    if outside:
        more = f" (and {len(outside) - 3} more)" if len(outside) > 3 else ""
        raise LabelError(
            f"{path}: {len(outside)} image{'s' if len(outside) > 1 else ''} match no frame of "
            f"{info.name} (0..{info.n_frames - 1}) by their {rule}: {'; '.join(outside[:3])}{more}"
        )
    seen: dict[int, int] = {}
    for image_id, f in zip(ids, frames, strict=True):
        if f in seen:
            raise LabelError(
                f"{path}: images id {seen[f]} and id {image_id} are both frame {f} by their {rule}"
            )
        seen[f] = image_id
    return dict(zip(ids, frames, strict=True)), rule


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
