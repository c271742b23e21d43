"""Every CLI command on hostile input: exit 2 and exactly one stderr line naming the file, line or
record and the problem; never a traceback, never the last-resort "internal error" line.

Tables of hostile inputs: each label format's parser (missing keys, wrong types, NaN and infinity,
negative and huge numbers, non-UTF-8, empty files, wrong line widths, boxes off the image), then every
command's arguments and files. Parser cases run twice: ``import_labels`` must raise a LabelError itself
(the parsers name the problem, not a blind catch at the top), and ``labels import`` must exit 2 with one
line and leave the database untouched. Most cases run ``main()`` in-process; a few go through the real
``handover-studio`` entry point.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.constants import META_LABELS, SCHEMA_IMAGE_ANNOTATIONS, TOPIC_ANNOTATIONS, TOPIC_COLOR
from app.labels.boxes import LabelError
from app.labels.formats import import_labels
from app.labels.io import recording_info
from app.labels.store import LabelStore
from app.labels.synthetic import write_scene

N, W, H = 8, 64, 48  # the test recording: 8 frames of 64x48
SAFETY_NET = "internal error"
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _one_parser(monkeypatch: pytest.MonkeyPatch) -> None:
    """Build the argument parser once for the module (it is most of an in-process run's time)."""
    import app.cli

    monkeypatch.setattr(app.cli, "build_parser", _PARSER)


_PARSER = functools.cache(__import__("app.cli", fromlist=["build_parser"]).build_parser)


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scene") / "scene.mcap"
    write_scene(path, N, W, H)
    return path


@pytest.fixture()
def work(scene: Path, tmp_path: Path) -> Path:
    """A fresh folder with the recording at ``recs/scene.mcap`` (its own, empty label database)."""
    (tmp_path / "recs").mkdir()
    shutil.copy(scene, tmp_path / "recs" / "scene.mcap")
    return tmp_path


def one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run the CLI; assert exit 2 and exactly one stderr line that is not the safety net; return it."""
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse exits on its own
        rc = int(e.code or 0)
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert rc == 2, f"exit {rc} for {argv}: {err}"
    assert len(lines) == 1, f"{len(lines)} stderr lines for {argv}:\n{err}"
    assert SAFETY_NET not in lines[0], lines[0]
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------------------------------
# Label files: (case id, format, {relative file: bytes}, the path given to the importer, expected text)


@dataclass(frozen=True)
class LabelCase:
    id: str
    fmt: str
    files: dict[str, bytes]
    target: str  # relative path handed to the importer
    expect: str


def _coco(
    images: object = None, annotations: object = None, categories: object = None, **top: object
) -> bytes:
    doc: dict[str, object] = {
        "images": [{"id": f + 1, "frame_index": f, "width": W, "height": H} for f in range(N)]
        if images is None
        else images,
        "annotations": [{"id": 1, "image_id": 1, "bbox": [5, 5, 10, 10], "track_id": 1}]
        if annotations is None
        else annotations,
        "categories": [{"id": 1, "name": "cup"}] if categories is None else categories,
        **top,
    }
    return json.dumps(doc).encode()


def _ann(**kw: object) -> list[object]:
    a: dict[str, object] = {"id": 1, "image_id": 1, "bbox": [5, 5, 10, 10], "track_id": 1}
    for k, v in kw.items():
        if v is _DROP:
            a.pop(k, None)
        else:
            a[k] = v
    return [a]


_DROP = object()


def _cvat(tracks: str) -> bytes:
    return f'<?xml version="1.0" encoding="utf-8"?>\n<annotations><version>1.1</version>{tracks}</annotations>'.encode()


def _box(
    frame: object = 0, xtl: object = 5, ytl: object = 5, xbr: object = 20, ybr: object = 20, **attrs: str
) -> str:
    a = {"frame": frame, "xtl": xtl, "ytl": ytl, "xbr": xbr, "ybr": ybr, "keyframe": 1, "outside": 0, **attrs}
    cover = a.pop("cover", None)
    text = " ".join(f'{k}="{v}"' for k, v in a.items() if v is not None)
    inner = "" if cover is None else f'<attribute name="cover">{cover}</attribute>'
    return f"<box {text}>{inner}</box>"


def _track(boxes: str, tid: object = 1, label: str = "cup") -> str:
    return f'<track id="{tid}" label="{label}" source="manual">{boxes}</track>'


GOOD_GT = b"5,5,10,10\n6,6,10,10\n"
MOT_OK = "1,1,5,5,10,10,1,1,1"

# fmt: off
LABEL_CASES: list[LabelCase] = [
    # GOT-10k: groundtruth.txt (+ absence.label, cover.label)
    LabelCase("got10k-empty", "got10k", {"g/groundtruth.txt": b""}, "g", "no boxes"),
    LabelCase("got10k-blank-lines", "got10k", {"g/groundtruth.txt": b"\n \n\t\n"}, "g", "no boxes"),
    LabelCase("got10k-all-absent", "got10k", {"g/groundtruth.txt": b"0,0,0,0\n" * 3}, "g", "no boxes"),
    LabelCase("got10k-all-nan", "got10k", {"g/groundtruth.txt": b"nan,nan,nan,nan\n" * 2}, "g", "no boxes"),
    LabelCase("got10k-not-utf8", "got10k", {"g/groundtruth.txt": b"5,5,10,10\n\xff\xfe\n"}, "g", "groundtruth.txt:2: the GOT-10k groundtruth.txt is not UTF-8"),
    LabelCase("got10k-3-values", "got10k", {"g/groundtruth.txt": b"1,2,3\n"}, "g", "groundtruth.txt:1: expected x,y,w,h, got 3 values"),
    LabelCase("got10k-5-values", "got10k", {"g/groundtruth.txt": b"1,2,3,4,5\n"}, "g", "got 5 values"),
    LabelCase("got10k-text", "got10k", {"g/groundtruth.txt": b"a,b,c,d\n"}, "g", "groundtruth.txt:1: not numbers"),
    LabelCase("got10k-nul-bytes", "got10k", {"g/groundtruth.txt": b"\x00\x00\x00\x00\n"}, "g", "expected x,y,w,h"),
    LabelCase("got10k-inf", "got10k", {"g/groundtruth.txt": b"inf,0,10,10\n"}, "g", "x must be finite"),
    LabelCase("got10k-one-nan", "got10k", {"g/groundtruth.txt": b"1,nan,10,10\n"}, "g", "y must be finite"),
    LabelCase("got10k-huge", "got10k", {"g/groundtruth.txt": b"1e300,0,10,10\n"}, "g", "groundtruth.txt:1: box"),
    LabelCase("got10k-negative-size", "got10k", {"g/groundtruth.txt": b"1,1,-5,10\n"}, "g", "negative size"),
    LabelCase("got10k-too-many-lines", "got10k", {"g/groundtruth.txt": b"5,5,10,10\n" * (N + 1)}, "g", f"has {N + 1} lines but the recording"),
    LabelCase("got10k-off-image", "got10k", {"g/groundtruth.txt": b"100,100,10,10\n"}, "g", f"lies outside the {W}x{H} image"),
    LabelCase("got10k-off-image-negative", "got10k", {"g/groundtruth.txt": b"-50,-50,10,10\n"}, "g", "lies outside"),
    LabelCase("got10k-absence-2", "got10k", {"g/groundtruth.txt": GOOD_GT, "g/absence.label": b"0\n2\n"}, "g", "absence.label:2: absence 2 is not 0..1"),
    LabelCase("got10k-absence-inf", "got10k", {"g/groundtruth.txt": GOOD_GT, "g/absence.label": b"0\ninf\n"}, "g", "absence.label:2: absence must be an integer"),
    LabelCase("got10k-absence-not-utf8", "got10k", {"g/groundtruth.txt": GOOD_GT, "g/absence.label": b"\xff\n0\n"}, "g", "absence.label:1"),
    LabelCase("got10k-absence-short", "got10k", {"g/groundtruth.txt": GOOD_GT, "g/absence.label": b"0\n"}, "g", "absence.label has 1 lines but groundtruth.txt has 2"),
    LabelCase("got10k-cover-9", "got10k", {"g/groundtruth.txt": GOOD_GT, "g/cover.label": b"8\n9\n"}, "g", "cover.label:2: cover 9 is not 0..8"),
    LabelCase("got10k-cover-nan", "got10k", {"g/groundtruth.txt": GOOD_GT, "g/cover.label": b"nan\n8\n"}, "g", "cover.label:1: cover must be an integer"),
    LabelCase("got10k-cover-huge", "got10k", {"g/groundtruth.txt": GOOD_GT, "g/cover.label": b"8\n" + b"9" * 30 + b"\n"}, "g", "cover.label:2: cover"),
    LabelCase("got10k-cover-fraction", "got10k", {"g/groundtruth.txt": GOOD_GT, "g/cover.label": b"8\n4.5\n"}, "g", "cover.label:2: cover must be an integer"),
    LabelCase("got10k-no-file", "got10k", {"g/other.txt": GOOD_GT}, "g", "no groundtruth.txt found"),
    # MOT: gt.txt (+ labels.txt)
    LabelCase("mot-empty", "mot", {"m/gt.txt": b""}, "m/gt.txt", "gt.txt: no boxes"),
    LabelCase("mot-5-columns", "mot", {"m/gt.txt": b"1,1,0,0,10\n"}, "m/gt.txt", "gt.txt:1: expected frame,id,x,y,w,h"),
    LabelCase("mot-11-columns", "mot", {"m/gt.txt": (MOT_OK + ",1,1\n").encode()}, "m/gt.txt", "got 11 values"),
    LabelCase("mot-nan-visibility", "mot", {"m/gt.txt": b"1,1,5,5,10,10,1,1,nan\n"}, "m/gt.txt", "gt.txt:1: visibility must be finite"),
    LabelCase("mot-inf-visibility", "mot", {"m/gt.txt": b"1,1,5,5,10,10,1,1,inf\n"}, "m/gt.txt", "visibility must be finite"),
    LabelCase("mot-inf-frame", "mot", {"m/gt.txt": b"inf,1,5,5,10,10\n"}, "m/gt.txt", "gt.txt:1: frame must be an integer"),
    LabelCase("mot-fraction-frame", "mot", {"m/gt.txt": b"1.5,1,5,5,10,10\n"}, "m/gt.txt", "frame must be an integer"),
    LabelCase("mot-frame-0", "mot", {"m/gt.txt": b"0,1,5,5,10,10\n"}, "m/gt.txt", "frame -1 is outside the recording"),
    LabelCase("mot-frame-past-end", "mot", {"m/gt.txt": b"99,1,5,5,10,10\n"}, "m/gt.txt", "frame 98 is outside"),
    LabelCase("mot-huge-id", "mot", {"m/gt.txt": b"1,1e30,5,5,10,10\n"}, "m/gt.txt", "track id"),
    LabelCase("mot-id-too-large-for-sqlite", "mot", {"m/gt.txt": b"1,99999999999999999999,5,5,10,10\n"}, "m/gt.txt", "is out of range"),
    LabelCase("mot-negative-id", "mot", {"m/gt.txt": b"1,-1,5,5,10,10\n"}, "m/gt.txt", "track id -1 is out of range"),
    LabelCase("mot-negative-width", "mot", {"m/gt.txt": b"1,1,5,5,-10,10\n"}, "m/gt.txt", "zero or negative size"),
    LabelCase("mot-nan-x", "mot", {"m/gt.txt": b"1,1,nan,5,10,10\n"}, "m/gt.txt", "x must be finite"),
    LabelCase("mot-huge-y", "mot", {"m/gt.txt": b"1,1,5,1e300,10,10\n"}, "m/gt.txt", "is not finite"),
    LabelCase("mot-nan-conf", "mot", {"m/gt.txt": b"1,1,5,5,10,10,nan\n"}, "m/gt.txt", "conf must be finite"),
    LabelCase("mot-all-ignored", "mot", {"m/gt.txt": b"1,1,5,5,10,10,0\n2,1,5,5,10,10,0\n"}, "m/gt.txt", "no boxes"),
    LabelCase("mot-nan-class", "mot", {"m/gt.txt": b"1,1,5,5,10,10,1,nan\n"}, "m/gt.txt", "class must be an integer"),
    LabelCase("mot-twice", "mot", {"m/gt.txt": f"{MOT_OK}\n{MOT_OK}\n".encode()}, "m/gt.txt", "given twice (lines 1 and 2)"),
    LabelCase("mot-text", "mot", {"m/gt.txt": b"a,b,c,d,e,f\n"}, "m/gt.txt", "frame must be an integer"),
    LabelCase("mot-not-utf8", "mot", {"m/gt.txt": b"\xc3\x28,1,5,5,10,10\n"}, "m/gt.txt", "gt.txt:1: the MOT gt.txt is not UTF-8"),
    LabelCase("mot-labels-not-utf8", "mot", {"m/gt.txt": (MOT_OK + "\n").encode(), "m/labels.txt": b"cup\n\xff\n"}, "m/gt.txt", "labels.txt:2: the MOT labels.txt is not UTF-8"),
    LabelCase("mot-labels-escape", "mot", {"m/gt.txt": (MOT_OK + "\n").encode(), "m/labels.txt": b"\x1b[31mred\n"}, "m/gt.txt", "labels.txt:1: the label name"),
    LabelCase("mot-off-image", "mot", {"m/gt.txt": b"1,1,500,500,10,10\n"}, "m/gt.txt", "lies outside"),
    LabelCase("mot-no-file", "mot", {"m/x.txt": b""}, "m", "no MOT gt.txt found"),
    # COCO JSON
    LabelCase("coco-not-json", "coco", {"c.json": b"{"}, "c.json", "c.json: not a COCO JSON file"),
    LabelCase("coco-empty", "coco", {"c.json": b""}, "c.json", "not a COCO JSON file"),
    LabelCase("coco-not-utf8", "coco", {"c.json": b'{"images": "\xff"}'}, "c.json", "c.json:1: the COCO JSON is not UTF-8"),
    LabelCase("coco-list", "coco", {"c.json": b"[]"}, "c.json", "needs 'images' and 'annotations'"),
    LabelCase("coco-int", "coco", {"c.json": b"5"}, "c.json", "needs 'images' and 'annotations'"),
    LabelCase("coco-images-int", "coco", {"c.json": _coco(images=5)}, "c.json", "'images' must be a list, got int"),
    LabelCase("coco-image-int", "coco", {"c.json": _coco(images=[5])}, "c.json", "images[0]: an image must be an object, got int"),
    LabelCase("coco-image-no-id", "coco", {"c.json": _coco(images=[{"file_name": "a.jpg"}])}, "c.json", "images[0]: the image has no 'id'"),
    LabelCase("coco-image-id-text", "coco", {"c.json": _coco(images=[{"id": "x"}])}, "c.json", "images[0]: id must be an integer"),
    LabelCase("coco-image-id-nan", "coco", {"c.json": b'{"images": [{"id": NaN}], "annotations": []}'}, "c.json", "id must be an integer"),
    LabelCase("coco-annotation-int", "coco", {"c.json": _coco(annotations=[7])}, "c.json", "annotations[0]: an annotation must be an object, got int"),
    LabelCase("coco-annotations-dict", "coco", {"c.json": _coco(annotations={"a": 1})}, "c.json", "'annotations' must be a list"),
    LabelCase("coco-no-bbox", "coco", {"c.json": _coco(annotations=_ann(bbox=_DROP))}, "c.json", "annotations[0] (id 1): the annotation has no 'bbox'"),
    LabelCase("coco-no-image-id", "coco", {"c.json": _coco(annotations=_ann(image_id=_DROP))}, "c.json", "has no 'image_id'"),
    LabelCase("coco-bbox-3", "coco", {"c.json": _coco(annotations=_ann(bbox=[1, 2, 3]))}, "c.json", "a box needs 4 numbers"),
    LabelCase("coco-bbox-text", "coco", {"c.json": _coco(annotations=_ann(bbox=["a", 1, 2, 3]))}, "c.json", "x must be a number"),
    LabelCase("coco-bbox-nan", "coco", {"c.json": _coco(annotations=_ann(bbox=[float("nan"), 1, 2, 3]))}, "c.json", "x must be finite"),
    LabelCase("coco-bbox-1e999", "coco", {"c.json": _coco(annotations=_ann()).replace(b"[5, 5, 10, 10]", b"[5, 5, 1e999, 10]")}, "c.json", "w must be finite"),
    LabelCase("coco-bbox-null", "coco", {"c.json": _coco(annotations=_ann(bbox=None))}, "c.json", "'bbox' must be a list, got NoneType"),
    LabelCase("coco-bbox-negative", "coco", {"c.json": _coco(annotations=_ann(bbox=[5, 5, -10, 10]))}, "c.json", "zero or negative size"),
    LabelCase("coco-bbox-bool", "coco", {"c.json": _coco(annotations=_ann(bbox=[True, 5, 10, 10]))}, "c.json", "x must be a number"),
    LabelCase("coco-track-id-huge", "coco", {"c.json": _coco(annotations=_ann(track_id=10**30))}, "c.json", "track id"),
    LabelCase("coco-track-id-bool", "coco", {"c.json": _coco(annotations=_ann(track_id=True))}, "c.json", "track id must be an integer"),
    LabelCase("coco-image-id-unknown", "coco", {"c.json": _coco(annotations=_ann(image_id=999))}, "c.json", "image_id 999 is not in 'images'"),
    LabelCase("coco-frame-past-end", "coco", {"c.json": _coco(images=[{"id": 1, "frame_index": 99}])}, "c.json", "match no frame of scene.mcap (0..7) by their frame_index: id 1 -> frame 99"),
    LabelCase("coco-attributes-list", "coco", {"c.json": _coco(annotations=_ann(attributes=[1, 2]))}, "c.json", "'attributes' must be an object"),
    LabelCase("coco-cover-many", "coco", {"c.json": _coco(annotations=_ann(attributes={"cover": "many"}))}, "c.json", "cover (visible eighths) must be an integer, got 'many'"),
    LabelCase("coco-cover-9", "coco", {"c.json": _coco(annotations=_ann(attributes={"cover": 9}))}, "c.json", "cover (visible eighths) 9 is out of range"),
    LabelCase("coco-categories-int", "coco", {"c.json": _coco(categories=3)}, "c.json", "'categories' must be a list"),
    LabelCase("coco-category-no-name", "coco", {"c.json": _coco(categories=[{"id": 1}])}, "c.json", "categories[0]: a category needs 'id' and 'name'"),
    LabelCase("coco-category-name-int", "coco", {"c.json": _coco(categories=[{"id": 1, "name": 5}])}, "c.json", "the label name must be text"),
    LabelCase("coco-category-id-text", "coco", {"c.json": _coco(annotations=_ann(category_id="x"))}, "c.json", "category_id must be an integer"),
    LabelCase("coco-no-annotations", "coco", {"c.json": _coco(annotations=[])}, "c.json", "no boxes"),
    LabelCase("coco-deep-nesting", "coco", {"c.json": b"[" * 100_000 + b"]" * 100_000}, "c.json", "not a COCO JSON file"),
    LabelCase("coco-5000-digits", "coco", {"c.json": b'{"images": [], "annotations": [], "x": ' + b"9" * 5000 + b"}"}, "c.json", "not a COCO JSON file"),
    LabelCase("coco-off-image", "coco", {"c.json": _coco(annotations=_ann(bbox=[200, 200, 10, 10]))}, "c.json", "lies outside"),
    LabelCase("coco-folder", "coco", {"c.json/x": b""}, "c.json", "cannot read the COCO JSON"),
    # CVAT for video 1.1 XML
    LabelCase("cvat-not-xml", "cvat", {"c.xml": b"<nope"}, "c.xml", "c.xml: not a CVAT XML file"),
    LabelCase("cvat-empty", "cvat", {"c.xml": b""}, "c.xml", "not a CVAT XML file"),
    LabelCase("cvat-not-utf8", "cvat", {"c.xml": _cvat(_track(_box())).replace(b"cup", b"c\xffp")}, "c.xml", "not a CVAT XML file"),
    LabelCase("cvat-root", "cvat", {"c.xml": b"<foo/>"}, "c.xml", "root element is <foo>"),
    LabelCase("cvat-encoding-nan", "cvat", {"c.xml": b'<?xml version="1.0" encoding="nan"?><annotations/>'}, "c.xml", "not a CVAT XML file: its encoding cannot be read (unknown encoding: nan)"),
    LabelCase("cvat-encoding-rot13", "cvat", {"c.xml": b'<?xml version="1.0" encoding="rot13"?><annotations/>'}, "c.xml", "its encoding cannot be read"),
    LabelCase("cvat-encoding-utf-32", "cvat", {"c.xml": b'<?xml version="1.0" encoding="utf-32"?><annotations/>'}, "c.xml", "its encoding cannot be read"),
    LabelCase("cvat-encoding-idna", "cvat", {"c.xml": b'<?xml version="1.0" encoding="idna"?><annotations/>'}, "c.xml", "its encoding cannot be read"),
    LabelCase("cvat-images-export", "cvat", {"c.xml": b"<annotations><image id='0'/></annotations>"}, "c.xml", "CVAT for images file whose <image>s hold no <box>"),
    LabelCase("cvat-no-tracks", "cvat", {"c.xml": _cvat("")}, "c.xml", "no boxes"),
    LabelCase("cvat-only-outside", "cvat", {"c.xml": _cvat(_track(_box(outside="1")))}, "c.xml", "no boxes"),
    LabelCase("cvat-track-id-text", "cvat", {"c.xml": _cvat(_track(_box(), tid="x"))}, "c.xml", "track id must be an integer"),
    LabelCase("cvat-track-id-huge", "cvat", {"c.xml": _cvat(_track(_box(), tid=10**20))}, "c.xml", "is out of range"),
    LabelCase("cvat-track-twice", "cvat", {"c.xml": _cvat(_track(_box()) + _track(_box()))}, "c.xml", "track id 1 appears twice"),
    LabelCase("cvat-no-frame", "cvat", {"c.xml": _cvat(_track(_box(frame=None)))}, "c.xml", "track 1 box: no frame attribute"),
    LabelCase("cvat-frame-text", "cvat", {"c.xml": _cvat(_track(_box(frame="x")))}, "c.xml", "frame must be an integer"),
    LabelCase("cvat-frame-past-end", "cvat", {"c.xml": _cvat(_track(_box(frame=99)))}, "c.xml", "frame 99 is outside"),
    LabelCase("cvat-cover-many", "cvat", {"c.xml": _cvat(_track(_box(cover="many")))}, "c.xml", "track 1 frame 0: cover (visible eighths) must be an integer, got 'many'"),
    LabelCase("cvat-cover-9", "cvat", {"c.xml": _cvat(_track(_box(cover="9")))}, "c.xml", "9 is out of range"),
    LabelCase("cvat-xtl-nan", "cvat", {"c.xml": _cvat(_track(_box(xtl="nan")))}, "c.xml", "xtl must be finite"),
    LabelCase("cvat-no-ybr", "cvat", {"c.xml": _cvat(_track(_box(ybr=None)))}, "c.xml", "no ybr attribute"),
    LabelCase("cvat-inverted", "cvat", {"c.xml": _cvat(_track(_box(xtl=30, xbr=10)))}, "c.xml", "zero or negative size"),
    LabelCase("cvat-off-image", "cvat", {"c.xml": _cvat(_track(_box(xtl=100, xbr=120)))}, "c.xml", "lies outside"),
    LabelCase("cvat-label-escape", "cvat", {"c.xml": _cvat(_track(_box(), label="&#x202E;gpj.exe"))}, "c.xml", "the label name"),
    LabelCase("cvat-billion-laughs", "cvat", {"c.xml": b'<?xml version="1.0"?><!DOCTYPE a [<!ENTITY a "aaaaaaaaaa">' + b"".join(f'<!ENTITY a{i} "{("&a" + str(i - 1) + ";") * 10 if i else "&a;" * 10}">'.encode() for i in range(9)) + b"]><annotations><track id='1' label='&a8;'/></annotations>"}, "c.xml", "not a CVAT XML file"),
    LabelCase("cvat-external-entity", "cvat", {"c.xml": b'<?xml version="1.0"?><!DOCTYPE a [<!ENTITY x SYSTEM "file:///etc/passwd">]><annotations><track id="1" label="&x;"/></annotations>'}, "c.xml", "c.xml"),
]
# fmt: on


def _sidecar(
    path: Path,
    *,
    tracks: object | None = None,
    messages: list[bytes] | None = None,
    raw_meta: str | None = None,
) -> bytes:
    """An MCAP sidecar with a META_LABELS metadata record (``tracks`` JSON) and/or annotation messages."""
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        if messages is not None:
            sid = w.register_schema(SCHEMA_IMAGE_ANNOTATIONS, "jsonschema", b"{}")
            cid = w.register_channel(TOPIC_ANNOTATIONS, "json", sid)
            for i, m in enumerate(messages):
                w.add_message(cid, log_time=i, data=m, publish_time=i, sequence=i)
        if tracks is not None or raw_meta is not None:
            w.add_metadata(META_LABELS, {"tracks": raw_meta if raw_meta is not None else json.dumps(tracks)})
        w.finish()
    data = path.read_bytes()
    path.unlink()
    return data


def _sidecar_track(keys: object, tid: object = 1, label: object = "cup") -> list[object]:
    return [{"track_id": tid, "label": label, "keys": keys}]


def _loop(x: object = 5, text: str = "#1 cup 8/8") -> bytes:
    pts = [{"x": x, "y": 5}, {"x": 20, "y": 5}, {"x": 20, "y": 20}, {"x": x, "y": 20}]
    return json.dumps({"points": [{"points": pts}], "texts": [{"text": text}]}).encode()


def _mcap_cases(tmp: Path) -> list[LabelCase]:
    ok_key = [0, [5, 5, 10, 10], False, 8, False]
    good = _sidecar(tmp / "g.mcap", tracks=_sidecar_track([ok_key]))
    # fmt: off
    return [
        LabelCase("mcap-text-file", "mcap", {"s.mcap": b"hello, not an mcap"}, "s.mcap", "s.mcap: not a readable MCAP label sidecar"),
        LabelCase("mcap-empty", "mcap", {"s.mcap": b""}, "s.mcap", "not a readable MCAP label sidecar"),
        LabelCase("mcap-truncated", "mcap", {"s.mcap": good[: len(good) // 2]}, "s.mcap", "s.mcap"),
        LabelCase("mcap-magic-only", "mcap", {"s.mcap": good[:8]}, "s.mcap", "not a readable MCAP label sidecar"),
        LabelCase("mcap-tracks-not-json", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", raw_meta="{nope")}, "s.mcap", "'tracks' is not JSON"),
        LabelCase("mcap-tracks-dict", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks={"a": 1})}, "s.mcap", "'tracks' must be a list"),
        LabelCase("mcap-track-int", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=[3])}, "s.mcap", "tracks[0]: a track must be an object"),
        LabelCase("mcap-track-no-keys", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=[{"track_id": 1}])}, "s.mcap", "needs 'track_id' and 'keys'"),
        LabelCase("mcap-key-arity", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([[0, [5, 5, 10, 10]]]))}, "s.mcap", "keys[0]: a key is [frame"),
        LabelCase("mcap-key-past-end", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([[99, [5, 5, 10, 10], False, 8, False]]))}, "s.mcap", "frame 99 is outside"),
        LabelCase("mcap-key-cover-9", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([[0, [5, 5, 10, 10], False, 9, False]]))}, "s.mcap", "9 is out of range"),
        LabelCase("mcap-key-absent-text", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([[0, [5, 5, 10, 10], "yes", 8, False]]))}, "s.mcap", "absent must be true or false"),
        LabelCase("mcap-key-box-nan", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", raw_meta='[{"track_id": 1, "label": "cup", "keys": [[0, [NaN, 5, 10, 10], false, 8, false]]}]')}, "s.mcap", "x must be finite"),
        LabelCase("mcap-key-twice", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([ok_key, ok_key]))}, "s.mcap", "frame 0 has two keys"),
        LabelCase("mcap-track-id-huge", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([ok_key], tid=2**63))}, "s.mcap", "is out of range"),
        LabelCase("mcap-label-int", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([ok_key], label=5))}, "s.mcap", "the label name must be text"),
        LabelCase("mcap-only-absent", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([[0, None, True, 0, False]]))}, "s.mcap", "no boxes"),
        LabelCase("mcap-key-off-image", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", tracks=_sidecar_track([[0, [300, 300, 10, 10], False, 8, False]]))}, "s.mcap", "lies outside"),
        LabelCase("mcap-message-not-json", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", messages=[b"{nope"])}, "s.mcap", f"[topic {TOPIC_ANNOTATIONS}] message 0: not JSON"),
        LabelCase("mcap-message-not-utf8", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", messages=[b"\xff\xfe"])}, "s.mcap", "message 0: not JSON"),
        LabelCase("mcap-point-no-x", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", messages=[_loop(x=None)])}, "s.mcap", "points[0]: x must be a number"),
        LabelCase("mcap-points-int", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", messages=[b'{"points": 5, "texts": []}'])}, "s.mcap", "'points' must be a list"),
        LabelCase("mcap-text-bad-id", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", messages=[_loop(text="#abc cup 8/8")])}, "s.mcap", "track id must be an integer"),
        LabelCase("mcap-text-cover-many", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", messages=[_loop(text="#1 cup many/8")])}, "s.mcap", "cover (visible eighths) must be an integer"),
        LabelCase("mcap-nothing", "mcap", {"s.mcap": _sidecar(tmp / "a.mcap", messages=[])}, "s.mcap", "no /"),
    ]
    # fmt: on


def _write_files(root: Path, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)


def _mcap_cases_for_ids() -> list[LabelCase]:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        return _mcap_cases(Path(d))


ALL_LABEL_CASES = LABEL_CASES + _mcap_cases_for_ids()


@pytest.mark.parametrize("case", ALL_LABEL_CASES, ids=[c.id for c in ALL_LABEL_CASES])
def test_label_parsers_name_the_problem(
    case: LabelCase, work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _write_files(work / "in", case.files)
    target = work / "in" / case.target
    rec = work / "recs" / "scene.mcap"
    info = recording_info(rec)
    assert (info.n_frames, info.width, info.height) == (N, W, H)
    # the parser itself raises a LabelError naming the problem
    with pytest.raises(LabelError) as raised:
        import_labels(case.fmt, target, info)
    assert case.expect in str(raised.value)
    # and the command prints it as one line, exit 2, and writes nothing
    line = one_line_error(["labels", "import", str(rec), "--format", case.fmt, str(target)], capsys)
    assert line.startswith("handover-studio labels import: error: ")
    assert case.expect in line
    assert "\x1b" not in line  # a terminal escape from a file is shown escaped, never sent raw
    assert LabelStore(rec.parent).tracks("scene.mcap") == []


# --------------------------------------------------------------------------------------------------
# Commands: (case id, argv builder, expected text). Builders get the work folder and make the files.


def _rec(w: Path) -> str:
    return str(w / "recs" / "scene.mcap")


def _file(w: Path, name: str, data: bytes) -> str:
    p = w / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(data)
    return str(p)


def _dir(w: Path, name: str) -> str:
    (w / name).mkdir(parents=True, exist_ok=True)
    return str(w / name)


def _pred(w: Path, data: bytes) -> str:
    """``--pred m=DIR`` with ``DIR/scene.txt`` holding ``data``."""
    return f"m={Path(_file(w, 'p/scene.txt', data)).parent}"


def _labelled(w: Path) -> str:
    store = LabelStore(w / "recs")
    store.set_box("scene.mcap", 1, 0, (5.0, 5.0, 10.0, 10.0))
    store.close()
    return _rec(w)


def _no_colour_recording(w: Path) -> str:
    """A recording with joints only: no colour topic, so no frame at all."""
    from app.recording.writer import RecordingWriter
    from pipelines.common.types import JointState

    path = w / "nocolour.mcap"
    with RecordingWriter(path) as wr:
        for i in range(3):
            wr.write_joint_state("/joint_states", i * 10**8, JointState(("a",), np.array([0.1 * i])))
    return str(path)


def _broken_colour_recording(w: Path, n: int = 4, broken: tuple[int, ...] | None = None) -> str:
    """``n`` JPEG colour frames; those in ``broken`` (default: all) hold bytes no decoder can read."""
    from app.recording.writer import RecordingWriter

    path = w / "broken.mcap"
    img = np.full((H, W, 3), 120, np.uint8)
    img[10:30, 10:30] = 250
    with RecordingWriter(path) as wr:
        for i in range(n):
            if broken is None or i in broken:
                wr.write_compressed_image(TOPIC_COLOR, i * 33_333_333, b"\xff\xd8not a jpeg", format="jpeg")
            else:
                wr.write_compressed_image(TOPIC_COLOR, i * 33_333_333, img)
    return str(path)


TRACK_FAST = ["--detector", "none", "--keypoints", "none", "--matcher", "ncc"]


@dataclass(frozen=True)
class CommandCase:
    id: str
    argv: Callable[[Path], list[str]]
    expect: str


# fmt: off
COMMAND_CASES: list[CommandCase] = [
    # usage errors are one line too
    CommandCase("no-such-command", lambda w: ["frobnicate"], "invalid choice: 'frobnicate'"),
    CommandCase("missing-argument", lambda w: ["track", _rec(w)], "the following arguments are required: --out"),
    CommandCase("int-not-a-number", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--max-frames", "abc"], "argument --max-frames: must be a positive integer, got 'abc'"),
    # labels
    CommandCase("labels-import-no-recording", lambda w: ["labels", "import", str(w / "none.mcap"), "--format", "mot", str(w / "gt.txt")], "none.mcap"),
    CommandCase("labels-import-recording-is-text", lambda w: ["labels", "import", _file(w, "recs/t.mcap", b"hello"), "--format", "mot", str(w / "gt.txt")], "t.mcap"),
    CommandCase("labels-import-file-missing", lambda w: ["labels", "import", _rec(w), "--format", "cvat", str(w / "missing.xml")], "cvat labels"),
    CommandCase("labels-import-bad-format", lambda w: ["labels", "import", _rec(w), "--format", "yolo", "x"], "argument --format: invalid choice: 'yolo'"),
    CommandCase("labels-import-empty-over-keys", lambda w: [_labelled(w) and "labels", "import", _rec(w), "--format", "got10k", _file(w, "g/groundtruth.txt", b"")], "groundtruth.txt: no boxes in it"),
    CommandCase("labels-import-would-replace", lambda w: [_labelled(w) and "labels", "import", _rec(w), "--format", "got10k", _file(w, "g/groundtruth.txt", b"6,6,10,10\n")], "pass --replace"),
    CommandCase("labels-export-nothing", lambda w: ["labels", "export", _rec(w), "--format", "mot", "--out", str(w / "x")], "no labels for scene.mcap"),
    CommandCase("labels-export-under-a-file", lambda w: [_labelled(w) and "labels", "export", _rec(w), "--format", "coco", "--out", _file(w, "f.txt", b"x") + "/sub/c.json"], "cannot write the coco labels"),
    CommandCase("labels-export-folder-is-file", lambda w: [_labelled(w) and "labels", "export", _rec(w), "--format", "got10k", "--out", _file(w, "f.txt", b"x")], "cannot write the got10k labels"),
    CommandCase("labels-export-no-such-track", lambda w: [_labelled(w) and "labels", "export", _rec(w), "--format", "got10k", "--out", str(w / "g"), "--track", "5"], "no track 5"),
    CommandCase("labels-export-track-not-got10k", lambda w: [_labelled(w) and "labels", "export", _rec(w), "--format", "coco", "--out", str(w / "c.json"), "--track", "1"], "--track picks the one track of a got10k export"),
    CommandCase("labels-export-negative-track", lambda w: ["labels", "export", _rec(w), "--format", "got10k", "--out", str(w / "g"), "--track", "-1"], "argument --track: must be a track id"),
    CommandCase("labels-propagate-huge-track", lambda w: ["labels", "propagate", _rec(w), "--track", "99999999999999999999", "--from", "0", "--to", "3"], "argument --track: must be a track id"),
    CommandCase("labels-propagate-negative-frame", lambda w: ["labels", "propagate", _rec(w), "--from", "-1", "--to", "3"], "argument --from: must be a frame number"),
    CommandCase("labels-propagate-past-end", lambda w: [_labelled(w) and "labels", "propagate", _rec(w), "--from", "0", "--to", "99"], "99"),
    CommandCase("labels-propagate-no-box", lambda w: ["labels", "propagate", _rec(w), "--from", "0", "--to", "3"], "frame 0"),
    CommandCase("labels-show-no-recording", lambda w: ["labels", "show", str(w / "none.mcap")], "none.mcap"),
    CommandCase("labels-set-past-end", lambda w: ["labels", "set", _rec(w), "--frame", str(N), "--box", "1,1,5,5"], f"--frame {N}: "),
    CommandCase("labels-set-box-nan", lambda w: ["labels", "set", _rec(w), "--frame", "0", "--box", "nan,1,5,5"], "--box must be x,y,w,h finite numbers"),
    CommandCase("labels-set-box-words", lambda w: ["labels", "set", _rec(w), "--frame", "0", "--box", "a,b"], "--box must be x,y,w,h numbers"),
    CommandCase("labels-set-box-off-image", lambda w: ["labels", "set", _rec(w), "--frame", "0", "--box", "500,500,5,5"], f"lies outside the {W}x{H} image"),
    CommandCase("labels-set-box-and-absent", lambda w: ["labels", "set", _rec(w), "--frame", "0", "--box", "1,1,5,5", "--absent"], "not allowed with argument"),
    CommandCase("labels-set-cover-9", lambda w: ["labels", "set", _rec(w), "--frame", "0", "--box", "1,1,5,5", "--cover", "9"], "argument --cover: must be visible eighths"),
    CommandCase("labels-set-absent-cover", lambda w: ["labels", "set", _rec(w), "--frame", "0", "--absent", "--cover", "3"], "an absent frame has no box"),
    CommandCase("labels-accept-bad-span", lambda w: ["labels", "accept", _rec(w), "--frames", "9-2"], "--frames must be A-B with 0 <= A <= B"),
    CommandCase("labels-accept-words", lambda w: ["labels", "accept", _rec(w), "--frames", "x"], "--frames must be A-B frame numbers"),
    # info, convert
    CommandCase("info-missing", lambda w: ["info", str(w / "none.mcap")], "none.mcap"),
    CommandCase("info-empty-file", lambda w: ["info", _file(w, "e.mcap", b"")], "e.mcap"),
    CommandCase("info-text-file", lambda w: ["info", _file(w, "t.mcap", b"hello world, not an mcap at all")], "t.mcap"),
    CommandCase("info-folder", lambda w: ["info", str(w)], "{w}"),
    CommandCase("info-bad-role", lambda w: ["info", _rec(w), "--role", "colour"], "--role needs ROLE=TOPIC"),
    CommandCase("convert-missing", lambda w: ["convert", str(w / "none.bag"), "--out", str(w / "o.mcap")], "none.bag: no such file"),
    CommandCase("convert-garbage-bag", lambda w: ["convert", _file(w, "g.bag", b"#ROSBAG V2.0\ngarbage"), "--out", str(w / "o.mcap")], "g.bag: cannot read as a ROS bag"),
    CommandCase("convert-empty-folder", lambda w: ["convert", _dir(w, "emptybag"), "--out", str(w / "o.mcap")], "emptybag"),
    # track
    CommandCase("track-garbage-recording", lambda w: ["track", _file(w, "g.mcap", b"\x89MCAP0\r\n" + b"\x00" * 64), "--out", str(w / "o")], "g.mcap"),
    CommandCase("track-init-box-nan", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--init-box", "nan,1,10,10", *TRACK_FAST], "--init-box must be x,y,w,h finite numbers"),
    CommandCase("track-init-box-inf", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--init-box", "1,1,1e400,10", *TRACK_FAST], "--init-box must be x,y,w,h finite numbers"),
    CommandCase("track-init-box-off-image", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--init-box", "500,500,10,10", *TRACK_FAST], f"lies outside the {W}x{H} image"),
    CommandCase("track-init-box-zero", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--init-box", "1,1,0,10", *TRACK_FAST], "w, h > 0"),
    CommandCase("track-max-frames-0", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--max-frames", "0"], "argument --max-frames: must be a positive integer"),
    CommandCase("track-siamese-period-0", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--siamese-period", "0"], "argument --siamese-period"),
    CommandCase("track-gt-text", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--gt", _file(w, "b.txt", b"hello\n"), *TRACK_FAST], "b.txt:1: expected x,y,w,h"),
    CommandCase("track-gt-not-utf8", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--gt", _file(w, "b.txt", b"1,1,5,5\n\xff\n"), *TRACK_FAST], "b.txt:2: the --gt box file is not UTF-8"),
    CommandCase("track-gt-3-columns", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--gt", _file(w, "b.txt", b"1,1,5\n"), *TRACK_FAST], "got 3 values"),
    CommandCase("track-gt-inf", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--gt", _file(w, "b.txt", b"1,1,inf,5\n"), *TRACK_FAST], "infinite or huge"),
    CommandCase("track-gt-count", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--gt", _file(w, "b.txt", b"1,1,5,5\n"), *TRACK_FAST], f"has 1 boxes, the recording has {N} frames"),
    CommandCase("track-gt-folder-garbage", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--gt", str(Path(_file(w, "gf/groundtruth.txt", b"a,b\n")).parent), *TRACK_FAST], "groundtruth.txt:1: expected x,y,w,h"),
    CommandCase("track-gt-absence-garbage", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--gt", _file(w, "gf/groundtruth.txt", b"1,1,5,5\n" * N) and _file(w, "gf/absence.label", b"x\n") and str(w / "gf"), *TRACK_FAST], "absence.label:1: absence must be an integer"),
    CommandCase("track-out-is-a-file", lambda w: ["track", _rec(w), "--out", _file(w, "o.txt", b"x"), *TRACK_FAST], "a file is there"),
    CommandCase("track-no-colour-topic", lambda w: ["track", _no_colour_recording(w), "--out", str(w / "o"), *TRACK_FAST], "no frame could be used: none of its 3 frames has a decodable colour image"),
    CommandCase("track-bad-set", lambda w: ["track", _rec(w), "--out", str(w / "o"), "--set", "nope=1"], "--set nope"),
    # pose, train-pose, eval pose
    CommandCase("pose-every-0", lambda w: ["pose", _rec(w), "--out", str(w / "o"), "--every", "0"], "argument --every: must be a positive integer"),
    CommandCase("pose-missing", lambda w: ["pose", str(w / "none.mcap"), "--out", str(w / "o"), "--keypoints", "topic"], "none.mcap"),
    CommandCase("pose-model-garbage", lambda w: ["pose", _rec(w), "--out", str(w / "o"), "--model", _file(w, "m.pt", b"not a model"), "--keypoints", "topic"], "m.pt"),
    CommandCase("pose-no-colour-topic", lambda w: ["pose", _no_colour_recording(w), "--out", str(w / "o"), "--keypoints", "topic"], "no frame could be used: none of its 3 frames"),
    CommandCase("pose-tolerance-nan", lambda w: ["pose", _rec(w), "--out", str(w / "o"), "--tolerance", "nan"], "argument --tolerance: must be a positive finite number"),
    CommandCase("train-pose-epochs-0", lambda w: ["train-pose", "--train", str(w), "--out", str(w / "m.pt"), "--epochs", "0"], "argument --epochs"),
    CommandCase("train-pose-lr-nan", lambda w: ["train-pose", "--train", str(w), "--out", str(w / "m.pt"), "--lr", "nan"], "argument --lr"),
    CommandCase("train-pose-batch-negative", lambda w: ["train-pose", "--train", str(w), "--out", str(w / "m.pt"), "--batch-size", "-3"], "argument --batch-size"),
    CommandCase("train-pose-dropout-1", lambda w: ["train-pose", "--train", str(w), "--out", str(w / "m.pt"), "--dropout", "1.5"], "argument --dropout"),
    CommandCase("train-pose-empty-folder", lambda w: ["train-pose", "--train", _dir(w, "empty"), "--out", str(w / "m.pt")], "folder holds no .mcap recordings"),
    CommandCase("train-pose-blocks", lambda w: ["train-pose", "--train", str(w), "--out", str(w / "m.pt"), "--descriptor-blocks", "a,b"], "--descriptor-blocks"),
    CommandCase("eval-pose-stride-0", lambda w: ["eval", "pose", _rec(w), "--stride", "0"], "argument --stride"),
    # scores
    CommandCase("scores-add-nan", lambda w: ["scores", "add", _rec(w), "--rater", "ana", "--height", "nan"], "argument --height: must be a finite number"),
    CommandCase("scores-add-2", lambda w: ["scores", "add", _rec(w), "--rater", "ana", "--height", "2"], "height score 2.0 must be one of 0, 0.25"),
    CommandCase("scores-add-span-text", lambda w: ["scores", "add", _rec(w), "--rater", "ana", "--span", "a:b"], "--span needs START:END"),
    CommandCase("scores-add-span-huge", lambda w: ["scores", "add", _rec(w), "--rater", "ana", "--span", "0:99999999999999999999"], "--span needs START:END"),
    CommandCase("scores-add-span-reversed", lambda w: ["scores", "add", _rec(w), "--rater", "ana", "--span", "5:2"], "is empty"),
    CommandCase("scores-add-no-rater", lambda w: ["scores", "add", _rec(w), "--rater", " "], "needs the rater's name"),
    CommandCase("scores-export-under-a-file", lambda w: ["scores", "export", str(w / "recs"), "--out", _file(w, "f.txt", b"x") + "/s.csv"], "cannot write"),
    # eval tracking
    CommandCase("eval-tracking-nothing", lambda w: ["eval", "tracking", _rec(w)], "give tracker results with --pred"),
    CommandCase("eval-tracking-pred-no-eq", lambda w: ["eval", "tracking", _rec(w), "--pred", "x"], "--pred needs METHOD=DIR"),
    CommandCase("eval-tracking-pred-missing", lambda w: [_labelled(w) and "eval", "tracking", _rec(w), "--pred", f"m={w}"], "tracker results"),
    CommandCase("eval-tracking-pred-garbage", lambda w: [_labelled(w) and "eval", "tracking", _rec(w), "--pred", _pred(w, b"1,2\n")], "scene.txt:1: expected x,y,w,h"),
    CommandCase("eval-tracking-pred-not-utf8", lambda w: [_labelled(w) and "eval", "tracking", _rec(w), "--pred", _pred(w, b"\xff\n")], "scene.txt:1: the tracker results file is not UTF-8"),
    CommandCase("eval-tracking-pred-count", lambda w: [_labelled(w) and "eval", "tracking", _rec(w), "--pred", _pred(w, b"1,1,5,5\n")], "has 1 boxes"),
    CommandCase("eval-tracking-no-gt", lambda w: ["eval", "tracking", _rec(w), "--pred", _pred(w, b"1,1,5,5\n" * N)], "no ground truth"),
    # robots, generate, contact-sheet
    CommandCase("robots-unknown", lambda w: ["robots", "no-such-robot"], "no-such-robot"),
    CommandCase("robots-garbage-toml", lambda w: ["robots", _file(w, "r.toml", b"name = [unclosed\n")], "r.toml"),
    CommandCase("robots-toml-not-utf8", lambda w: ["robots", _file(w, "r.toml", b'name = "\xff"\n')], "r.toml"),
    CommandCase("generate-seconds-nan", lambda w: ["generate", "approach", "--out", str(w / "a.mcap"), "--seconds", "nan"], "argument --seconds"),
    CommandCase("generate-seconds-negative", lambda w: ["generate", "approach", "--out", str(w / "a.mcap"), "--seconds", "-1"], "argument --seconds"),
    CommandCase("generate-fps-0", lambda w: ["generate", "approach", "--out", str(w / "a.mcap"), "--fps", "0"], "argument --fps"),
    CommandCase("generate-width-negative", lambda w: ["generate", "approach", "--out", str(w / "a.mcap"), "--width", "-5"], "argument --width"),
    CommandCase("generate-width-huge", lambda w: ["generate", "approach", "--out", str(w / "a.mcap"), "--width", "100000"], "argument --width"),
    CommandCase("generate-grid-participants-0", lambda w: ["generate", "grid", "--out", str(w / "g"), "--participants", "0"], "argument --participants"),
    CommandCase("generate-grid-frames-negative", lambda w: ["generate", "grid", "--out", str(w / "g"), "--frames", "-1"], "argument --frames"),
    CommandCase("generate-out-under-a-file", lambda w: ["generate", "approach", "--seconds", "0.1", "--width", "32", "--height", "24", "--out", _file(w, "f.txt", b"x") + "/a.mcap"], "f.txt/a.gt: Not a directory"),
    CommandCase("contact-sheet-columns-0", lambda w: ["contact-sheet", "--out", str(w / "s.png"), "--columns", "0"], "argument --columns"),
    CommandCase("contact-sheet-not-an-image", lambda w: ["contact-sheet", "--out", str(w / "s.txt")], "the sheet is a .png"),
    # serve and the benchmarks: a bad number is refused at parse time, before anything is bound or generated
    CommandCase("serve-port-negative", lambda w: ["serve", "--recordings", str(w / "recs"), "--port", "-1"], "argument --port: must be a port in 0..65535"),
    CommandCase("serve-port-huge", lambda w: ["serve", "--recordings", str(w / "recs"), "--port", "99999"], "argument --port"),
    CommandCase("serve-cache-negative", lambda w: ["serve", "--recordings", str(w / "recs"), "--result-cache-mb", "-5"], "argument --result-cache-mb"),
    CommandCase("bench-dashboard-play-nan", lambda w: ["bench-dashboard", "--recording", str(w / "b.mcap"), "--play-s", "nan"], "argument --play-s"),
    CommandCase("bench-dashboard-seeks-negative", lambda w: ["bench-dashboard", "--recording", str(w / "b.mcap"), "--seeks", "-3"], "argument --seeks"),
    CommandCase("bench-dashboard-port-0", lambda w: ["bench-dashboard", "--recording", str(w / "b.mcap"), "--port", "0"], "argument --port"),
    CommandCase("bench-recording-size-nan", lambda w: ["bench-recording", "--dir", str(w), "--size-gb", "nan"], "argument --size-gb"),
    CommandCase("bench-recording-size-negative", lambda w: ["bench-recording", "--dir", str(w), "--size-gb", "-1"], "argument --size-gb"),
    CommandCase("bench-pose-seed-negative", lambda w: ["bench-pose", "--grid", str(w / "g"), "--seed", "-1"], "argument --seed"),
    CommandCase("bench-pose-participants-zero", lambda w: ["bench-pose", "--grid", str(w / "g"), "--participants", "0"], "argument --participants"),
    CommandCase("train-pose-seed-nan", lambda w: ["train-pose", "--train", str(w), "--out", str(w / "m.pt"), "--seed", "nan"], "argument --seed"),
    CommandCase("bench-recording-seeks-negative", lambda w: ["bench-recording", "--dir", str(w), "--seeks", "-1"], "argument --seeks"),
    CommandCase("bench-recording-seed-negative", lambda w: ["bench-recording", "--dir", str(w), "--seed", "-1"], "argument --seed"),
    CommandCase("bench-generate-frames-0", lambda w: ["bench-generate", "--frames", "0"], "argument --frames"),
    CommandCase("bench-geometry-targets-negative", lambda w: ["bench-geometry", "--targets", "-1"], "argument --targets"),
    CommandCase("bench-labels-frames-0", lambda w: ["bench-labels", "--frames", "0"], "argument --frames"),
    CommandCase("bench-labels-width-negative", lambda w: ["bench-labels", "--width", "-5"], "argument --width"),
    CommandCase("bench-tracking-seconds-nan", lambda w: ["bench-tracking", "--seconds", "nan"], "argument --seconds"),
    CommandCase("bench-tracking-max-frames-negative", lambda w: ["bench-tracking", "--max-frames", "-1"], "argument --max-frames"),
]
# fmt: on


@pytest.mark.parametrize("case", COMMAND_CASES, ids=[c.id for c in COMMAND_CASES])
def test_commands_refuse_bad_input_in_one_line(
    case: CommandCase, work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = case.argv(work)
    line = one_line_error(argv, capsys)
    assert case.expect.format(w=work) in line, line


def test_the_safety_net_is_one_line_naming_the_command(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bug (an exception no code path expected) still ends in one line and exit 2, with its type."""
    from robots.profiles import PROFILES

    def boom() -> dict[str, str]:
        raise ZeroDivisionError("division by zero\nsecond line")

    monkeypatch.setattr(PROFILES, "describe", boom)
    capsys.readouterr()
    assert main(["robots"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines == [
        "handover-studio robots: internal error (a bug): ZeroDivisionError: division by zero / second line"
    ]


# --------------------------------------------------------------------------------------------------
# What a good run does: imports count and need --replace; outputs appear whole or not at all.


def test_labels_import_counts_and_needs_replace(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _rec(work)
    gt1 = _file(work, "a/groundtruth.txt", b"5,5,10,10\n" * 4)
    capsys.readouterr()
    assert main(["labels", "import", rec, "--format", "got10k", gt1]) == 0
    out = capsys.readouterr().out
    # four lines of one box: keys at 0 and 3 (the run's ends), absent from 4 (the file ends there)
    assert "track 1 (object): 3 keys: 3 added, 0 replaced, 0 removed, 0 unchanged" in out
    assert "3 keys added, 0 replaced, 0 removed" in out
    # the same file again changes nothing and needs no --replace
    assert main(["labels", "import", rec, "--format", "got10k", gt1]) == 0
    assert "0 added, 0 replaced, 0 removed, 3 unchanged" in capsys.readouterr().out
    store = LabelStore(work / "recs")
    before = store.keys("scene.mcap", 1)
    # a different file would replace the key at 0 and remove those at 3 and 4: refused without --replace
    gt2 = _file(work, "b/groundtruth.txt", b"6,6,10,10\n" * 2 + b"0,0,0,0\n")
    line = one_line_error(["labels", "import", rec, "--format", "got10k", gt2], capsys)
    assert (
        "for scene.mcap (track 1: 1 replaced, 2 removed); pass --replace to overwrite them (nothing imported)"
        in line
    )
    assert store.keys("scene.mcap", 1) == before
    # an empty groundtruth.txt never deletes the track's keys
    empty = _file(work, "c/groundtruth.txt", b"")
    assert "no boxes" in one_line_error(
        ["labels", "import", rec, "--format", "got10k", empty, "--replace"], capsys
    )
    assert store.keys("scene.mcap", 1) == before
    # with --replace: the key at 0 replaced, 1 (the run's end) and 2 (absent) added, 3 and 4 removed
    assert main(["labels", "import", rec, "--format", "got10k", gt2, "--replace"]) == 0
    out = capsys.readouterr().out
    assert "track 1 (object): 3 keys: 2 added, 1 replaced, 2 removed, 0 unchanged" in out
    keys = store.keys("scene.mcap", 1)
    assert [(k.frame, k.box_xywh, k.absent) for k in keys] == [
        (0, (6.0, 6.0, 10.0, 10.0), False),
        (1, (6.0, 6.0, 10.0, 10.0), False),
        (2, None, True),
    ]
    # one undo reverts the whole import
    store.undo("scene.mcap", session=store.history("scene.mcap")[0].session)
    assert store.keys("scene.mcap", 1) == before


def test_boxes_past_the_edge_are_kept_with_a_warning(work: Path, caplog: pytest.LogCaptureFixture) -> None:
    rec = work / "recs" / "scene.mcap"
    gt = _file(work, "m/gt.txt", b"1,1,-4,5,10,10,1,1,1\n2,1,60,40,10,10,1,1,1\n3,1,5,5,10,10,1,1,1\n")
    with caplog.at_level("WARNING"):
        assert main(["labels", "import", str(rec), "--format", "mot", gt]) == 0
    warned = [r.getMessage() for r in caplog.records if "extend" in r.getMessage()]
    assert len(warned) == 1
    assert f"2 boxes extend past the {W}x{H} image of scene.mcap (the first at {gt}:1); kept" in warned[0]
    caplog.clear()
    with caplog.at_level("WARNING"):
        assert main(["labels", "export", str(rec), "--format", "cvat", "--out", str(work / "o.xml")]) == 0
    assert any("keys of the labels extend past the" in r.getMessage() for r in caplog.records)


def test_label_exports_leave_no_partial_file(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An exporter that fails halfway leaves the previous file as it was and no temporary file."""
    import app.labels.formats.mot as mot

    rec = _labelled(work)
    out = work / "m"
    assert main(["labels", "export", rec, "--format", "mot", "--out", str(out)]) == 0
    before = (out / "gt.txt").read_bytes()
    real = mot.Outputs.write_text
    calls = []

    def second_write_fails(self: object, final: Path, text: str) -> None:
        calls.append(final)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(final))
        real(self, final, text)  # type: ignore[arg-type]

    monkeypatch.setattr(mot.Outputs, "write_text", second_write_fails)
    assert main(["labels", "export", rec, "--format", "mot", "--out", str(out)]) == 2
    assert (out / "gt.txt").read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["gt.txt", "labels.txt"]


def test_a_track_run_that_fails_midway_leaves_no_partial_stages_csv(
    work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Frame 3 of 6 cannot be decoded; in strict mode that stops the run: nothing is written, and an
    earlier run's outputs stay exactly as they were."""
    rec = _broken_colour_recording(work, n=6, broken=(3,))
    out = work / "o"
    out.mkdir()
    (out / "stages.csv").write_text("an earlier run\n")
    line = one_line_error(["track", rec, "--out", str(out), "--init-box", "10,10,20,20", *TRACK_FAST], capsys)
    assert "broken.mcap" in line and "message 3" in line
    assert sorted(p.name for p in out.iterdir()) == ["stages.csv"]
    assert (out / "stages.csv").read_text() == "an earlier run\n"


def test_track_and_pose_refuse_a_recording_without_a_decodable_colour_frame(
    work: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HANDOVER_STUDIO_STRICT", "0")  # as a user runs it: undecodable frames are skipped
    rec = _broken_colour_recording(work, n=4)
    line = one_line_error(
        ["track", rec, "--out", str(work / "t"), "--init-box", "10,10,20,20", *TRACK_FAST], capsys
    )
    assert "no frame could be used: none of its 4 frames has a decodable colour image" in line
    assert not (work / "t").exists() or not any((work / "t").iterdir())
    line = one_line_error(["pose", rec, "--out", str(work / "p"), "--keypoints", "topic"], capsys)
    assert "no frame could be used: none of its 4 frames has a decodable colour image" in line
    assert not (work / "p").exists() or not any((work / "p").iterdir())


def test_track_skips_the_frames_it_cannot_decode(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HANDOVER_STUDIO_STRICT", "0")
    rec = _broken_colour_recording(work, n=5, broken=(2,))
    out = work / "o"
    assert main(["track", rec, "--out", str(out), "--init-box", "10,10,20,20", *TRACK_FAST]) == 0
    boxes = (out / "boxes.txt").read_text().splitlines()
    assert len(boxes) == 5 and boxes[2] == "0,0,0,0" and boxes[0] != "0,0,0,0"
    rows = (out / "stages.csv").read_text().splitlines()
    assert len(rows) == 6 and rows[3].split(",")[0] == "2" and set(rows[3].split(",")[2:]) == {""}
    assert not [p for p in out.iterdir() if p.name.endswith(".partial")]


def test_nan_calibration_is_never_written(tmp_path: Path) -> None:
    from app.recording.errors import RecordingError
    from app.recording.writer import RecordingWriter
    from pipelines.common.camera import pinhole_camera
    from pipelines.common.types import CameraModel

    cam = pinhole_camera(W, H, 60.0)
    bad = CameraModel(W, H, np.where(cam.K[0, 0] == cam.K, np.nan, cam.K), cam.D, cam.distortion_model)
    for profile in ("ros2", "foxglove-json"):
        with RecordingWriter(tmp_path / f"{profile}.mcap", profile=profile) as w:
            with pytest.raises(
                RecordingError, match=r"\[topic /cam/info\]: camera calibration at t=5 ns holds NaN"
            ):
                w.write_camera_info("/cam/info", 5, bad)
            w.write_camera_info("/cam/info", 6, cam)


def test_convert_warns_about_nan_calibration(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T, Hd = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    CI, ROI = ts.types["sensor_msgs/msg/CameraInfo"], ts.types["sensor_msgs/msg/RegionOfInterest"]
    bag = tmp_path / "nan.bag"
    with Writer(bag) as w:
        c = w.add_connection("/cam/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        for i, fx in enumerate((500.0, float("nan"), float("inf"))):
            K = np.array([fx, 0, 32, 0, 500.0, 24, 0, 0, 1])
            msg = CI(
                Hd(i, T(1, i), "cam"),
                H,
                W,
                "plumb_bob",
                np.zeros(5),
                K,
                np.eye(3).ravel(),
                np.zeros(12),
                0,
                0,
                ROI(0, 0, 0, 0, False),
            )
            w.write(c, 1_000_000_000 + i, ts.serialize_ros1(msg, "sensor_msgs/msg/CameraInfo"))
    with caplog.at_level("WARNING"):
        assert main(["convert", str(bag), "--out", str(tmp_path / "o.mcap")]) == 0
    msgs = [r.getMessage() for r in caplog.records if "NaN or infinity" in r.getMessage()]
    assert (
        len(msgs) == 1
        and "[topic /cam/camera_info]: 2 camera calibration messages hold NaN or infinity" in msgs[0]
    )


# --------------------------------------------------------------------------------------------------
# The real entry point: the same promise through the installed script


def _entry_point() -> list[str]:
    exe = Path(sys.executable).with_name("handover-studio")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "app.cli"]


@pytest.mark.parametrize(
    ("name", "files", "argv", "expect"),
    [
        (
            "empty-groundtruth",
            {"g/groundtruth.txt": b""},
            ["labels", "import", "{rec}", "--format", "got10k", "{w}/g"],
            "no boxes",
        ),
        (
            "coco-no-bbox",
            {"c.json": _coco(annotations=_ann(bbox=_DROP))},
            ["labels", "import", "{rec}", "--format", "coco", "{w}/c.json"],
            "has no 'bbox'",
        ),
        (
            "init-box-nan",
            {},
            ["track", "{rec}", "--out", "{w}/o", "--init-box", "nan,1,2,3"],
            "finite numbers",
        ),
        ("usage", {}, ["track", "{rec}"], "required: --out"),
    ],
)
def test_the_installed_command_keeps_the_promise(
    name: str, files: dict[str, bytes], argv: list[str], expect: str, work: Path
) -> None:
    _write_files(work, files)
    args = [a.format(rec=_rec(work), w=work) for a in argv]
    env = {**os.environ, "HANDOVER_STUDIO_STRICT": "0"}
    p = subprocess.run(
        [*_entry_point(), *args], capture_output=True, text=True, cwd=REPO, env=env, timeout=120
    )
    assert p.returncode == 2, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and expect in lines[0] and SAFETY_NET not in lines[0], p.stderr


def test_the_tables_are_big_enough() -> None:
    """The count the report quotes: hostile inputs in this file's tables."""
    assert len(ALL_LABEL_CASES) >= 130 and len(COMMAND_CASES) >= 80
