"""Hostile text for the dashboard tests: markup and markdown that would run script, hide the page, add
elements or links if the GUI showed it as anything but text, and a recordings folder that carries it in
every place a file or the label database can put text (file names, topics, schemas, frame ids, MCAP
metadata keys and values, track names, raters, notes, score attributes).

Every script payload sets ``window.__pwned`` (through ``parent`` from an iframe) or ``document.title``;
elements they would add have ids starting ``pwned``. A test checks none of that happened and that the
text itself is on the page.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tests.server_support import frame_image

IFRAME = '<iframe srcdoc="<script>parent.__pwned=(parent.__pwned||0)+1;parent.document.title=`pwned`</script>"></iframe>'
SCRIPT = '<script>window.__pwned=1;document.title="pwned"</script>'
IMG = '<img id="pwned-img" src=x onerror="window.__pwned=1">'
SVG = '<svg id="pwned-svg" onload="window.__pwned=1"><animate onbegin="window.__pwned=1" attributeName=x dur=1s></svg>'
JS_LINK = (
    '<a id="pwned-a" href="javascript:window.__pwned=1">click</a> [md link](javascript:window.__pwned=1)'
)
MD_IMAGE = "![pwned image](http://127.0.0.1:9/pwned.png) [web](http://evil.example/)"
BACKTICKS = "`code` ``two`` ```` _under_ *star* **bold** ~~strike~~ a|b \\ # not a heading"
STYLE = "<style>body{visibility:hidden} *{display:none}</style>"
ADDED = '<div id="pwned-div">added</div> &lt;b&gt; &amp;'
AUTOLINK = "www.evil.example http://evil.example/x user@evil.example"

PAYLOADS: tuple[str, ...] = (IFRAME, SCRIPT, IMG, SVG, JS_LINK, MD_IMAGE, BACKTICKS, STYLE, ADDED, AUTOLINK)

# File names cannot hold "/": the same attacks without one (an entity inside srcdoc is decoded there).
FILE_IFRAME = '<iframe srcdoc="<script>parent.__pwned=1;parent.document.title=`pwned`<&#47;script>"> 1.mcap'
FILE_IMG = '<img id="pwned-img" src=x onerror="window.__pwned=1"> [a](javascript:alert(1)) _b_.mcap'
FILE_STYLE = "<style>body{visibility:hidden}.mcap"
FILE_CORRUPT = "<svg onload=window.__pwned=1> `x` corrupt.mcap"


@dataclass(frozen=True)
class HostileFolder:
    root: Path
    recording: str  # the recording that opens first (its name sorts first)
    color_topic: str
    texts: dict[str, str]  # place -> the payload put there


def write_hostile_folder(root: Path, frames: int = 6) -> HostileFolder:
    """A folder whose first recording carries a payload in every text field, plus its label database."""
    import numpy as np

    from app import constants as C
    from app.labels.scores import TrialScore, save_score
    from app.labels.store import LabelStore, default_author
    from app.recording import RecordingWriter
    from pipelines.common.types import CameraModel

    root.mkdir(parents=True, exist_ok=True)
    texts = {
        "file name": FILE_IFRAME,
        "color topic": "/camera/" + SVG + "/compressed",
        "topic": "/extra/" + SCRIPT,
        "topic 2": "/extra/" + BACKTICKS,
        "schema": STYLE,
        "schema 2": IMG,
        "frame id": IFRAME,
        "metadata name": ADDED,
        "metadata key": JS_LINK,
        "metadata value": IFRAME,
        "metadata value 2": MD_IMAGE,
        "metadata value 3": AUTOLINK,
        "track": IFRAME,
        "rater": SCRIPT,
        "note": IFRAME,
        "note 2": BACKTICKS,
        "attribute pose": IFRAME,
        "attribute object": STYLE,
        "attribute height": JS_LINK,
        "attribute depth": ADDED,
    }
    w, h = 160, 120
    cam = CameraModel(
        w,
        h,
        np.array([[128.0, 0, 80], [0, 128.0, 60], [0, 0, 1]]),
        np.zeros(5),
        "plumb_bob",
        texts["frame id"],
    )
    path = root / FILE_IFRAME
    with RecordingWriter(path) as wr:
        for i in range(frames):
            t = 1_700_000_000_000_000_000 + i * 33_333_333
            wr.write_compressed_image(texts["color topic"], t, frame_image(i, w, h), frame_id=cam.frame_id)
            wr.write_camera_info(C.TOPIC_COLOR_INFO, t, cam)
            wr.write_json(texts["topic"], t, texts["schema"], {"i": i, "text": SCRIPT})
            wr.write_json(texts["topic 2"], t, texts["schema 2"], {"i": i})
        wr.add_metadata(
            texts["metadata name"],
            {texts["metadata key"]: texts["metadata value"], "b": texts["metadata value 2"]},
        )
        wr.add_metadata("notes", {"c": texts["metadata value 3"]})
        wr.add_metadata(
            C.META_SCENARIO, {"pose": "sides", "object": "basket", "height": "high", "depth": "far"}
        )
    # two more recordings the picker lists by name, one of them not a recording at all
    with RecordingWriter(root / FILE_IMG) as wr:
        for i in range(3):
            wr.write_compressed_image(C.TOPIC_COLOR, i * 33_333_333, frame_image(i, w, h))
    with RecordingWriter(root / FILE_STYLE) as wr:
        wr.write_compressed_image(C.TOPIC_COLOR, 0, frame_image(0, w, h))
    (root / FILE_CORRUPT).write_bytes(b"\x89MCAP0\r\n" + b"<script>window.__pwned=1</script>" * 4)

    rec = FILE_IFRAME
    store = LabelStore(root, author="payload-writer", session="payloads")
    try:
        tid = store.add_track(rec, texts["track"])
        store.set_box(rec, tid, 0, (20.0, 20.0, 50.0, 40.0))
        attrs = {g: texts[f"attribute {g}"] for g in ("pose", "object", "height", "depth")}
        save_score(store, TrialScore(rec, default_author(), height=1.0, note=texts["note"], attributes=attrs))
        save_score(store, TrialScore(rec, texts["rater"], pose=0.0, note=texts["note 2"], attributes=attrs))
    finally:
        store.close()
    return HostileFolder(root, rec, texts["color topic"], texts)
