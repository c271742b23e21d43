"""Several dashboards on one label database, live: two real dashboards (child processes, each with a
websocket tab that draws boxes through the Labels panel's shift-drag callback, see
``tests/labels_live_child.py``) label one recording at once; a dashboard is SIGKILLed mid-edit; the
PostgreSQL server restarts under an open tab.

Checked each time: every acknowledged edit is in the database once (its history row holds the box that
edit drew, in order), none is duplicated, and every surviving tab, paused, has drawn the database's
latest revision with the same boxes: the other server's edits reached it by themselves (LISTEN/NOTIFY
on PostgreSQL, the SQLite watcher on SQLite).
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("websockets")

from app.labels.store import DB_ENV, LabelStore, dump_tables  # noqa: E402
from tests.labels_live_child import FRAMES, REC, box_of  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT = 64, 48


def _write_tiny_recording(path: Path) -> None:
    from app import constants as C
    from app.recording import RecordingWriter
    from pipelines.common.types import CameraModel

    K = np.array([[50.0, 0, WIDTH / 2], [0, 50.0, HEIGHT / 2], [0, 0, 1.0]])
    cam = CameraModel(WIDTH, HEIGHT, K, np.zeros(5), "plumb_bob", "camera_color_optical_frame")
    t0 = 1_700_000_000_000_000_000
    with RecordingWriter(path) as w:
        for i in range(FRAMES):
            t = t0 + i * 33_333_333
            img = np.full((HEIGHT, WIDTH, 3), 40 * i % 255, np.uint8)
            w.write_compressed_image(C.TOPIC_COLOR, t, img, frame_id=cam.frame_id)
            w.write_camera_info(C.TOPIC_COLOR_INFO, t, cam)


class Child:
    """One dashboard process and the protocol lines it prints."""

    def __init__(self, folder: Path, track: int, seconds: float, db: str | None) -> None:
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        env.pop(DB_ENV, None)
        if db is not None:
            env[DB_ENV] = db
        self.track = track
        self.err = (folder.parent / f"child{track}.err").open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tests.labels_live_child", str(folder), str(track), str(seconds)],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=self.err,
            text=True,
            env=env,
        )
        self.lines: queue.Queue[str | None] = queue.Queue()
        self.acks: list[int] = []
        self.fails: list[int] = []
        self.final: dict[str, Any] | None = None
        self.session = ""
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if not line.startswith("@@ "):
                continue
            words = line[3:].strip().split(" ", 1)
            if words[0] == "ack":
                self.acks.append(int(words[1]))
            elif words[0] == "fail":
                self.fails.append(int(words[1]))
            elif words[0] == "final":
                self.final = json.loads(words[1])
            elif words[0] == "ready":
                self.session = words[1].split()[1]
            self.lines.put(line)
        self.lines.put(None)

    def wait_ready(self, timeout: float = 120) -> None:
        deadline = time.monotonic() + timeout
        while not self.session:
            assert self.proc.poll() is None, f"child {self.track} ended: {self._err()}"
            assert time.monotonic() < deadline, "child not ready"
            time.sleep(0.05)

    def wait_acks(self, n: int, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while len(self.acks) < n:
            assert self.proc.poll() is None, f"child {self.track} ended: {self._err()}"
            assert time.monotonic() < deadline, f"child {self.track}: {len(self.acks)} acks"
            time.sleep(0.02)

    def finish(self, timeout: float = 120) -> dict[str, Any]:
        self.proc.wait(timeout)
        deadline = time.monotonic() + 5
        while self.final is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert self.proc.returncode == 0 and self.final is not None, self._err()
        return self.final

    def _err(self) -> str:
        self.err.flush()
        return Path(self.err.name).read_text()[-3000:]


def _edits_of(rows: dict[str, list[tuple[Any, ...]]], session: str) -> list[tuple[float, ...]]:
    """The box each edit of ``session`` wrote, in commit order."""
    out = []
    for _id, rec, _author, sess, _t, op, changes, state in rows["edits"]:
        if sess != session or rec != REC:
            continue
        assert op == "draw box" and state == 0
        keys = [c["after"] for c in json.loads(changes) if c["table"] == "box_keys"]
        assert len(keys) == 1
        out.append(tuple(keys[0][c] for c in ("x", "y", "w", "h")))
    return out


def _expected_drawn(children: list[tuple[int, list[int]]]) -> dict[str, list[list[float]]]:
    """Per frame, every track's box: that of its last committed edit on the frame."""
    out: dict[str, list[list[float]]] = {}
    for f in range(FRAMES):
        boxes = []
        for track, done in sorted(children):
            last = [i for i in done if i % FRAMES == f]
            if last:
                boxes.append([track, *box_of(track, last[-1])])
        out[str(f)] = boxes
    return out


def _folder(tmp_path: Path) -> Path:
    folder = tmp_path / "recs"
    folder.mkdir()
    _write_tiny_recording(folder / REC)
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["sqlite", "postgresql"])
def test_two_dashboards_label_at_once(engine: str, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    folder = _folder(tmp_path)
    db = request.getfixturevalue("pg_url") if engine == "postgresql" else None
    if db is not None:
        LabelStore(folder, db=db).close()  # the schema, before two processes race to make it
    kids = [Child(folder, track, 30.0, db) for track in (1, 2)]
    for k in kids:
        k.wait_ready()
    finals = [k.finish() for k in kids]
    rows = dump_tables(LabelStore(folder, db=db))
    for k in kids:
        assert not k.fails, f"track {k.track}: edits {k.fails} failed"
        assert len(k.acks) >= 5
        # every acknowledged edit once, in order, with its box; nothing else
        assert _edits_of(rows, k.session) == [box_of(k.track, i) for i in k.acks]
    want = _expected_drawn([(k.track, k.acks) for k in kids])
    final_rev = max(r for rec, r in rows["revisions"] if rec == REC)
    for k, fin in zip(kids, finals, strict=True):
        assert fin["rev"] == final_rev and fin["drawn_rev"] == final_rev, (k.track, fin, final_rev)
        assert fin["boxes"] == want, k.track


@pytest.mark.slow
def test_sigkill_of_one_dashboard_mid_edit(tmp_path: Path, pg_url: str) -> None:
    folder = _folder(tmp_path)
    LabelStore(folder, db=pg_url).close()
    a, b = Child(folder, 1, 30.0, pg_url), Child(folder, 2, 7.0, pg_url)
    a.wait_ready()
    b.wait_ready()
    a.wait_acks(len(a.acks) + 6)
    os.kill(a.proc.pid, signal.SIGKILL)
    a.proc.wait(10)
    acked = list(a.acks)
    fin = b.finish()
    rows = dump_tables(LabelStore(folder, db=pg_url))
    got = _edits_of(rows, a.session)
    # every acknowledged edit, in order; at most the one in flight more, whole
    assert got[: len(acked)] == [box_of(1, i) for i in acked]
    assert len(got) - len(acked) in (0, 1)
    if len(got) > len(acked):
        assert got[-1] == box_of(1, acked[-1] + 1)
    done_a = acked + ([acked[-1] + 1] if len(got) > len(acked) else [])
    assert not b.fails and _edits_of(rows, b.session) == [box_of(2, i) for i in b.acks]
    final_rev = max(r for rec, r in rows["revisions"] if rec == REC)
    assert fin["drawn_rev"] == final_rev
    assert fin["boxes"] == _expected_drawn([(1, done_a), (2, b.acks)])


@pytest.mark.slow
def test_database_restart_with_a_tab_open(tmp_path: Path, pg_cluster: Any, pg_url: str) -> None:
    folder = _folder(tmp_path)
    LabelStore(folder, db=pg_url).close()
    a = Child(folder, 1, 20.0, pg_url)
    a.wait_ready()
    a.wait_acks(5)
    pg_cluster.stop("fast")
    # the tab keeps going meanwhile: an edit tried now fails with one line (when the frame it waits for
    # shows at all: showing a frame reads the database too)
    time.sleep(2.0)
    acked_before = len(a.acks)
    pg_cluster.start()
    fin = a.finish()
    rows = dump_tables(LabelStore(folder, db=pg_url))
    got = _edits_of(rows, a.session)
    by_box: dict[tuple[float, ...], int] = {box_of(1, i): i for i in a.acks + a.fails}
    done = [by_box[b] for b in got]
    assert set(a.acks) <= set(done) <= set(a.acks) | set(a.fails)  # nothing acknowledged lost
    assert len(done) == len(set(done))  # nothing twice
    assert len(a.acks) > acked_before, "no edit was acknowledged after the restart"
    bodies = [body for _title, body in fin["notes"]]
    lost = [i for i, b in enumerate(bodies) if "lost the connection to the server" in b]
    back = [i for i, b in enumerate(bodies) if "reconnected; live updates resume" in b]
    assert lost and back and lost[0] < back[-1], bodies
    assert all("handover-test" not in b for b in bodies)  # the password is never shown
    final_rev = max(r for rec, r in rows["revisions"] if rec == REC)
    assert fin["drawn_rev"] == final_rev
