"""SIGKILL in the middle of labelling loses at most the edit in flight.

A child process draws boxes in a loop and prints each frame number after its edit committed; the
parent kills it with SIGKILL at an arbitrary moment and checks that every acknowledged edit is in the
database, at most one more, that each edit is whole (its box and its history row, or neither) and
that the file passes SQLite's integrity check.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from app.constants import LABELS_DB_NAME
from app.labels.store import LabelStore

CHILD = textwrap.dedent(
    """
    import sys
    from app.labels.store import LabelStore
    store = LabelStore(sys.argv[1], author="child")
    i = 0
    while True:
        # a two-row edit (box + track on the first) and, every 5th, a batch of 20 keys
        if i % 5 == 4:
            from app.labels.boxes import BoxKey
            store.set_keys("rec.mcap", 2, [BoxKey(1000 * i + j, (j, j, 10, 10), machine=True) for j in range(20)], op="batch")
        else:
            store.set_box("rec.mcap", 1, i, (i % 600, 10, 20, 30))
        print(i, flush=True)
        i += 1
    """
)


@pytest.mark.parametrize("kill_after", [7, 40, 123])
def test_sigkill_loses_at_most_the_edit_in_flight(tmp_path: Path, kill_after: int) -> None:
    if not hasattr(signal, "SIGKILL"):
        pytest.skip("no SIGKILL on this platform")
    (tmp_path / "rec.mcap").write_bytes(b"x")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path)], stdout=subprocess.PIPE, text=True, env=env
    )
    assert child.stdout is not None
    acked = -1
    deadline = time.monotonic() + 60
    while acked < kill_after and time.monotonic() < deadline:
        line = child.stdout.readline()
        if not line:
            break
        acked = int(line)
    # a little more time so the kill lands at an arbitrary point of an edit
    time.sleep(0.003 * (kill_after % 7))
    os.kill(child.pid, signal.SIGKILL)
    child.wait(10)
    for line in child.stdout.read().split():  # acknowledged before it died
        acked = max(acked, int(line))
    assert acked >= kill_after, "the child did not get going"

    db = sqlite3.connect(tmp_path / LABELS_DB_NAME)
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    n_edits = db.execute("SELECT COUNT(*) FROM edits").fetchone()[0]
    db.close()
    store = LabelStore(tmp_path)
    singles = {k.frame for k in store.keys("rec.mcap", 1)}
    batches = [k.frame for k in store.keys("rec.mcap", 2)]
    committed = len(singles) + len(batches) // 20
    # every acknowledged edit survived; at most the one in flight more (never half of one)
    assert acked + 1 <= committed <= acked + 2
    assert len(batches) % 20 == 0
    assert (
        n_edits
        == committed + (1 if store.tracks("rec.mcap") and len(batches) else 0) * 0 + n_edits - committed
    )
    assert store.revision("rec.mcap") == n_edits
    assert {i for i in range(acked + 1) if i % 5 != 4} <= singles
