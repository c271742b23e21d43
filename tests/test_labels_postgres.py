"""The label store on PostgreSQL, on a real throwaway cluster: the CLI's --labels-db, who did what
(history, undo --author --last), migrate SQLite <-> PostgreSQL checked by exports, and its errors
(wrong password or port, busy, read-only, a server restart) as one clear line each."""

from __future__ import annotations

import hashlib
import re
import threading
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.labels.boxes import BoxKey
from app.labels.scores import TrialScore, load_scores, save_score
from app.labels.store import (
    DB_ENV,
    LabelStore,
    LabelStoreBusyError,
    LabelStoreError,
    LabelStoreReadOnlyError,
)
from app.labels.store_pg_cluster import Cluster
from app.labels.synthetic import write_scene

pytest.importorskip("psycopg")

N = 24
REC = "scene.mcap"


@pytest.fixture(autouse=True)
def _no_env_db(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(DB_ENV, raising=False)


@pytest.fixture()
def rec(tmp_path: Path) -> tuple[Path, np.ndarray]:
    path = tmp_path / "recs" / REC
    truth = write_scene(path, N, 160, 120)
    return path, truth


def _one_line(capsys: pytest.CaptureFixture[str], command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"handover-studio {command}: error: "), err
    return lines[0]


@pytest.mark.parametrize("engine", ["sqlite", "postgresql"])
def test_history_and_undo_by_author(
    engine: str,
    rec: tuple[Path, np.ndarray],
    request: pytest.FixtureRequest,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path, truth = rec
    db = request.getfixturevalue("pg_url") if engine == "postgresql" else f"sqlite:{path.parent}/other.sqlite"
    ana = LabelStore(path.parent, author="ana", db=db)
    ben = LabelStore(path.parent, author="ben", db=db)
    for f in (0, 4, 8):
        ana.set_box(REC, 1, f, tuple(truth[f]))
    ben.set_box(REC, 1, 12, tuple(truth[12]))
    ana.set_box(REC, 1, 16, tuple(truth[16]))
    args = ["--labels-db", db]
    assert main(["labels", "history", str(path), *args]) == 0
    out = capsys.readouterr().out
    assert f"{REC}: 5 edits" in out
    assert re.findall(r"\s(ana|ben)\s+draw box", out) == ["ana", "ben", "ana", "ana", "ana"]
    # ana's last two edits (frames 16 and 8), from the CLI, in other sessions than hers
    assert main(["labels", "undo", str(path), "--author", "ana", "--last", "2", *args]) == 0
    assert [k.frame for k in ben.keys(REC, 1)] == [0, 4, 12]
    assert sum("undone: edit" in ln for ln in capsys.readouterr().out.splitlines()) == 2
    # ben overwrote ana's frame 4: her next undo is refused and nothing changes
    ben.set_box(REC, 1, 4, (1, 2, 30, 30))
    assert main(["labels", "undo", str(path), "--author", "ana", *args]) == 2
    line = _one_line(capsys, "labels undo")
    assert "changed since by someone else" in line
    assert [k.frame for k in ana.keys(REC, 1)] == [0, 4, 12]
    assert main(["labels", "history", str(path), "--author", "ana", *args]) == 0
    out = capsys.readouterr().out
    assert out.count("undone") == 2 and "ben" not in out.split("\n", 1)[1]


def _export_all(path: Path, out: Path, db: str) -> dict[str, str]:
    outs = {"got10k": out / "g", "mot": out / "m", "coco": out / "c.json", "cvat": out / "c.xml"}
    outs["mcap"] = out / "scene.labels.mcap"
    digests: dict[str, str] = {}
    for fmt, o in outs.items():
        assert main(["labels", "export", str(path), "--format", fmt, "--out", str(o), "--labels-db", db]) == 0
    for p in sorted(out.rglob("*")):
        if p.is_file():
            digests[p.relative_to(out).as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return digests


def test_migrate_sqlite_to_postgresql_and_back(
    rec: tuple[Path, np.ndarray], pg_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, truth = rec
    folder = path.parent
    sub = folder / "day2"
    sub.mkdir()
    write_scene(sub / "b.mcap", 12, 160, 120)
    s = LabelStore(folder, author="ana", session="tab-a")
    s.set_box(REC, 1, 0, tuple(truth[0]))
    s.set_box(REC, 1, 10, tuple(truth[10]))
    s.set_keys(REC, 2, [BoxKey(i, (i + 0.25, 3, 20, 20), machine=True) for i in range(5)], op="propagate")
    s.mark_absent(REC, 1, 20)
    s.set_cover(REC, 1, 10, 3)
    s.set_box("day2/b.mcap", 1, 3, (5.5, 6.25, 40, 30))
    save_score(s, TrialScore(REC, "ana", 0, 1, 0.75, 1.0, 0.5, note="ok", attributes={"pose": "arm"}))
    s.set_box(REC, 1, 5, (1, 1, 9, 9))
    s.undo(REC)  # an undone edit (the box at 5): redo must still work after the move
    sqlite_db = f"sqlite:{folder / 'handover_labels.sqlite'}"
    before = _export_all(path, tmp_path / "before", sqlite_db)
    before_b = _export_all(sub / "b.mcap", tmp_path / "before_b", sqlite_db)
    assert main(["labels", "migrate", "--from", sqlite_db, "--to", pg_url]) == 0
    out = capsys.readouterr().out
    assert "5 tracks" not in out and "3 tracks" in out and "10 exports byte for byte" in out
    assert _export_all(path, tmp_path / "after", pg_url) == before
    assert _export_all(sub / "b.mcap", tmp_path / "after_b", pg_url) == before_b
    pg = LabelStore(folder, db=pg_url, session="tab-a")
    assert [e.author for e in pg.history(REC)] == [e.author for e in s.history(REC)]
    assert load_scores(pg) == load_scores(s)
    assert pg.revision(REC) == s.revision(REC)
    assert pg.redo(REC) is not None and pg.keys(REC, 1)[1].frame == 5  # the undone edit came along
    pg.undo(REC)
    new_id = pg.history(REC)[0].id
    pg.set_box(REC, 3, 0, (1, 2, 3, 4))
    assert pg.history(REC)[0].id > new_id  # ids go on after the copied ones
    pg.undo(REC)
    # a second copy into a database that has labels is refused
    assert main(["labels", "migrate", "--from", sqlite_db, "--to", pg_url]) == 2
    assert "not empty" in _one_line(capsys, "labels migrate")
    from app.labels.store import dump_tables

    pg_rows = dump_tables(pg)
    back = folder / "back.sqlite"
    assert (
        main(["labels", "migrate", "--from", pg_url, "--to", f"sqlite:{back}", "--recordings", str(folder)])
        == 0
    )
    assert _export_all(path, tmp_path / "back", f"sqlite:{back}") == before
    assert dump_tables(LabelStore(folder, db_path=back)) == pg_rows


def test_wrong_url_or_password_is_one_line(
    rec: tuple[Path, np.ndarray], pg_cluster: Cluster, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = rec
    bad = pg_cluster.url.replace(":handover-test@", ":wrong@")
    assert main(["labels", "show", str(path), "--labels-db", bad]) == 2
    line = _one_line(capsys, "labels show")
    assert "refused the password of user handover" in line and "wrong" not in line
    port = pg_cluster.port + 1 if pg_cluster.port < 65535 else pg_cluster.port - 1
    gone = pg_cluster.url.replace(f":{pg_cluster.port}/", f":{port}/")
    assert main(["labels", "show", str(path), "--labels-db", gone]) == 2
    line = _one_line(capsys, "labels show")
    assert "cannot connect" in line and "is the server running" in line
    assert main(["labels", "show", str(path), "--labels-db", pg_cluster.url.rsplit("/", 1)[0] + "/nodb"]) == 2
    assert "does not exist" in _one_line(capsys, "labels show")
    assert main(["labels", "show", str(path), "--labels-db", "mysql://x@y/z"]) == 2
    assert "unknown kind 'mysql'" in _one_line(capsys, "labels show")
    assert main(["serve", "--recordings", str(path.parent), "--port", "0", "--labels-db", bad]) == 2
    assert "refused the password" in _one_line(capsys, "serve")


def test_busy_read_only_and_server_restart(tmp_path: Path, pg_cluster: Cluster, pg_url: str) -> None:
    import psycopg

    s = LabelStore(tmp_path, author="ana", db=pg_url, busy_timeout_s=0.3)
    s.set_box(REC, 1, 0, (1, 2, 3, 4))
    # another program holds the recording's lock: the edit waits, then one clear line
    holder = LabelStore(tmp_path, db=pg_url)
    conn = holder._conn()
    holder._begin(conn, REC)
    with pytest.raises(LabelStoreBusyError, match="is busy"):
        s.set_box(REC, 1, 1, (1, 2, 3, 4))
    conn.execute("ROLLBACK")
    s.set_box(REC, 1, 1, (1, 2, 3, 4))
    ro = LabelStore(tmp_path, db=pg_url, read_only=True)
    assert [k.frame for k in ro.keys(REC, 1)] == [0, 1]
    with pytest.raises(LabelStoreReadOnlyError):
        ro.set_box(REC, 1, 2, (1, 2, 3, 4))
    # writers on different recordings do not wait for each other
    conn = holder._conn()
    holder._begin(conn, "other.mcap")
    s.set_box(REC, 1, 2, (1, 2, 3, 4))
    conn.execute("ROLLBACK")
    # the server restarts: the next call fails in one line (or reconnects), nothing acknowledged is lost
    pg_cluster.restart()
    errors: list[str] = []
    for f in (3, 4):
        try:
            s.set_box(REC, 1, f, (1, 2, 3, 4))
        except LabelStoreError as e:
            errors.append(str(e))
    assert all("\n" not in e and "labels database postgresql://handover@" in e for e in errors), errors
    assert "handover-test" not in " ".join(errors)  # the password is never printed
    frames = [k.frame for k in s.keys(REC, 1)]
    assert frames[:3] == [0, 1, 2] and set(frames) <= {0, 1, 2, 3, 4} and 4 in frames
    with psycopg.connect(pg_url) as c:
        row = c.execute("SELECT count(*) FROM edits").fetchone()
        assert row is not None and row[0] == len(frames)


def test_concurrent_writers_one_transaction_each(tmp_path: Path, pg_url: str) -> None:
    stores = [LabelStore(tmp_path, author=f"w{i}", db=pg_url) for i in range(6)]
    errors: list[BaseException] = []

    def work(i: int) -> None:
        try:
            for f in range(25):
                stores[i].set_box(REC, 1 + i % 2, f * 6 + i, (f, i, 10, 10))
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert stores[0].revision(REC) == 150 and len(stores[0].history(REC, limit=1000)) == 150
    assert len(stores[0].keys(REC, 1)) + len(stores[0].keys(REC, 2)) == 150


def test_dashboard_edits_carry_the_rater_field(
    tmp_path: Path, pg_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A tab's label edits are written with the name its operator typed in the Rater field (sent over
    the websocket), on the PostgreSQL store the dashboard was given."""
    pytest.importorskip("websockets")
    from app.server.main import Dashboard
    from app.server.state import ServerConfig
    from tests.server_support import ViserTestClient

    monkeypatch.setenv(DB_ENV, pg_url)
    write_scene(tmp_path / REC, N, 160, 120)
    d = Dashboard(ServerConfig(recordings_dir=tmp_path, port=0, initial_recording=REC)).start()
    client = ViserTestClient(d.port)
    try:

        def ready() -> object:
            for cs in d.app.client_states():
                tab = cs.extras.get("labels")
                if tab is not None and tab.rec and "scores" in cs.extras:
                    return tab
            return None

        tab = client.wait_for(ready, 60, "the labels tab")
        assert tab.store.engine == "postgresql"
        client.set_value("Rater", "ana")
        client.wait_for(lambda: tab.cs.extras["scores"].gui["rater"].value == "ana", 10, "the rater field")
        tab.set_box((10.0, 12.0, 30.0, 20.0))
        tab.keyframe()
        hist = LabelStore(tmp_path, db=pg_url).history(REC)
        assert [e.author for e in hist] == ["ana"] and hist[0].op == "draw box"
    finally:
        client.close()
        d.stop()


@pytest.mark.parametrize("engine", ["sqlite", "postgresql"])
def test_another_process_commit_reaches_subscribers(
    engine: str, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """A commit by another process (here a plain script) calls this process's subscribers within
    300 ms; this process's own commits call them exactly once."""
    import subprocess
    import sys
    import time

    db = request.getfixturevalue("pg_url") if engine == "postgresql" else f"sqlite:{tmp_path}/labels.sqlite"
    s = LabelStore(tmp_path, author="here", db=db)
    s.ensure_track(REC)
    seen: list[tuple[str, int, float]] = []
    s.subscribe(lambda rec, rev: seen.append((rec, rev, time.monotonic())))
    s.set_box(REC, 1, 0, (1, 2, 3, 4))
    time.sleep(0.3)
    assert [(r, v) for r, v, _ in seen] == [(REC, 2)]  # once, though the watcher also saw it
    script = (
        "import sys, time\n"
        "from app.labels.store import LabelStore\n"
        "s = LabelStore(sys.argv[1], author='there', db=sys.argv[2])\n"
        "for f in range(3):\n"
        "    s.set_box('scene.mcap', 1, 10 + f, (5, 6, 7, 8))\n"
        "    print(time.monotonic(), flush=True)\n"
        "    time.sleep(0.4)\n"
    )
    repo = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path), db],
        capture_output=True,
        text=True,
        cwd=repo,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    commits = [float(t) for t in out.stdout.split()]
    time.sleep(0.3)
    theirs = seen[1:]
    assert [(r, v) for r, v, _ in theirs] == [(REC, 3), (REC, 4), (REC, 5)]
    lat_ms = [(t_seen - t_commit) * 1000 for (_r, _v, t_seen), t_commit in zip(theirs, commits, strict=True)]
    # the target is 300 ms; one late wake-up on a saturated machine is allowed a second
    assert sorted(lat_ms)[1] < 300 and max(lat_ms) < 1000, lat_ms


def test_scores_and_eval_commands_on_postgresql(
    rec: tuple[Path, np.ndarray], pg_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = rec
    db = ["--labels-db", pg_url]
    for rater, h in (("ana", "1"), ("ben", "0.5")):
        args = ["scores", "add", str(path), "--rater", rater, "--height", h, "--depth", "1", *db]
        assert main([*args, "--object", "1", "--pose", "0.75"]) == 0
    assert main(["scores", "export", str(path.parent), "--out", str(tmp_path / "s.csv"), *db]) == 0
    import csv

    rows = list(csv.DictReader((tmp_path / "s.csv").open()))
    assert [(r["rater"], r["height"]) for r in rows] == [("ana", "1.0"), ("ben", "0.5")]
    assert main(["eval", "scores", str(path.parent), "--out", str(tmp_path / "ev"), *db]) == 0
    assert (tmp_path / "ev" / "scores_summary.csv").is_file()
    assert [s.rater for s in load_scores(LabelStore(path.parent, db=pg_url))] == ["ana", "ben"]
    # nothing went to a SQLite file beside the recordings
    assert not (path.parent / "handover_labels.sqlite").exists()
    capsys.readouterr()
