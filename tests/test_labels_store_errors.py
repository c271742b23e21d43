"""Storage errors of the label store are errors: racing openers, read-only folders, a full disk, broken
or busy databases. Each ends in one clear line (a LabelStoreError; on the CLI, exit 2), and nothing an
edit acknowledged is lost.

Read-only and full disks are made for real where the tests run as root (which ignores file modes): a
read-only bind mount of the folder (EROFS, which root cannot write either) and a small tmpfs. As
another user, the read-only cases use ``chmod``; the tmpfs case is skipped (the page-limit case below
stands in for it).
"""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import os
import re
import sqlite3
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from app.cli import main
from app.constants import LABELS_DB_NAME
from app.labels import store as store_mod
from app.labels.boxes import BoxKey
from app.labels.scores import TrialScore, load_scores, save_score
from app.labels.store import (
    LabelStore,
    LabelStoreBusyError,
    LabelStoreError,
    LabelStoreFullError,
    LabelStoreReadOnlyError,
)

REC = "scene.mcap"
N = 12


def _sh(*cmd: object) -> bool:
    return subprocess.run([str(c) for c in cmd], capture_output=True).returncode == 0


def _sha(folder: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()
    }


def _one_line_error(capsys: pytest.CaptureFixture[str], command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert re.match(rf"handover-studio {command}( [a-z-]+)?: error: ", lines[0]), err
    return lines[0]


# --- many openers of a new folder at once -----------------------------------------------------------
def _open_and_write(folder: str, i: int, barrier: Any, out: Any) -> None:
    try:
        barrier.wait(10)
        s = LabelStore(folder, author=f"p{i}")
        s.set_box("a.mcap", 1, i, (i, 0, 10, 10))
        s.tracks("a.mcap")
        s.close()
        out.put((i, None))
    except Exception as e:  # noqa: BLE001 - reported to the parent, which fails the test
        out.put((i, f"{type(e).__name__}: {e}"))


def _check_round(folder: Path, n: int) -> None:
    s = LabelStore(folder)
    assert [k.frame for k in s.keys("a.mcap", 1)] == list(range(n))
    assert s.schema_version() == store_mod.SCHEMA_VERSION
    assert sqlite3.connect(folder / LABELS_DB_NAME).execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    s.close()
    # no half-made database left behind by the openers that lost the race to create it
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".new")]


def test_eight_processes_open_a_new_folder_at_once(tmp_path: Path) -> None:
    """8 processes open a fresh folder at the same instant and each writes a key, round after round
    (before, 4 % of such rounds lost an opener to 'database is locked' at the switch to WAL)."""
    ctx = mp.get_context("fork")
    n, rounds, budget = 8, 16, 6.0
    failures: list[str] = []
    t0 = time.monotonic()
    done = 0
    while done < rounds and (done < 4 or time.monotonic() - t0 < budget):
        folder = tmp_path / f"round{done}"
        folder.mkdir()
        barrier, out = ctx.Barrier(n), ctx.Queue()
        procs = [ctx.Process(target=_open_and_write, args=(str(folder), i, barrier, out)) for i in range(n)]
        for p in procs:
            p.start()
        results = [out.get(timeout=30) for _ in procs]
        for p in procs:
            p.join(10)
        failures += [f"round {done} opener {i}: {e}" for i, e in results if e]
        if not failures:
            _check_round(folder, n)
        done += 1
    assert failures == []
    assert done >= 4


def test_eight_threads_open_a_new_folder_at_once(tmp_path: Path) -> None:
    """The dashboard's case: 8 tabs (threads, one store each) open a fresh folder together."""
    n = 8
    for r in range(6):
        folder = tmp_path / f"round{r}"
        folder.mkdir()
        barrier = threading.Barrier(n)
        errors: list[str] = []

        def tab(
            i: int, folder: Path = folder, barrier: threading.Barrier = barrier, errors: list[str] = errors
        ) -> None:
            try:
                barrier.wait(10)
                s = LabelStore(folder, author=f"tab{i}", session=f"tab{i}")
                s.set_box("a.mcap", 1, i, (i, 0, 10, 10))
                s.close()
            except Exception as e:  # noqa: BLE001
                errors.append(f"{type(e).__name__}: {e}")

        threads = [threading.Thread(target=tab, args=(i,)) for i in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        assert errors == []
        _check_round(folder, n)


def test_an_old_rollback_journal_file_is_switched_to_wal_while_another_reads(tmp_path: Path) -> None:
    """A database made elsewhere (rollback journal): the store switches it to WAL once another
    connection's read lock goes, rather than failing."""
    path = tmp_path / LABELS_DB_NAME
    other = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    other.execute("CREATE TABLE x (v)")
    other.execute("BEGIN")
    other.execute("SELECT * FROM x").fetchall()  # holds a shared lock
    timer = threading.Timer(0.3, lambda: other.execute("COMMIT"))
    timer.start()
    s = LabelStore(tmp_path)
    timer.join()
    s.set_box("a.mcap", 1, 0, (1, 2, 3, 4))
    assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert len(s.keys("a.mcap", 1)) == 1


# --- read-only folders ---------------------------------------------------------------------------------
@pytest.fixture()
def read_only_view(tmp_path: Path) -> Iterator[Callable[[Path], Path]]:
    """``make(src)``: a view of folder ``src`` that cannot be written, by root included."""
    mounted: list[Path] = []
    chmodded: list[Path] = []

    def make(src: Path) -> Path:
        if os.geteuid() == 0:
            view = tmp_path / f"ro-view-{len(mounted)}"
            view.mkdir()
            if not (_sh("mount", "--bind", src, view) and _sh("mount", "-o", "remount,bind,ro", view)):
                _sh("umount", view)
                pytest.skip("running as root without mount: cannot make a folder root cannot write")
            mounted.append(view)
        else:
            view = src
            for p in [src, *src.iterdir()]:
                p.chmod(0o555 if p.is_dir() else 0o444)
            chmodded.append(src)
        with pytest.raises(OSError):
            (view / "probe").write_bytes(b"")  # really unwritable
        return view

    yield make
    for v in mounted:
        _sh("umount", "-l", v)  # lazily: a CLI run may still hold a connection open
    for s in chmodded:
        for p in [s, *s.iterdir()]:
            p.chmod(0o755 if p.is_dir() else 0o644)


@pytest.fixture()
def recs(tmp_path: Path) -> Path:
    from app.labels.synthetic import write_scene

    folder = tmp_path / "recs"
    write_scene(folder / REC, N, 160, 120)
    write_scene(folder / "other.mcap", N, 160, 120)
    return folder


def _label(folder: Path) -> None:
    s = LabelStore(folder, author="ana")
    s.set_box(REC, 1, 0, (10, 20, 30, 40))
    s.set_box(REC, 1, 8, (50, 20, 30, 40))
    s.mark_absent(REC, 1, 10)
    save_score(s, TrialScore(REC, "ana", height=1.0, pose=0.5, note="fine"))
    s.close()


def _label_and_die(folder: str) -> None:
    """Label, then exit without closing: the edits stay in the WAL (as after a crash)."""
    _label(Path(folder))  # closes: checkpointed into the file
    s = LabelStore(folder, author="ben")
    s._conn().execute("PRAGMA wal_autocheckpoint = 0")
    s.set_box(REC, 1, 4, (30, 20, 30, 40))
    save_score(s, TrialScore("other.mcap", "ben", depth=0.75))
    os._exit(0)


def _expected_keys(with_wal_edit: bool) -> list[BoxKey]:
    keys = [BoxKey(0, (10.0, 20.0, 30.0, 40.0)), BoxKey(8, (50.0, 20.0, 30.0, 40.0))]
    if with_wal_edit:
        keys.insert(1, BoxKey(4, (30.0, 20.0, 30.0, 40.0)))
    return [*keys, BoxKey(10, None, True, 0, False)]


@pytest.mark.parametrize("state", ["closed", "wal", "wal-without-shm"])
def test_read_only_folder_reads_and_refuses_edits(
    recs: Path,
    tmp_path: Path,
    read_only_view: Callable[[Path], Path],
    capsys: pytest.CaptureFixture[str],
    state: str,
) -> None:
    """closed: the database alone (read with immutable=1); wal: a WAL and -shm left by a crash (read
    in place, the WAL included); wal-without-shm: a WAL with no -shm, which SQLite cannot read in a
    read-only folder (read from a temporary copy)."""
    if state == "closed":
        _label(recs)
    else:
        p = mp.get_context("fork").Process(target=_label_and_die, args=(str(recs),))
        p.start()
        p.join(30)
        assert (recs / f"{LABELS_DB_NAME}-wal").stat().st_size > 0
        if state == "wal-without-shm":
            (recs / f"{LABELS_DB_NAME}-shm").unlink()
    before = _sha(recs)
    view = read_only_view(recs)

    s = LabelStore(view, author="carl")
    assert s.read_only and s.read_only_reason in ("its folder is not writable", "the file is not writable")
    assert s.keys(REC, 1) == _expected_keys(state != "closed")
    assert [(x.rater, x.height, x.pose, x.note) for x in load_scores(s, REC)] == [("ana", 1.0, 0.5, "fine")]
    refused = (
        f"labels database {view / LABELS_DB_NAME} is read-only ({s.read_only_reason}): edits are refused"
    )
    for edit in (
        lambda: s.set_box(REC, 1, 2, (1, 2, 3, 4)),
        lambda: s.undo(REC, session=s.history(REC)[0].session),
        lambda: s.delete_track(REC, 1),
        lambda: save_score(s, TrialScore(REC, "carl", height=0.0)),
    ):
        with pytest.raises(LabelStoreReadOnlyError) as e:
            edit()
        assert str(e.value) == refused
    assert s.keys(REC, 1) == _expected_keys(state != "closed")
    s.close()

    # the CLI: show and export work, edits are one line and exit 2
    rec = view / REC
    assert main(["labels", "show", str(rec)]) == 0
    assert f"track 1 (object): {len(_expected_keys(state != 'closed'))} keys" in capsys.readouterr().out
    out = tmp_path / "export"
    assert main(["labels", "export", str(rec), "--format", "got10k", "--out", str(out)]) == 0
    gt = (out / "groundtruth.txt").read_text().splitlines()
    assert gt[0] == "10,20,30,40" and gt[10] == "0,0,0,0" and len(gt) == N
    assert main(["scores", "summary", str(view)]) == 0
    assert main(["eval", "scores", str(view)]) == 0
    capsys.readouterr()
    src = tmp_path / "import"
    src.mkdir()
    (src / "groundtruth.txt").write_text("".join(f"{5 + i},5,20,20\n" for i in range(N)))
    assert main(["labels", "import", str(view / "other.mcap"), "--format", "got10k", str(src)]) == 2
    assert "is read-only (" in _one_line_error(capsys, "labels")
    assert main(["scores", "add", str(rec), "--rater", "carl", "--height", "1"]) == 2
    assert _one_line_error(capsys, "scores").endswith("edits are refused")
    assert _sha(recs) == before  # nothing beside the recordings was touched


def test_read_only_found_by_failing_when_access_says_writable(
    recs: Path, read_only_view: Callable[[Path], Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where os.access says writable but the file system refuses (a root-squashed share): the store
    finds out when SQLite cannot open the file for writing, and opens it read-only instead."""
    _label(recs)
    view = read_only_view(recs)
    monkeypatch.setattr(store_mod, "_unwritable", lambda _p: None)
    s = LabelStore(view)
    assert s.read_only_reason is not None and s.read_only_reason.startswith("the file system refuses writes")
    assert s.keys(REC, 1) == _expected_keys(False)
    with pytest.raises(LabelStoreReadOnlyError, match="edits are refused"):
        s.set_box(REC, 1, 1, (1, 1, 1, 1))
    s.close()


def test_read_only_folder_without_a_database_is_empty(
    recs: Path, read_only_view: Callable[[Path], Path], capsys: pytest.CaptureFixture[str]
) -> None:
    view = read_only_view(recs)
    s = LabelStore(view)
    assert s.read_only and s.tracks(REC) == [] and load_scores(s) == []
    with pytest.raises(LabelStoreReadOnlyError, match="edits are refused"):
        s.add_track(REC)
    assert main(["labels", "show", str(view / REC)]) == 0
    assert "track" not in capsys.readouterr().out.split("database")[-1]
    assert not (recs / LABELS_DB_NAME).exists()


def test_immutable_database_file_opens_read_only(recs: Path) -> None:
    """Root and an immutable file (chattr +i) in a writable folder: read in place, edits refused."""
    if os.geteuid() != 0:
        pytest.skip("chattr +i needs root")
    _label(recs)
    db = recs / LABELS_DB_NAME
    if not _sh("chattr", "+i", db):
        pytest.skip("this file system has no immutable flag")
    try:
        s = LabelStore(recs)
        assert s.read_only_reason == "the file is not writable"
        assert s.keys(REC, 1) == _expected_keys(False)
        with pytest.raises(LabelStoreReadOnlyError):
            s.set_box(REC, 1, 1, (1, 1, 1, 1))
        s.close()
    finally:
        _sh("chattr", "-i", db)


def test_explicit_read_only_and_an_older_schema(tmp_path: Path) -> None:
    """read_only=True on a version-1 file (no scores table): it is not migrated, scores read empty."""
    db = sqlite3.connect(tmp_path / LABELS_DB_NAME, isolation_level=None)
    db.execute("PRAGMA journal_mode = WAL")
    store_mod.MIGRATIONS[0](db)
    db.execute("PRAGMA user_version = 1")
    db.execute("INSERT INTO tracks VALUES ('a.mcap', 3, 'cup')")
    db.close()
    s = LabelStore(tmp_path, read_only=True)
    assert [t.track_id for t in s.tracks("a.mcap")] == [3] and load_scores(s) == []
    assert s.schema_version() == 1
    with pytest.raises(LabelStoreReadOnlyError, match=r"read-only \(opened read-only\)"):
        s.set_box("a.mcap", 3, 0, (1, 1, 1, 1))
    s.close()
    assert LabelStore(tmp_path).schema_version() == store_mod.SCHEMA_VERSION  # writable: migrated


# --- a full disk ---------------------------------------------------------------------------------------
def _fill_until_full(s: LabelStore, start: int) -> tuple[list[int], LabelStoreError]:
    acknowledged: list[int] = []
    for i in range(start, start + 100000):
        try:
            s.set_box("a.mcap", 1, i, (i % 500, 7, 11, 13))
        except LabelStoreError as e:
            return acknowledged, e
        acknowledged.append(i)
    raise AssertionError("the disk never filled")


def _frames(s: LabelStore) -> list[int]:
    return [k.frame for k in s.keys("a.mcap", 1)]


def test_full_disk_on_a_small_tmpfs(tmp_path: Path) -> None:
    """A real full disk: a 1 MiB tmpfs with a file filling what the database does not use."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path / "small"
    mnt.mkdir()
    if not _sh("mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", mnt):
        pytest.skip("cannot mount a tmpfs here")
    try:
        s = LabelStore(mnt, author="ana")
        for i in range(5):
            s.set_box("a.mcap", 1, i, (i, 7, 11, 13))
        fd = os.open(mnt / "filler", os.O_WRONLY | os.O_CREAT)
        try:
            with pytest.raises(OSError, match="No space left"):
                while True:
                    os.write(fd, b"\0" * 4096)
        finally:
            os.close(fd)
        acknowledged, err = _fill_until_full(s, 5)
        acknowledged = list(range(5)) + acknowledged
        msg = str(err)
        assert isinstance(err, LabelStoreFullError), msg
        assert msg.startswith(f"labels database {mnt / LABELS_DB_NAME}: disk full while saving the edit")
        assert "cannot rollback" not in msg and "earlier edits are kept" in msg
        failed = acknowledged[-1] + 1
        assert _frames(s) == acknowledged  # nothing acknowledged lost, the failed edit not half-saved
        other = LabelStore(mnt)  # another connection, while the disk is still full
        assert _frames(other) == acknowledged
        with pytest.raises(LabelStoreFullError):
            s.set_box("a.mcap", 1, failed, (1, 1, 1, 1))
        (mnt / "filler").unlink()
        s.set_box("a.mcap", 1, failed, (1, 1, 1, 1))  # room again: edits work
        assert s.undo("a.mcap") is not None
        s.close()
        other.close()
        again = LabelStore(mnt)
        assert _frames(again) == acknowledged
        assert again.history("a.mcap")[0].state == "undone"
        again.close()
    finally:
        _sh("umount", "-l", mnt)


def test_full_database_by_page_limit(tmp_path: Path) -> None:
    """SQLITE_FULL without root: the connection's page limit (max_page_count) is reached."""
    s = LabelStore(tmp_path, author="ana")
    s.set_box("a.mcap", 1, 0, (0, 7, 11, 13))
    pages = s._conn().execute("PRAGMA page_count").fetchone()[0]
    s._conn().execute(f"PRAGMA max_page_count = {pages + 1}")
    acknowledged, err = _fill_until_full(s, 1)
    assert isinstance(err, LabelStoreFullError)
    assert str(err) == (
        f"labels database {tmp_path / LABELS_DB_NAME}: disk full while saving the edit 'draw box' of "
        "a.mcap: not saved (earlier edits are kept); free some space and retry"
    )
    assert isinstance(err.__cause__, sqlite3.OperationalError)
    assert _frames(s) == [0, *acknowledged]
    assert not s._conn().in_transaction
    with pytest.raises(LabelStoreFullError):
        s.copy_forward("a.mcap", 1, 0, n=50)
    s.close()
    again = LabelStore(tmp_path)  # a new connection has no page limit
    assert _frames(again) == [0, *acknowledged]
    again.set_box("a.mcap", 1, 999, (1, 1, 1, 1))
    assert len(again.history("a.mcap")) == len(acknowledged) + 2


# --- broken and busy databases on the CLI ---------------------------------------------------------------
def _garbage(db: Path) -> None:
    db.write_bytes(b"this is not a database at all " * 200)


def _directory(db: Path) -> None:
    db.mkdir()


def _no_tables(db: Path) -> None:
    c = sqlite3.connect(db)
    c.execute("PRAGMA journal_mode = WAL")
    c.execute(f"PRAGMA user_version = {store_mod.SCHEMA_VERSION}")
    c.close()


def _truncated(db: Path) -> None:
    _label(db.parent)
    data = db.read_bytes()
    db.write_bytes(data[: len(data) // 2])


def _newer(db: Path) -> None:
    _label(db.parent)
    c = sqlite3.connect(db)
    c.execute("PRAGMA user_version = 99")
    c.close()


BROKEN = {
    "garbage": (_garbage, "is not a label database"),
    "directory": (_directory, "cannot be opened"),
    "no-tables": (_no_tables, "no such table"),
    "truncated": (_truncated, "is damaged or not a label database"),
    "newer": (_newer, "has schema version 99, newer than"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_database_is_one_line_on_every_command(
    recs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    make, expect = BROKEN[case]
    make(recs / LABELS_DB_NAME)
    rec = str(recs / REC)
    src = tmp_path / "import"
    src.mkdir()
    (src / "groundtruth.txt").write_text("".join(f"{5 + i},5,20,20\n" for i in range(N)))
    commands = [
        ["labels", "show", rec],
        ["labels", "export", rec, "--format", "got10k", "--out", str(tmp_path / "out")],
        ["labels", "import", rec, "--format", "got10k", str(src)],
        ["scores", "summary", str(recs)],
        ["scores", "export", str(recs), "--out", str(tmp_path / "s.csv")],
        ["scores", "add", rec, "--rater", "ana", "--height", "1"],
        ["eval", "scores", str(recs)],
    ]
    for argv in commands:
        capsys.readouterr()
        assert main(argv) == 2, argv
        line = _one_line_error(capsys, argv[0])
        assert expect in line and str(recs / LABELS_DB_NAME) in line, (argv, line)


def test_busy_database_waits_then_says_so(
    recs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Another program holds the write lock: readers go on (WAL), a writer waits the busy timeout and
    then fails with one line; once the lock goes, it works."""
    _label(recs)
    monkeypatch.setattr(store_mod, "BUSY_TIMEOUT_S", 0.5)
    holder = sqlite3.connect(recs / LABELS_DB_NAME, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        rec = str(recs / REC)
        assert main(["labels", "show", rec]) == 0
        assert main(["scores", "summary", str(recs)]) == 0
        capsys.readouterr()
        t0 = time.monotonic()
        assert main(["scores", "add", rec, "--rater", "ben", "--depth", "1"]) == 2
        waited = time.monotonic() - t0
        line = _one_line_error(capsys, "scores")
        assert line.endswith(
            f"labels database {recs / LABELS_DB_NAME} is busy: another program held it locked for over "
            "0.5 s while saving the edit 'score' of scene.mcap; try again"
        )
        assert waited >= 0.45
        s = LabelStore(recs)
        with pytest.raises(LabelStoreBusyError):
            s.set_box(REC, 1, 3, (1, 1, 1, 1))
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    s.set_box(REC, 1, 3, (1, 1, 1, 1))
    assert main(["scores", "add", rec, "--rater", "ben", "--depth", "1"]) == 0


def test_integer_too_large_for_sqlite_is_a_label_store_error(tmp_path: Path) -> None:
    s = LabelStore(tmp_path)
    with pytest.raises(LabelStoreError, match="a number too large to store while saving the edit 'set key'"):
        s.set_key("a.mcap", 1, BoxKey(2**70, (1, 1, 1, 1)))
    assert s.tracks("a.mcap") == []  # the track the edit made first was rolled back with it


# --- the dashboard on a read-only folder ----------------------------------------------------------------
def test_dashboard_on_a_read_only_folder_shows_labels_and_refuses_edits(
    tmp_path: Path, read_only_view: Callable[[Path], Path]
) -> None:
    """The Labels and Scores panels read the labels of a read-only folder; the tab is told once that
    edits are refused, and each refused edit (a box, a score) is a notification, with no change."""
    pytest.importorskip("websockets")
    from app.server.main import Dashboard
    from app.server.state import ServerConfig
    from tests.server_support import ViserTestClient, write_recording

    src = tmp_path / "dash"
    write_recording(src / REC, frames=12, width=320, height=240)
    _label(src)
    before = _sha(src)
    view = read_only_view(src)
    d = Dashboard(ServerConfig(recordings_dir=view, port=0, initial_recording=REC)).start()
    c = ViserTestClient(d.port)
    try:

        def notes() -> list[str]:
            return [
                f"{m['props']['title']}: {m['props']['body']}" for m in c.of_type("NotificationShowMessage")
            ]

        def tab_of(name: str) -> Any:
            states = list(d.app.client_states())
            return states[0].extras.get(name) if states else None

        labels = c.wait_for(lambda: tab_of("labels"), 60, what="the labels panel")
        scores = c.wait_for(lambda: tab_of("scores"), 60, what="the scores panel")
        c.wait_for(lambda: labels.rec == REC and scores.rec == REC, 60, what="the recording to open")
        assert labels.store.read_only
        c.wait_for(lambda: any("edits are refused" in n for n in notes()), what="the read-only notice")
        assert [k.frame for k in labels.store.keys(REC, 1)] == [0, 8, 10]
        summary = c.wait_for(lambda: [m for m in c.markdowns() if "| all |" in m], what="the summary")[0]
        assert "| all | all | 1 | 100.0 | - | - | 50.0 | 75.0 |" in summary  # read from the folder

        n0 = len(notes())
        labels.set_box((5.0, 5.0, 20.0, 20.0))
        c.wait_for(lambda: len(notes()) > n0, what="a notification for the refused box")
        assert notes()[-1].startswith("Labels: draw box: labels database ") and "is read-only" in notes()[-1]
        n1 = len(notes())
        c.set_value("Depth score", "1 right")
        c.wait_for(lambda: len(notes()) > n1, what="a notification for the refused score")
        assert notes()[-1].startswith("Scores: labels database ") and notes()[-1].endswith(
            "edits are refused"
        )
        assert [k.frame for k in labels.store.keys(REC, 1)] == [0, 8, 10]
        assert [s.depth for s in load_scores(scores.store)] == [None]
        assert not any("Traceback" in n for n in notes())
    finally:
        c.close()
        d.stop()
    assert _sha(src) == before


@pytest.mark.parametrize(
    ("sql", "command", "expect"),
    [
        (
            "UPDATE scores SET rater = ' '",
            "scores",
            "by ' ' is damaged (a score of scene.mcap needs the rater's name)",
        ),
        ("UPDATE scores SET height = 0.3", "scores", "by 'ana' is damaged (height score 0.3 must be one of"),
        ("UPDATE scores SET span_start = 'early'", "scores", "is damaged (invalid literal for int()"),
        (
            "UPDATE box_keys SET x = NULL WHERE frame = 8",
            "labels",
            "the key of scene.mcap track 1 frame 8 is damaged",
        ),
        ("UPDATE tracks SET track_id = 'one'", "labels", "a damaged row while reading tracks"),
    ],
)
def test_rows_written_by_something_else_are_one_line(
    recs: Path, capsys: pytest.CaptureFixture[str], sql: str, command: str, expect: str
) -> None:
    """A database edited by another program (or by hand) with rows that do not decode."""
    _label(recs)
    db = sqlite3.connect(recs / LABELS_DB_NAME)
    db.execute(sql)
    db.commit()
    db.close()
    argv = ["scores", "summary", str(recs)] if command == "scores" else ["labels", "show", str(recs / REC)]
    capsys.readouterr()
    assert main(argv) == 2
    line = _one_line_error(capsys, command)
    assert f"labels database {recs / LABELS_DB_NAME}: " in line and expect in line, line
