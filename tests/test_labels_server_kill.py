"""SIGKILL the serving dashboard in the middle of labelling: at most the edit in flight is lost.

A child process starts the real dashboard (``Dashboard(ServerConfig(...)).start()``, as
``handover-studio serve`` does) on a folder with one tiny recording, connects a websocket client to it
(like a browser tab), and then labels through the Labels panel's own shift-drag callback on the image
plane: for edit ``i`` it seeks the tab to frame ``i % FRAMES``, waits until that frame was sent, feeds
the callback a start/update/end drag and prints ``i`` once the callback returned (the edit committed).
The parent SIGKILLs the server after a few acknowledgements and checks the label database: every
acknowledged edit is there, at most one more, each edit whole (its box and its history row, or
neither) and ``PRAGMA integrity_check`` is ok.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("websockets")

from app import constants as C  # noqa: E402
from app.labels.store import LabelStore  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
REC = "tiny.mcap"
FRAMES = 6
WIDTH, HEIGHT = 64, 48

CHILD = textwrap.dedent(
    """
    import asyncio, sys, time
    from types import SimpleNamespace

    import numpy as np

    from app.server.main import Dashboard
    from app.server.panels.playback import seek
    from app.server.state import ServerConfig
    from tests.labels_live_child import wait
    from tests.server_support import ViserTestClient, labels_tab_ready

    FRAMES = int(sys.argv[2])

    dash = Dashboard(ServerConfig(recordings_dir=sys.argv[1], port=0, initial_recording="tiny.mcap")).start()
    client = ViserTestClient(dash.port)

    cs, tab = wait(lambda: labels_tab_ready(dash), "the tab's labels panel, image plane and box handles")
    plane = tab.view2d.plane
    # the panel's shift-drag callback, as viser dispatches a shift + left drag on the image
    assert not cs.playback.playing  # paused: each edit lands on the frame it seeked to
    (draw,) = [e.callback for e in plane._impl.drag_cb if e.modifier == "shift"]
    print("@@ ready", flush=True)
    i = 0
    while True:
        f = i % FRAMES
        seek(cs, f)
        wait(lambda: tab.frame == f and cs.playback.index == f, f"frame {f} on screen")
        x, y = 2 + i % 30, 4 + (i // 30) % 10
        w0 = tab.view2d.frame_pixel_to_world(np.array([[x, y]], float))[0]
        w1 = tab.view2d.frame_pixel_to_world(np.array([[x + 20.0, y + 15.0]]))[0]
        rev = tab.store.revision(tab.rec)
        for phase, end in (("start", w0), ("update", (w0 + w1) / 2), ("end", w1)):
            ev = SimpleNamespace(phase=phase, start_position=tuple(w0), end_position=tuple(end))
            asyncio.run(draw(ev))
        if tab.store.revision(tab.rec) != rev + 1 or dash.app.errors:
            print("@@ NOEDIT", i, dash.app.errors, flush=True)
            sys.exit(4)
        print("@@", i, flush=True)  # acknowledged: the callback returned, the edit committed
        i += 1
    """
)


def _expected_box(i: int) -> tuple[float, float, float, float]:
    x, y = 2 + i % 30, 4 + (i // 30) % 10
    return (float(x), float(y), 20.0, 15.0)


def _write_tiny_recording(path: Path) -> None:
    from app.recording import RecordingWriter
    from pipelines.common.types import CameraModel

    K = np.array([[50.0, 0, WIDTH / 2], [0, 50.0, HEIGHT / 2], [0, 0, 1.0]])
    cam = CameraModel(WIDTH, HEIGHT, K, np.zeros(5), "plumb_bob", "camera_color_optical_frame")
    t0 = 1_700_000_000_000_000_000
    with RecordingWriter(path) as w:
        for i in range(FRAMES):
            t = t0 + i * 33_333_333
            img = np.full((HEIGHT, WIDTH, 3), 40 * i % 255, np.uint8)
            img[10:20, 5 + 5 * i : 15 + 5 * i] = 255
            w.write_compressed_image(C.TOPIC_COLOR, t, img, frame_id=cam.frame_id)
            w.write_camera_info(C.TOPIC_COLOR_INFO, t, cam)


def _reader(stream: object, out: queue.Queue[str | None]) -> None:
    """The child's protocol lines (``@@ ...``; viser prints its banner on stdout too)."""
    for line in stream:  # type: ignore[attr-defined]
        if line.startswith("@@ "):
            out.put(line[3:].strip())
    out.put(None)


@pytest.mark.slow
@pytest.mark.parametrize("kill_after", [3, 9, 14, 23])
def test_sigkill_of_the_server_loses_at_most_the_edit_in_flight(tmp_path: Path, kill_after: int) -> None:
    if not hasattr(signal, "SIGKILL"):
        pytest.skip("no SIGKILL on this platform")
    _write_tiny_recording(tmp_path / REC)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    err = (tmp_path / "child.err").open("w")
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path), str(FRAMES)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=err,
        text=True,
        env=env,
    )
    assert child.stdout is not None
    lines: queue.Queue[str | None] = queue.Queue()
    threading.Thread(target=_reader, args=(child.stdout, lines), daemon=True).start()
    acked = -1
    seen_ready = False
    acks: list[float] = []
    try:
        deadline = time.monotonic() + 90
        while acked < kill_after:
            line = lines.get(timeout=max(deadline - time.monotonic(), 0.1))
            assert line is not None, f"the server died: {(tmp_path / 'child.err').read_text()[-2000:]}"
            if line == "ready":
                seen_ready = True
                continue
            assert line.isdigit(), f"child: {line} {(tmp_path / 'child.err').read_text()[-2000:]}"
            acked = int(line)
            acks.append(time.monotonic())
        # the kill lands at a different point of the next edit for each case: a fraction of the
        # time one edit takes (seek, frame sent, drag, commit)
        period = (acks[-1] - acks[0]) / max(len(acks) - 1, 1)
        time.sleep(period * (kill_after % 4) / 4 + 0.001 * kill_after)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
        err.close()
    while (line := lines.get(timeout=10)) is not None:  # acknowledged before it died
        if line.isdigit():
            acked = max(acked, int(line))
    assert seen_ready and acked >= kill_after

    db = sqlite3.connect(tmp_path / C.LABELS_DB_NAME)
    try:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        edits = db.execute("SELECT id, op, changes FROM edits ORDER BY id").fetchall()
    finally:
        db.close()
    n = len(edits)
    # every acknowledged edit survived; at most the one in flight more
    assert acked + 1 <= n <= acked + 2, (acked, n)
    assert [e[0] for e in edits] == list(range(1, n + 1))
    for i, (_, op, changes) in enumerate(edits):
        assert op == "draw box"
        rows = {c["table"]: c for c in json.loads(changes)}
        assert set(rows) == ({"tracks", "box_keys"} if i == 0 else {"box_keys"})
        key, after = rows["box_keys"]["key"], rows["box_keys"]["after"]
        assert (key["recording"], key["track_id"], key["frame"]) == (REC, 1, i % FRAMES)
        assert (after["x"], after["y"], after["w"], after["h"]) == pytest.approx(_expected_box(i), abs=0.01)

    # each edit whole: the boxes in the table are exactly those of the committed edits' history rows
    store = LabelStore(tmp_path)
    try:
        assert store.revision(REC) == n
        assert [t.track_id for t in store.tracks(REC)] == [1]
        keys = {k.frame: k for k in store.keys(REC, 1)}
        assert sorted(keys) == sorted({i % FRAMES for i in range(n)})
        for frame, k in keys.items():
            last = max(i for i in range(n) if i % FRAMES == frame)
            assert not k.machine and not k.absent and k.cover == 8
            assert k.box_xywh == pytest.approx(_expected_box(last), abs=0.01)
    finally:
        store.close()
