"""Every export format round-trips losslessly; exports write interpolated frames; bad files are named."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from app.labels.boxes import BoxKey, LabelError, resolve
from app.labels.formats import EXPORT_FORMATS, RecordingInfo, TrackLabels, export_labels, import_labels

INFO = RecordingInfo("run1.mcap", 40, 640, 480, np.arange(40, dtype=np.int64) * 33_333_333 + 5_000)


def _tracks() -> list[TrackLabels]:
    return [
        TrackLabels(
            1,
            "cup",
            [
                BoxKey(2, (10.5, 20.25, 50, 60)),
                BoxKey(10, (90.125, 28.25, 58, 52.3333), cover=6),
                BoxKey(14, (95, 30, 58, 52), cover=3),
                BoxKey(20, None, absent=True, cover=0),
                BoxKey(25, (300, 200, 40, 40), machine=True),
                BoxKey(30, (330.3333, 190, 44, 41), machine=True),
            ],
        ),
        TrackLabels(2, "hand", [BoxKey(0, (400, 300, 80, 90)), BoxKey(39, (480, 310, 70, 85))]),
    ]


def _content(track: TrackLabels) -> list:
    return [
        None if lab is None else (lab.box_xywh, lab.absent, lab.cover) for lab in track.frames(INFO.n_frames)
    ]


def _files(paths: list[Path]) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in paths}


@pytest.mark.parametrize("fmt", EXPORT_FORMATS)
def test_round_trip_is_lossless(fmt: str, tmp_path: Path) -> None:
    tracks = _tracks() if fmt != "got10k" else _tracks()[:1]
    first = export_labels(fmt, tracks, INFO, tmp_path / "a")
    back = import_labels(fmt, first[0] if fmt not in ("got10k",) else tmp_path / "a", INFO)
    again = export_labels(fmt, back, INFO, tmp_path / "b")
    assert _files(first) == _files(again)
    assert len(back) == len(tracks)
    for orig, got in zip(tracks, back, strict=True):
        c_orig, c_got = _content(orig), _content(got)
        if fmt == "got10k":  # the unlabelled head comes back absent
            c_orig = [c if c is not None else (None, True, 0) for c in c_orig]
        assert c_got == c_orig
        if fmt in ("coco", "cvat", "mcap"):  # formats that keep keyframe and machine flags
            assert got.keys == orig.keys
            assert [lab.machine if lab else None for lab in got.frames(INFO.n_frames)] == [
                lab.machine if lab else None for lab in orig.frames(INFO.n_frames)
            ]
        if fmt in ("coco", "cvat", "mot", "mcap"):
            assert got.label == orig.label and got.track_id == orig.track_id


def test_got10k_files_are_per_frame_with_interpolation(tmp_path: Path) -> None:
    export_labels("got10k", _tracks(), INFO, tmp_path)
    gt = (tmp_path / "groundtruth.txt").read_text().splitlines()
    absence = (tmp_path / "absence.label").read_text().splitlines()
    cover = (tmp_path / "cover.label").read_text().splitlines()
    assert len(gt) == len(absence) == len(cover) == 40
    assert gt[0] == "0,0,0,0" and absence[0] == "1"
    assert gt[2] == "10.5,20.25,50,60"
    # frame 6 is halfway between keys 2 and 10: interpolated, written out
    assert gt[6] == "50.3125,24.25,54,56.1667" and absence[6] == "0" and cover[6] == "8"
    assert cover[12] == "6" and absence[22] == "1" and cover[22] == "0"
    # GOT-10k's own loader convention: np.loadtxt reads it
    arr = np.loadtxt(tmp_path / "groundtruth.txt", delimiter=",")
    assert arr.shape == (40, 4)
    got = import_labels("got10k", tmp_path, INFO)[0]
    assert len(got.keys) <= 9  # the keyframes come back, not one key per frame


def test_mot_lines(tmp_path: Path) -> None:
    paths = export_labels("mot", _tracks(), INFO, tmp_path)
    lines = paths[0].read_text().splitlines()
    first = lines[0].split(",")
    assert first == ["1", "2", "400", "300", "80", "90", "1", "2", "1"]  # track 2 'hand' = class 2
    cup = [ln.split(",") for ln in lines if ln.split(",")[1] == "1"]
    assert [int(c[0]) for c in cup][:3] == [3, 4, 5]  # 1-based frames
    assert {c[8] for c in cup if int(c[0]) == 13} == {"0.75"}  # cover 6/8
    assert not [c for c in cup if 21 <= int(c[0]) <= 25]  # absent frames have no line


def test_coco_and_cvat_structure(tmp_path: Path) -> None:
    coco = json.loads(export_labels("coco", _tracks(), INFO, tmp_path / "l.json")[0].read_text())
    assert len(coco["images"]) == 40 and coco["images"][0]["width"] == 640
    anns = [a for a in coco["annotations"] if a["track_id"] == 1]
    assert len(anns) == 18 + 15  # frames 2..19 and 25..39
    assert sum(a["attributes"]["keyframe"] for a in anns) == 5
    root = ET.parse(export_labels("cvat", _tracks(), INFO, tmp_path / "l.xml")[0]).getroot()
    track = root.find("track[@id='1']")
    assert track is not None and track.get("label") == "cup"
    boxes = track.findall("box")
    assert [int(b.get("frame", -1)) for b in boxes] == list(range(2, 40))
    b20 = boxes[18]
    assert b20.get("outside") == "1" and b20.get("keyframe") == "1"
    b12 = boxes[10]
    assert b12.get("occluded") == "1" and b12.find("attribute[@name='cover']").text == "6"  # type: ignore[union-attr]
    assert float(boxes[0].get("xbr", 0)) == pytest.approx(60.5)


def test_cvat_file_with_only_keyframes_is_filled(tmp_path: Path) -> None:
    xml = """<annotations><version>1.1</version><track id="0" label="bottle">
      <box frame="1" keyframe="1" outside="0" occluded="0" xtl="0" ytl="0" xbr="10" ybr="10"/>
      <box frame="5" keyframe="1" outside="0" occluded="1" xtl="40" ytl="0" xbr="50" ybr="10"/>
      <box frame="8" keyframe="1" outside="1" occluded="0" xtl="40" ytl="0" xbr="50" ybr="10"/>
    </track></annotations>"""
    p = tmp_path / "c.xml"
    p.write_text(xml)
    (t,) = import_labels("cvat", p, INFO)
    labels = t.frames(INFO.n_frames)
    assert labels[3] is not None and labels[3].box_xywh == (20.0, 0.0, 10.0, 10.0)
    assert labels[6] is not None and labels[6].cover == 4 and labels[9] is not None and labels[9].absent
    assert [k.frame for k in t.keys] == [1, 5, 8]


def test_mcap_sidecar_has_foxglove_annotations(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    (path,) = export_labels("mcap", _tracks(), INFO, tmp_path / "run1.labels.mcap")
    with path.open("rb") as f:
        msgs = list(make_reader(f).iter_messages())
    assert len(msgs) == 40
    schema, channel, msg = msgs[6]
    assert schema is not None
    assert schema.name == "foxglove.ImageAnnotations" and schema.encoding == "jsonschema"
    assert channel.message_encoding == "json" and msg.log_time == int(INFO.timeline_ns[6])  # type: ignore[index]
    payload = json.loads(msg.data)
    loops = payload["points"]
    assert len(loops) == 2 and loops[0]["type"] == 2
    assert loops[0]["points"][0] == {"x": 50.3125, "y": 24.25}
    assert payload["texts"][0]["text"].startswith("#1 cup 8/8")
    assert payload["points"][0]["timestamp"] == {"sec": 0, "nsec": 6 * 33_333_333 + 5_000}


def test_mcap_import_without_metadata_reads_loops(tmp_path: Path) -> None:
    from mcap.writer import Writer

    from app.labels.formats import mcap_sidecar

    (path,) = export_labels("mcap", _tracks(), INFO, tmp_path / "a.mcap")
    # strip the metadata: rewrite only the messages
    from mcap.reader import make_reader

    bare = tmp_path / "bare.mcap"
    with path.open("rb") as f, bare.open("wb") as g:
        w = Writer(g)
        w.start()
        sid = w.register_schema("foxglove.ImageAnnotations", "jsonschema", b"{}")
        cid = w.register_channel(mcap_sidecar.TOPIC_ANNOTATIONS, "json", sid)
        for _s, _c, m in make_reader(f).iter_messages():
            w.add_message(cid, log_time=m.log_time, data=m.data, publish_time=m.publish_time)
        w.finish()
    back = import_labels("mcap", bare, INFO)
    assert [_content(t) for t in back] == [_content(t) for t in _tracks()]


def test_bad_files_are_named(tmp_path: Path) -> None:
    bad = tmp_path / "groundtruth.txt"
    bad.write_text("1,2,3\n")
    with pytest.raises(LabelError, match="groundtruth.txt:1: expected x,y,w,h"):
        import_labels("got10k", tmp_path, INFO)
    mot = tmp_path / "gt.txt"
    mot.write_text("99,1,0,0,10,10,1,1,1\n")
    with pytest.raises(LabelError, match="frame 98 is outside"):
        import_labels("mot", mot, INFO)
    with pytest.raises(LabelError, match="unknown label format 'yolo'"):
        import_labels("yolo", mot, INFO)
    (tmp_path / "x.xml").write_text("<nope")
    with pytest.raises(LabelError, match="not a CVAT XML"):
        import_labels("cvat", tmp_path / "x.xml", INFO)


def test_exports_match_resolve(tmp_path: Path) -> None:
    t = _tracks()[0]
    labels = resolve(t.keys, INFO.n_frames)
    back = import_labels("mot", export_labels("mot", [t], INFO, tmp_path)[0], INFO)[0]
    assert [lab.box_xywh if lab else None for lab in back.frames(40)][2:20] == [
        lab.box_xywh for lab in labels[2:20] if lab
    ]
