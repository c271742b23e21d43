"""The label store: edits, history, undo/redo, migrations, concurrent writers, on both engines.

``folder`` is parametrized: SQLite (the file beside the recordings) and PostgreSQL (a fresh schema of
the session's throwaway cluster, through ``$HANDOVER_STUDIO_LABELS_DB``); the tests that open the SQLite
file themselves use ``sqlite_folder``.
"""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

import pytest

from app.constants import LABELS_DB_NAME
from app.labels import store as store_mod
from app.labels.boxes import BoxKey
from app.labels.store import LabelConflictError, LabelStore, open_store_for

REC = "run1.mcap"


@pytest.fixture()
def sqlite_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.delenv(store_mod.DB_ENV, raising=False)
    (tmp_path / REC).write_bytes(b"not really an mcap, but it must stay byte for byte the same")
    return tmp_path


@pytest.fixture(params=["sqlite", "postgresql"])
def folder(request: pytest.FixtureRequest, sqlite_folder: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    if request.param == "postgresql":
        monkeypatch.setenv(store_mod.DB_ENV, request.getfixturevalue("pg_url"))
    return sqlite_folder


def test_edits_are_logged_with_author(folder: Path) -> None:
    s = LabelStore(folder, author="ana")
    s.set_box(REC, 1, 0, (10, 20, 30, 40))
    s.set_box(REC, 1, 10, (110, 20, 30, 40))
    assert s.label_at(REC, 1, 5).box_xywh == (60.0, 20.0, 30.0, 40.0)  # type: ignore[union-attr]
    hist = s.history(REC)
    assert [e.op for e in hist] == ["draw box", "draw box"]
    assert {e.author for e in hist} == {"ana"}
    assert hist[0].t_ns >= hist[1].t_ns > 0
    assert s.schema_version() == store_mod.SCHEMA_VERSION
    assert s.engine == ("postgresql" if store_mod.DB_ENV in __import__("os").environ else "sqlite")
    assert (folder / REC).read_bytes().startswith(b"not really an mcap")


def test_sqlite_file_is_wal(sqlite_folder: Path) -> None:
    folder = sqlite_folder
    s = LabelStore(folder, author="ana")
    s.set_box(REC, 1, 0, (10, 20, 30, 40))
    s.set_box(REC, 1, 10, (110, 20, 30, 40))
    assert s.label_at(REC, 1, 5).box_xywh == (60.0, 20.0, 30.0, 40.0)  # type: ignore[union-attr]
    hist = s.history(REC)
    assert [e.op for e in hist] == ["draw box", "draw box"]
    assert {e.author for e in hist} == {"ana"}
    assert hist[0].t_ns >= hist[1].t_ns > 0
    db = sqlite3.connect(folder / LABELS_DB_NAME)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("SELECT author FROM box_keys WHERE frame = 10").fetchone()[0] == "ana"
    assert s.schema_version() == store_mod.SCHEMA_VERSION
    assert (folder / REC).read_bytes().startswith(b"not really an mcap")


def test_undo_redo_and_new_edit_clears_redo(folder: Path) -> None:
    s = LabelStore(folder, author="ana")
    s.set_box(REC, 1, 0, (10, 20, 30, 40))
    s.set_box(REC, 1, 0, (12, 20, 30, 40))
    s.copy_forward(REC, 1, 0, n=3)
    assert [k.frame for k in s.keys(REC, 1)] == [0, 1, 2, 3]
    assert s.undo(REC) is not None  # the whole copy forward is one step
    assert [k.frame for k in s.keys(REC, 1)] == [0]
    s.undo(REC)
    assert s.keys(REC, 1)[0].box_xywh == (10.0, 20.0, 30.0, 40.0)
    s.redo(REC)
    assert s.keys(REC, 1)[0].box_xywh == (12.0, 20.0, 30.0, 40.0)
    s.mark_absent(REC, 1, 5)
    assert s.redo(REC) is None  # the redo chain died with the new edit
    assert s.label_at(REC, 1, 7).absent  # type: ignore[union-attr]
    s.undo(REC)
    s.undo(REC)
    s.undo(REC)
    assert s.keys(REC, 1) == [] and s.undo(REC) is None
    assert [e.state for e in s.history(REC)][:1] == ["undone"]


def test_undo_is_per_session_and_refuses_conflicts(folder: Path) -> None:
    a = LabelStore(folder, author="ana", session="tab-a")
    b = LabelStore(folder, author="ben", session="tab-b")
    a.set_box(REC, 1, 0, (10, 20, 30, 40))
    b.set_box(REC, 1, 5, (50, 20, 30, 40))
    assert a.undo(REC) is not None  # undoes ana's frame 0 only
    assert [k.frame for k in b.keys(REC, 1)] == [5]
    a.redo(REC)
    b.set_box(REC, 1, 0, (11, 20, 30, 40))  # ben overwrites ana's key
    with pytest.raises(LabelConflictError, match="changed since"):
        a.undo(REC)
    assert b.keys(REC, 1)[0].box_xywh == (11.0, 20.0, 30.0, 40.0)


def test_accept_clears_machine_flags(folder: Path) -> None:
    s = LabelStore(folder)
    s.set_keys(REC, 1, [BoxKey(i, (i, 0, 10, 10), machine=True) for i in range(5)], op="propagate")
    assert s.label_at(REC, 1, 2).machine  # type: ignore[union-attr]
    assert s.accept(REC, 1, [0, 1]) == 2
    assert [k.machine for k in s.keys(REC, 1)] == [False, False, True, True, True]
    assert s.accept(REC, 1) == 3
    assert not any(k.machine for k in s.keys(REC, 1))


def test_occluded_cover_and_keyframe(folder: Path) -> None:
    s = LabelStore(folder)
    s.set_box(REC, 1, 0, (0, 0, 10, 10))
    s.set_box(REC, 1, 10, (10, 0, 10, 10))
    s.make_keyframe(REC, 1, 4)
    s.set_cover(REC, 1, 4, 3)
    lab = s.label_at(REC, 1, 6)
    assert lab is not None and lab.cover == 3 and lab.occluded and lab.box_xywh == (6.0, 0.0, 10.0, 10.0)


def test_migration_from_version_1(sqlite_folder: Path) -> None:
    folder = sqlite_folder
    db = sqlite3.connect(folder / LABELS_DB_NAME)
    store_mod.MIGRATIONS[0](db)
    db.execute("PRAGMA user_version = 1")
    db.execute("INSERT INTO tracks VALUES ('run1.mcap', 1, 'cup')")
    db.execute(
        "INSERT INTO box_keys (recording, track_id, frame, x, y, w, h) VALUES ('run1.mcap', 1, 3, 1, 2, 3, 4)"
    )
    db.commit()
    db.close()
    s = LabelStore(folder)
    assert s.schema_version() == 2
    assert s.keys(REC, 1) == [BoxKey(3, (1, 2, 3, 4))]
    assert s.tracks(REC)[0].label == "cup"
    assert s.score_rows() == []


def test_newer_schema_is_refused(sqlite_folder: Path) -> None:
    folder = sqlite_folder
    db = sqlite3.connect(folder / LABELS_DB_NAME)
    db.execute("PRAGMA user_version = 99")
    db.commit()
    db.close()
    with pytest.raises(store_mod.LabelError, match="newer"):
        LabelStore(folder)


def test_two_clients_concurrently_see_each_others_edits(folder: Path) -> None:
    a = LabelStore(folder, author="ana")
    b = LabelStore(folder, author="ben")
    seen: list[int] = []
    a.subscribe(lambda rec, rev: seen.append(rev))
    errors: list[BaseException] = []

    def work(s: LabelStore, track: int) -> None:
        try:
            for f in range(60):
                s.set_box(REC, track, f, (f, track, 10, 10))
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=work, args=(a, 1)), threading.Thread(target=work, args=(b, 2))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert len(a.keys(REC, 2)) == 60 and len(b.keys(REC, 1)) == 60
    assert a.revision(REC) == b.revision(REC) == 120
    assert sorted(seen) == list(range(1, 121))  # every commit of both stores, once
    assert {e.author for e in a.history(REC)} == {"ana", "ben"}


def test_open_store_for_finds_folder_database(folder: Path) -> None:
    sub = folder / "day1"
    sub.mkdir()
    (sub / "x.mcap").write_bytes(b"x")
    LabelStore(folder).ensure_track("day1/x.mcap")
    s, key = open_store_for(sub / "x.mcap")
    assert s.folder == folder.resolve() and key == "day1/x.mcap"
    with pytest.raises(store_mod.LabelError, match="not under"):
        s.recording_key(Path("/elsewhere/y.mcap"))
