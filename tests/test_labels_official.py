"""Our label exports read back by the field's own tools (datumaro, pycocotools, motmetrics, got10k,
mcap), and their rewrites of our files imported back exactly."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from app.labels.boxes import BoxKey, FrameLabel, LabelError
from app.labels.formats import RecordingInfo, TrackLabels, export_labels, import_labels
from tests.official_tools import datumaro_boxes, datumaro_convert

N = 120
TIMES = np.arange(N, dtype=np.int64) * 33_333_333 + 7
INFO = RecordingInfo("clip.mcap", N, 640, 480, TIMES)


def _tracks() -> list[TrackLabels]:
    """Two tracks over 120 frames: covers that change, an absent span of 8 frames, machine-made keys, a
    box crossing the right edge."""
    return [
        TrackLabels(
            1,
            "cup",
            [
                BoxKey(0, (10.5, 20.25, 50, 60)),
                BoxKey(20, (90.125, 28.25, 58, 52.3333), cover=6),
                BoxKey(40, (95, 30, 58, 52), cover=3),
                BoxKey(50, None, absent=True, cover=0),
                BoxKey(58, (300, 200, 40, 40), cover=2, machine=True),
                BoxKey(90, (330.3333, 190, 44, 41), cover=0, machine=True),
                BoxKey(100, (610, 190, 44, 41), cover=7),
                BoxKey(119, (600, 180, 30, 30)),
            ],
        ),
        TrackLabels(2, "hand", [BoxKey(5, (400, 300, 80, 90), cover=5), BoxKey(110, (480, 310, 70, 85))]),
    ]


def _content(t: TrackLabels) -> list:
    return [None if lab is None else (lab.box_xywh, lab.absent, lab.cover) for lab in t.frames(N)]


def _same_to(got: TrackLabels, orig: TrackLabels, px: float) -> None:
    """Frame by frame: absent and cover exact, a box on the same frames, its numbers within ``px``."""
    a, b = got.frames(N), orig.frames(N)
    assert [None if x is None else (x.absent, x.cover, x.box_xywh is None) for x in a] == [
        None if x is None else (x.absent, x.cover, x.box_xywh is None) for x in b
    ]
    for x, y in zip(a, b, strict=True):
        if x is not None and x.box_xywh is not None and y is not None and y.box_xywh is not None:
            assert np.abs(np.subtract(x.box_xywh, y.box_xywh)).max() <= px, (x, y)


def _flags(t: TrackLabels) -> list:
    return [None if lab is None else (lab.keyframe, lab.machine) for lab in t.frames(N)]


# --- COCO ------------------------------------------------------------------------------------------


def _coco_root(tmp_path: Path, tracks: list[TrackLabels]) -> Path:
    root = tmp_path / "coco"
    (root / "images" / "default").mkdir(parents=True)
    export_labels("coco", tracks, INFO, root / "annotations" / "instances_default.json")
    return root


def test_coco_rewritten_by_datumaro_keeps_every_box_on_its_frame(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    tracks = _tracks()
    root = _coco_root(tmp_path, tracks)
    out = datumaro_convert(root, "coco_instances", tmp_path / "dm", "coco_instances")
    path = out / "annotations" / "instances_default.json"
    doc = json.loads(path.read_text())
    ids = [img["id"] for img in doc["images"]]
    assert ids == sorted(ids, reverse=True)  # what the issue saw: datumaro reverses the images...
    assert not any("frame_index" in img for img in doc["images"])  # ...and drops frame_index
    with caplog.at_level(logging.INFO, logger="app.labels.formats.coco"):
        back = import_labels("coco", path, INFO)
    assert "from their file_name" in caplog.text
    assert [t.track_id for t in back] == [1, 2] and [t.label for t in back] == ["cup", "hand"]
    for orig, got in zip(tracks, back, strict=True):
        # boxes on their frames, absent and cover exact; datumaro rounds the corners to 2 decimals
        # (COORDINATE_ROUNDING_DIGITS), so x, y agree to 0.005 px and w, h to 0.01 px
        _same_to(got, orig, 0.01 + 1e-6)
        # keyframe and machine flags come back per frame: the keys are ours (the boxes between them,
        # rounded by datumaro, lie within its rounding of the interpolation and are taken as interpolated)
        assert _flags(got) == _flags(orig)
        assert [k.frame for k in got.keys] == [k.frame for k in orig.keys]
    # datumaro keeps our attributes: the keyframe, machine and cover of every annotation as we wrote them
    ours = json.loads((root / "annotations" / "instances_default.json").read_text())
    assert sorted(
        (a["image_id"], a["track_id"], sorted(a["attributes"].items())) for a in ours["annotations"]
    ) == sorted(
        (a["image_id"], a["attributes"]["track_id"], sorted(a["attributes"].items()))
        for a in doc["annotations"]
    )


def _rewrite(path: Path, edit) -> Path:
    doc = json.loads(path.read_text())
    edit(doc)
    out = path.with_name("edited.json")
    out.write_text(json.dumps(doc))
    return out


def test_coco_frame_rules(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    tracks = _tracks()
    path = export_labels("coco", tracks, INFO, tmp_path / "l.json")[0]

    def shuffled_no_names(doc: dict) -> None:  # no frame_index, file names without numbers, any order
        rng = np.random.default_rng(0)
        for img in doc["images"]:
            del img["frame_index"]
            img["file_name"] = f"image_{'abcdefghijklmnop'[img['id'] % 16]}.png"
        doc["images"] = [doc["images"][i] for i in rng.permutation(len(doc["images"]))]

    def plain_numbers(doc: dict) -> None:  # 000123.jpg, reversed
        for img in doc["images"]:
            del img["frame_index"]
            img["file_name"] = f"{img['id'] - 1:06d}.jpg"
        doc["images"].reverse()

    for edit, rule in (
        (shuffled_no_names, "id order"),
        (plain_numbers, "file_name"),
        (lambda d: None, "frame_index"),
    ):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="app.labels.formats.coco"):
            back = import_labels("coco", _rewrite(path, edit), INFO)
        assert f"from their {rule}" in caplog.text
        assert [_content(t) for t in back] == [_content(t) for t in tracks], rule


def test_coco_images_matching_no_frame_are_named(tmp_path: Path) -> None:
    path = export_labels("coco", _tracks(), INFO, tmp_path / "l.json")[0]

    def past_the_end(doc: dict) -> None:
        for img in doc["images"]:
            del img["frame_index"]
        doc["images"][5]["file_name"] = "frame_000500.jpg"

    with pytest.raises(
        LabelError,
        match=r"1 image match no frame of clip.mcap \(0..119\) by their file_name: id 6 'frame_000500.jpg' -> frame 500",
    ):
        import_labels("coco", _rewrite(path, past_the_end), INFO)

    def twice(doc: dict) -> None:
        doc["images"][3]["frame_index"] = 2

    with pytest.raises(LabelError, match="images id 3 and id 4 are both frame 2 by their frame_index"):
        import_labels("coco", _rewrite(path, twice), INFO)

    def more_images(doc: dict) -> None:  # 121 images by id order on a 120-frame recording
        for img in doc["images"]:
            del img["frame_index"]
            img["file_name"] = "x.jpg"
        doc["images"].append({"id": 999, "file_name": "x.jpg", "width": 640, "height": 480})

    with pytest.raises(LabelError, match="id 999 'x.jpg' -> frame 120"):
        import_labels("coco", _rewrite(path, more_images), INFO)


# --- GOT-10k ---------------------------------------------------------------------------------------


def _jpeg(frame: int) -> bytes:
    import cv2

    img = np.full((48, 64, 3), frame % 256, np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


def _got10k_root(tmp_path: Path) -> tuple[Path, dict[str, TrackLabels]]:
    """A GOT-10k root of two exported sequences (``ROOT/val/NAME``, ``list.txt`` written by the export)."""
    root = tmp_path / "got10k"
    tracks = _tracks()
    seqs = {"clip_a": tracks[0], "clip_b": tracks[1]}
    for name, t in seqs.items():
        export_labels("got10k", [t], INFO, root / "val" / name, images=_jpeg)
    return root, seqs


def test_got10k_export_is_a_sequence_the_official_toolkit_loads(tmp_path: Path) -> None:
    from got10k.datasets import GOT10k

    root, seqs = _got10k_root(tmp_path)
    assert (root / "val" / "list.txt").read_text() == "clip_a\nclip_b\n"
    ds = GOT10k(str(root), subset="val", return_meta=True)
    assert ds.seq_names == ["clip_a", "clip_b"]
    for name, t in seqs.items():
        img_files, anno, meta = ds[name]
        assert len(img_files) == N and Path(img_files[0]).name == "00000001.jpg"
        labels = t.frames(N)
        present = [lab is not None and not lab.absent for lab in labels]
        want = np.array(
            [lab.box_xywh if p and lab else (0, 0, 0, 0) for lab, p in zip(labels, present, strict=True)]
        )
        np.testing.assert_array_equal(anno, want)  # boxes equal frame by frame
        np.testing.assert_array_equal(meta["absence"], [0 if p else 1 for p in present])
        np.testing.assert_array_equal(
            meta["cover"], [lab.cover if p and lab else 0 for lab, p in zip(labels, present, strict=True)]
        )
        cut = [
            p and lab is not None and lab.box_xywh is not None and lab.box_xywh[0] + lab.box_xywh[2] > 640
            for lab, p in zip(labels, present, strict=True)
        ]
        np.testing.assert_array_equal(meta["cut_by_image"], cut)
        assert meta["resolution"] == "(640, 480)" and meta["anno_fps"] == "30Hz"
        assert meta["object_class"] == t.label and meta["motion_class"] == "unknown"
        assert {"major_class", "root_class", "motion_adverb"} <= meta.keys()
    # and back: the sequence folder imports to the same labels (the unlabelled head comes back absent)
    back = import_labels("got10k", root / "val" / "clip_b", INFO)[0]
    assert back.label == "hand"
    assert _content(back)[5:] == _content(seqs["clip_b"])[5:]


def test_experiment_got10k_reports_on_an_exported_root(tmp_path: Path) -> None:
    from got10k.experiments import ExperimentGOT10k

    root, seqs = _got10k_root(tmp_path)
    exp = ExperimentGOT10k(
        str(root), subset="val", result_dir=str(tmp_path / "results"), report_dir=str(tmp_path / "reports")
    )
    for name in seqs:  # the truth as a tracker's result: every counted frame scores IoU 1
        anno = exp.dataset[name][1]
        rec = tmp_path / "results" / "GOT-10k" / "truth" / name / f"{name}_001.txt"
        rec.parent.mkdir(parents=True)
        np.savetxt(rec, anno, fmt="%.4f", delimiter=",")
        np.savetxt(rec.parent / f"{name}_time.txt", np.full(N, 0.01), fmt="%.8f")  # the toolkit needs it
    perf = exp.report(["truth"])["truth"]
    assert perf["overall"]["ao"] == pytest.approx(1.0, abs=1e-9) and perf["overall"]["sr"] == 1.0
    assert perf["seq_wise"]["clip_a"]["length"] == N - 1


def test_labels_export_got10k_writes_the_frames(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from got10k.datasets import GOT10k

    from app.cli import main
    from app.labels.store import LabelStore
    from app.labels.synthetic import write_scene

    path = tmp_path / "recs" / "scene.mcap"
    truth = write_scene(path, 12, 160, 120)
    store = LabelStore(path.parent, author="ana")
    store.set_box("scene.mcap", 1, 0, tuple(truth[0]))
    store.set_box("scene.mcap", 1, 11, tuple(truth[11]))
    out = tmp_path / "root" / "val" / "scene"
    assert main(["labels", "export", str(path), "--format", "got10k", "--out", str(out)]) == 0
    assert "12 frames as" in capsys.readouterr().out
    img_files, anno, meta = GOT10k(str(tmp_path / "root"), subset="val", return_meta=True)[0]
    assert len(img_files) == len(anno) == 12 and meta["resolution"] == "(160, 120)"
    from app.recording.reader import Recording

    with Recording.open(path) as rec:  # the frames written are the recording's
        import cv2

        first = cv2.cvtColor(cv2.imread(img_files[0]), cv2.COLOR_BGR2RGB).astype(int)
        color = rec.frame(0).color
        assert color is not None and np.abs(first - color.astype(int)).mean() < 3


def test_labels_export_got10k_labels_only_writes_no_frames(tmp_path: Path) -> None:
    """Labels committed beside third-party video: the label files, no copy of the frames."""
    from app.cli import main
    from app.labels.store import LabelStore
    from app.labels.synthetic import write_scene

    path = tmp_path / "recs" / "scene.mcap"
    truth = write_scene(path, 6, 160, 120)
    LabelStore(path.parent, author="ana").set_box("scene.mcap", 1, 0, tuple(truth[0]))
    out = tmp_path / "labels"
    assert (
        main(["labels", "export", str(path), "--format", "got10k", "--out", str(out), "--labels-only"]) == 0
    )
    names = sorted(p.name for p in out.iterdir())
    assert "groundtruth.txt" in names and "absence.label" in names and "cover.label" in names
    assert not [n for n in names if n.endswith(".jpg")]


# --- every export read back by its peers -----------------------------------------------------------


def _present(tracks: list[TrackLabels]) -> dict[tuple[int, int], FrameLabel]:
    """``{(frame, track id): label}`` of every present frame."""
    return {
        (lab.frame, t.track_id): lab
        for t in tracks
        for lab in t.frames(N)
        if lab is not None and not lab.absent and lab.box_xywh is not None
    }


def test_coco_read_by_pycocotools(tmp_path: Path) -> None:
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    tracks = _tracks()
    path = export_labels("coco", tracks, INFO, tmp_path / "l.json")[0]
    coco = COCO(str(path))
    want = _present(tracks)
    got = {}
    for img_id, anns in coco.imgToAnns.items():
        frame = coco.imgs[img_id]["frame_index"]
        for a in anns:
            got[(frame, a["track_id"])] = a
    assert got.keys() == want.keys()
    for key, a in got.items():
        lab = want[key]
        assert tuple(a["bbox"]) == lab.box_xywh  # exact
        assert (a["attributes"]["cover"], a["attributes"]["keyframe"], a["attributes"]["machine"]) == (
            lab.cover, lab.keyframe, lab.machine,
        )  # fmt: skip
        assert coco.cats[a["category_id"]]["name"] == ("cup" if key[1] == 1 else "hand")
    # COCOeval of the truth against itself: AP 1.0
    dets = coco.loadRes([{**a, "score": 1.0} for a in coco.dataset["annotations"]])
    ev = COCOeval(coco, dets, "bbox")
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert ev.stats[0] == pytest.approx(1.0)


@pytest.mark.parametrize("fmt", ["coco", "cvat", "mot"])
def test_datumaro_reads_every_export(fmt: str, tmp_path: Path) -> None:
    """datumaro's own importer (coco_instances, cvat, mot_seq) finds every present box on its frame and
    track, the numbers within its float32 storage and 2-decimal rounding, and the flags the format has."""
    tracks = _tracks()
    if fmt == "coco":
        src, dm_fmt = _coco_root(tmp_path, tracks), "coco_instances"
    elif fmt == "cvat":
        src, dm_fmt = tmp_path / "cvat", "cvat"
        export_labels("cvat", tracks, INFO, src / "annotations.xml")
    else:
        src, dm_fmt = tmp_path / "mot", "mot_seq"
        export_labels("mot", tracks, INFO, src / "gt")
        (src / "img1").mkdir()
    boxes = datumaro_boxes(src, dm_fmt)
    got = {}
    for b in boxes:
        # the frame: coco's item is the file name, cvat's item carries the frame, mot's item is 1-based
        if fmt == "coco":
            frame = int(b["item"][-6:])  # frame_000123
        elif fmt == "cvat":
            frame = int(b["frame"])
        else:
            frame = int(b["item"]) - 1  # MOT's frames are 1-based
        if b["attributes"].get("outside"):  # CVAT's absent frames: datumaro keeps them as outside boxes
            assert not any(
                lab.frame == frame and not lab.absent
                for t in tracks
                if t.track_id == b["attributes"]["track_id"]
                for lab in [t.frames(N)[frame]]
                if lab
            )
            continue
        got[(frame, int(b["attributes"]["track_id"]))] = b
    want = _present(tracks)
    assert got.keys() == want.keys()
    for key, b in got.items():
        lab = want[key]
        assert lab.box_xywh is not None
        assert np.abs(np.subtract(b["bbox"], lab.box_xywh)).max() <= 0.01 + 1e-4, (key, b, lab)
        assert b["label"] == ("cup" if key[1] == 1 else "hand")
        a = b["attributes"]
        if fmt == "mot":  # MOT carries cover as visibility = cover / 8
            assert a["visibility"] == pytest.approx(lab.cover / 8)
        else:
            assert int(a["cover"]) == lab.cover and bool(a["keyframe"]) == lab.keyframe
            assert bool(a["machine"]) == lab.machine and bool(a["occluded"]) == lab.occluded


@pytest.mark.parametrize("fmt", ["cvat", "mot"])
def test_datumaro_rewrite_imports_back(fmt: str, tmp_path: Path) -> None:
    """datumaro re-exports our CVAT (as 'CVAT for images', without track ids: the tracks' labels differ
    here) and MOT files; importing its files gives our labels back frame by frame."""
    tracks = _tracks()
    if fmt == "cvat":
        export_labels("cvat", tracks, INFO, tmp_path / "src" / "annotations.xml")
        out = datumaro_convert(tmp_path / "src", "cvat", tmp_path / "dm", "cvat")
        back = import_labels("cvat", out / "annotations.xml", INFO)
    else:
        export_labels("mot", tracks, INFO, tmp_path / "src" / "gt")
        (tmp_path / "src" / "img1").mkdir()
        out = datumaro_convert(tmp_path / "src", "mot_seq", tmp_path / "dm", "mot_seq_gt")
        back = import_labels("mot", out / "gt" / "gt.txt", INFO)
    assert [(t.track_id, t.label) for t in back] == [(1, "cup"), (2, "hand")]
    for orig, got in zip(tracks, back, strict=True):
        _same_to(got, orig, 0.01 + 1e-6)
        if fmt == "cvat":  # CVAT keeps the keyframe and machine flags: our keys come back
            assert _flags(got) == _flags(orig)
            assert [k.frame for k in got.keys] == [k.frame for k in orig.keys]


def test_mot_read_by_motmetrics(tmp_path: Path) -> None:
    """The MOT convention: we write the box's top-left as given (0-based pixels), as CVAT and datumaro
    do; motmetrics' MOT loader subtracts 1 from x and y (MOT Challenge's 1-based pixels)."""
    import motmetrics as mm

    tracks = _tracks()
    gt_path = export_labels("mot", tracks, INFO, tmp_path / "gt")[0]
    df = mm.io.loadtxt(str(gt_path), fmt="mot15-2D")
    want = _present(tracks)
    assert len(df) == len(want)
    for (frame_1, tid), row in df.iterrows():
        lab = want[(int(frame_1) - 1, int(tid))]
        assert lab.box_xywh is not None
        x, y, w, h = lab.box_xywh
        assert (row["X"], row["Y"]) == (pytest.approx(x - 1), pytest.approx(y - 1))  # the loader's -1
        assert (row["Width"], row["Height"]) == (pytest.approx(w), pytest.approx(h))
        assert row["Visibility"] == pytest.approx(lab.cover / 8)
    # the truth against itself: MOTA 1, no switches
    acc = mm.utils.compare_to_groundtruth(df, df, "iou", distth=0.5)
    summary = mm.metrics.create().compute(acc, metrics=["mota", "num_switches", "num_false_positives"])
    assert summary["mota"].iloc[0] == 1.0 and summary["num_switches"].iloc[0] == 0


def _protobuf_time(obj: object) -> object:
    """Foxglove JSON's ``{"sec", "nsec"}`` times as protobuf JSON's RFC 3339 text."""
    if isinstance(obj, list):
        return [_protobuf_time(v) for v in obj]
    if isinstance(obj, dict):
        if set(obj) == {"sec", "nsec"}:
            import datetime

            t = datetime.datetime.fromtimestamp(obj["sec"], datetime.UTC)
            return t.strftime("%Y-%m-%dT%H:%M:%S") + f".{obj['nsec']:09d}Z"
        return {k: _protobuf_time(v) for k, v in obj.items()}
    return obj


def test_mcap_sidecar_read_with_foxglove_field_names(tmp_path: Path) -> None:
    """The sidecar read by the mcap reader: one message per labelled frame at the frame's time, every field
    name one of foxglove.ImageAnnotations' (the protobuf schema's), each box a 4-point LINE_LOOP."""
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from google.protobuf.json_format import ParseDict
    from mcap.reader import make_reader

    tracks = _tracks()
    path = export_labels("mcap", tracks, INFO, tmp_path / "clip.labels.mcap")[0]

    def check_names(obj: object, desc) -> None:  # type: ignore[no-untyped-def]
        if isinstance(obj, list):
            for v in obj:
                check_names(v, desc)
        elif isinstance(obj, dict) and desc.full_name == "google.protobuf.Timestamp":
            assert set(obj) == {"sec", "nsec"}  # time as Foxglove's JSON schemas spell it
        elif isinstance(obj, dict):
            fields = {f.name: f for f in desc.fields}
            assert set(obj) <= set(fields), (set(obj) - set(fields), desc.full_name)
            for k, v in obj.items():
                if fields[k].message_type is not None:
                    check_names(v, fields[k].message_type)

    want = _present(tracks)
    seen: dict[int, list[tuple[float, float, float, float]]] = {}
    with open(path, "rb") as f:
        for schema, _channel, msg in make_reader(f).iter_messages():
            assert schema is not None and schema.name == "foxglove.ImageAnnotations"
            doc = json.loads(msg.data)
            check_names(doc, ImageAnnotations.DESCRIPTOR)
            pb = ParseDict(_protobuf_time(doc), ImageAnnotations())  # and protobuf itself parses it
            frame = int(np.searchsorted(TIMES, msg.log_time))
            assert TIMES[frame] == msg.log_time
            for p in pb.points:
                xs, ys = [q.x for q in p.points], [q.y for q in p.points]
                assert p.type == 2 and len(xs) == 4  # LINE_LOOP
                seen.setdefault(frame, []).append((min(xs), min(ys), max(xs) - min(xs), max(ys) - min(ys)))
    for (frame, _tid), lab in want.items():
        assert lab.box_xywh is not None
        assert any(bool(np.allclose(b, lab.box_xywh, atol=1e-6)) for b in seen[frame]), (frame, lab)
    assert sum(len(v) for v in seen.values()) == len(want)
