"""CVAT "for video 1.1" XML: ``<track id label source><box frame keyframe outside occluded xtl ytl xbr
ybr z_order>`` with per-box ``<attribute name="cover">`` (visible eighths) and ``machine``.

Each track lists every frame from its first key to the end of the recording, as CVAT's own export
does: keyframes flagged, interpolated frames written out, absent frames ``outside="1"`` (with the last
box seen). Files from CVAT without the ``cover`` attribute read ``occluded="1"`` as 4/8 visible.

"CVAT for images 1.1" files import too (what CVAT's images export and datumaro's ``cvat`` exporter
write: ``<image id name>`` elements holding the boxes, no ``<track>``): an image's frame is its ``id``,
a box's track its ``track_id`` attribute where it has one, else its label: neither CVAT's images export
nor datumaro's writes track ids, so tracks that share a label cannot be told apart there (two boxes of
one label on a frame are refused, naming the frame), and tracks are numbered in label order.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from app import atomic
from app.labels.boxes import FrameLabel, LabelError, format_number, keys_from_labels, quantize
from app.labels.formats import (
    ImageBounds,
    RecordingInfo,
    TrackLabels,
    as_int,
    as_number,
    box_of,
    check_frame,
    cover_of,
    label_of,
    read_bytes,
    snap_to_keyframes,
    track_id_of,
)

OCCLUDED_DEFAULT_COVER = 4


def export_cvat(tracks: Sequence[TrackLabels], info: RecordingInfo, out: Path) -> list[Path]:
    path = out if out.suffix == ".xml" else out / f"{Path(info.name).stem}.cvat.xml"
    path.parent.mkdir(parents=True, exist_ok=True)
    root = ET.Element("annotations")
    ET.SubElement(root, "version").text = "1.1"
    meta = ET.SubElement(root, "meta")
    task = ET.SubElement(meta, "task")
    for tag, text in (
        ("id", "0"),
        ("name", info.name),
        ("size", str(info.n_frames)),
        ("mode", "interpolation"),
        ("overlap", "0"),
        ("start_frame", "0"),
        ("stop_frame", str(max(info.n_frames - 1, 0))),
        ("frame_filter", ""),
    ):
        ET.SubElement(task, tag).text = text
    labels_el = ET.SubElement(task, "labels")
    for name in sorted({t.label for t in tracks}) or ["object"]:
        lab_el = ET.SubElement(labels_el, "label")
        ET.SubElement(lab_el, "name").text = name
        ET.SubElement(lab_el, "type").text = "rectangle"
        attrs = ET.SubElement(lab_el, "attributes")
        for aname, itype, default, values in (
            ("cover", "number", "8", "0\n8\n1"),
            ("machine", "checkbox", "false", "false"),
        ):
            a = ET.SubElement(attrs, "attribute")
            for tag, text in (
                ("name", aname),
                ("mutable", "True"),
                ("input_type", itype),
                ("default_value", default),
                ("values", values),
            ):
                ET.SubElement(a, tag).text = text
    size = ET.SubElement(task, "original_size")
    ET.SubElement(size, "width").text = str(info.width)
    ET.SubElement(size, "height").text = str(info.height)
    for t in tracks:
        tr = ET.SubElement(root, "track", id=str(t.track_id), label=t.label, source="manual")
        last_box: tuple[float, float, float, float] | None = None
        for lab in t.frames(info.n_frames):
            if lab is None:
                continue
            box = lab.box_xywh if lab.box_xywh is not None else last_box or (0.0, 0.0, 1.0, 1.0)
            last_box = box
            x, y, w, h = box
            el = ET.SubElement(
                tr,
                "box",
                frame=str(lab.frame),
                keyframe=str(int(lab.keyframe)),
                outside=str(int(lab.absent)),
                occluded=str(int(lab.occluded)),
                xtl=format_number(x),
                ytl=format_number(y),
                xbr=format_number(x + w),
                ybr=format_number(y + h),
                z_order="0",
            )
            ET.SubElement(el, "attribute", name="cover").text = str(lab.cover)
            ET.SubElement(el, "attribute", name="machine").text = "true" if lab.machine else "false"
    ET.indent(root)
    atomic.write_bytes(path, ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n")
    return [path]


def import_cvat(path: Path, info: RecordingInfo) -> list[TrackLabels]:
    data = read_bytes(path, "CVAT XML")
    try:
        # expat refuses entity expansion bombs and never fetches external entities
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise LabelError(f"{path}: not a CVAT XML file: {e}") from None
    except (LookupError, ValueError) as e:  # the declaration names an unknown or multi-byte encoding
        raise LabelError(f"{path}: not a CVAT XML file: its encoding cannot be read ({e})") from None
    if root.tag != "annotations":
        raise LabelError(f"{path}: root element is <{root.tag}>, CVAT video XML has <annotations>")
    bounds = ImageBounds(path, info)
    tracks: list[tuple[int, str, list[FrameLabel | None], set[int]]] = []
    if root.find("track") is None and root.find("image") is not None:
        tracks = _image_tracks(root, path, info, bounds)
    seen: set[int] = set()
    for n_track, tr in enumerate(root.iter("track")):
        tid = track_id_of(tr.get("id", "0"), f"{path}: track #{n_track + 1}")
        if tid in seen:
            raise LabelError(f"{path}: track id {tid} appears twice")
        seen.add(tid)
        label = label_of(tr.get("label", "object"), f"{path}: track {tid}")
        labels: list[FrameLabel | None] = [None] * info.n_frames
        keyframes: set[int] = set()
        for el in tr.iter("box"):
            where = f"{path}: track {tid} box"
            if el.get("frame") is None:
                raise LabelError(f"{where}: no frame attribute")
            frame = as_int(el.get("frame"), where, "frame")
            where = f"{path}: track {tid} frame {frame}"
            check_frame(frame, info, where)
            labels[frame] = _frame_label(el, frame, where, bounds, keyframes)
        tracks.append((tid, label, labels, keyframes))
    out = []
    for tid, label, labels, keyframes in tracks:
        # CVAT may leave out frames after an outside key, or write only keyframes: fill them as CVAT would
        keyed = [lab for lab in labels if lab is not None]
        if not keyed:
            continue
        if len(keyed) < info.n_frames - keyed[0].frame:
            from app.labels.boxes import resolve

            sparse = [lab.as_key() for lab in keyed if lab.frame in keyframes] or [
                lab.as_key() for lab in keyed
            ]
            filled = resolve(sparse, info.n_frames)
            labels = [lab if lab is not None else filled[f] for f, lab in enumerate(labels)]
        labels = snap_to_keyframes(labels, keyframes)  # a rewrite with rounded boxes keeps its keyframes
        out.append(TrackLabels(tid, label, keys_from_labels(labels, keyframes=keyframes)))
    if not any(k.box_xywh is not None for t in out for k in t.keys):
        if root.find("track") is None and root.find("image") is not None:
            raise LabelError(f"{path}: no boxes in it (a CVAT for images file whose <image>s hold no <box>)")
        raise LabelError(f"{path}: no boxes in it (no <track> with a <box> inside the image's frames)")
    bounds.report()
    return out


def _frame_label(
    el: ET.Element, frame: int, where: str, bounds: ImageBounds, keyframes: set[int]
) -> FrameLabel:
    """One ``<box>``: its frame label (``keyframes`` gets the frame when it is a keyframe)."""
    coords = []
    for k in ("xtl", "ytl", "xbr", "ybr"):
        if el.get(k) is None:
            raise LabelError(f"{where}: no {k} attribute")
        coords.append(as_number(el.get(k), where, k))
    xtl, ytl, xbr, ybr = coords
    attrs = {a.get("name"): (a.text or "").strip() for a in el.iter("attribute")}
    occluded = el.get("occluded", "0") == "1"
    cover = cover_of(attrs.get("cover") or (OCCLUDED_DEFAULT_COVER if occluded else 8), where)
    machine = attrs.get("machine", "false").lower() == "true"
    if el.get("keyframe", "0") == "1":
        keyframes.add(frame)
    if el.get("outside", "0") == "1":
        return FrameLabel(frame, None, True, cover, False, machine)
    xtl, ytl = quantize(xtl), quantize(ytl)
    box = box_of((xtl, ytl, quantize(xbr) - xtl, quantize(ybr) - ytl), where)
    bounds.check(box, where)
    return FrameLabel(frame, box, False, cover, False, machine)


def _image_tracks(
    root: ET.Element, path: Path, info: RecordingInfo, bounds: ImageBounds
) -> list[tuple[int, str, list[FrameLabel | None], set[int]]]:
    """The tracks of a "CVAT for images" file: frame = the image's ``id``, track = the box's ``track_id``
    attribute, else one track per label (numbered in label order)."""
    boxes: list[tuple[int, str, int | None, ET.Element, str]] = []
    for n_image, img in enumerate(root.iter("image")):
        where = f"{path}: image #{n_image + 1}" + (f" ({img.get('name')})" if img.get("name") else "")
        if img.get("id") is None:
            raise LabelError(f"{where}: no id attribute (the frame)")
        frame = as_int(img.get("id"), where, "id")
        check_frame(frame, info, where)
        for el in img.iter("box"):
            label = label_of(el.get("label", "object"), where)
            raw = next((a.text for a in el.iter("attribute") if a.get("name") == "track_id"), None)
            tid = None if raw is None else track_id_of(raw.strip(), where)
            boxes.append((frame, label, tid, el, where))
    names = sorted({b[1] for b in boxes})
    per_track: dict[int, tuple[str, list[FrameLabel | None], set[int]]] = {}
    for frame, label, tid, el, where in boxes:
        t = tid if tid is not None else names.index(label) + 1
        name, labels, keyframes = per_track.setdefault(t, (label, [None] * info.n_frames, set()))
        if labels[frame] is not None:
            raise LabelError(
                f"{where}: two boxes of track {t}"
                + ("" if tid is not None else f" (label {label!r}; the boxes have no track_id attribute)")
                + f" on frame {frame}"
            )
        labels[frame] = _frame_label(el, frame, f"{where} track {t}", bounds, keyframes)
    return [(t, v[0], v[1], v[2]) for t, v in sorted(per_track.items())]
