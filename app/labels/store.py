"""The label store: one SQLite database per recordings folder, beside the recordings (never inside them),
or a PostgreSQL database a team shares (``db="postgresql://..."``: :mod:`app.labels.store_pg`, the same
interface, schema and SQL).

- WAL mode, so several tabs (threads) and processes read while one writes; ``busy_timeout``
  (:data:`BUSY_TIMEOUT_S`, set first on every connection) makes a writer wait for another instead of
  failing. A new database is built under a temporary name and linked into place, so openers racing on
  a new folder never see a half-made file; switching an existing file to WAL is retried while busy.
- A database that cannot be written (a read-only folder, mount or file) opens read-only: reading and
  exporting work, every edit raises :class:`LabelStoreReadOnlyError`.
- Every SQLite error becomes a :class:`LabelStoreError` naming the database and the problem (disk full,
  I/O error, busy, damaged); an edit that fails is rolled back whole, and earlier edits are kept.
- Every edit is one transaction (``BEGIN IMMEDIATE`` .. ``COMMIT``) that writes the changed rows and
  one row of ``edits`` holding the author, the time, the operation and each row's before/after
  image. Undo applies the before images of the latest live edit of a session, redo the after images;
  both refuse (:class:`LabelConflictError`) when someone else changed the rows since.
- ``PRAGMA user_version`` is the schema version; :data:`MIGRATIONS` bring an older file up to date.
- A per-recording revision counter, bumped by every transaction, lets other tabs and processes see
  that something changed (``revision()``); listeners (``subscribe``) are called after each commit: at
  once for this process's, and through a watcher thread polling ``PRAGMA data_version`` for other
  processes' (another dashboard, the CLI).

Recordings are addressed by their path relative to the folder (``"sub/run1.mcap"``).

Why this file is long: :class:`LabelStore` is one transaction discipline (each edit, its history row and
the revision bump in one transaction; undo and redo against the stored before/after images) over one
schema, and :class:`app.labels.store_pg.PgLabelStore` subclasses it to run the same SQL on PostgreSQL.
Cutting the class apart would scatter the SQL both engines share; what stands beside it (the
migrations to a database, the throwaway cluster, the PostgreSQL connection) has its own module.
"""

from __future__ import annotations

import contextlib
import functools
import getpass
import json
import os
import random
import shutil
import sqlite3
import tempfile
import threading
import time
import urllib.parse
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Concatenate, ParamSpec, TypeVar, cast

from app.constants import LABELS_DB_NAME
from app.labels.boxes import BoxKey, FrameLabel, LabelError, quantize_box, resolve, resolve_frame

SCHEMA_VERSION = 2
BUSY_TIMEOUT_S = 5.0  # how long a connection waits for another one's lock before giving up


_LISTENERS: dict[str, list[Callable[[str, int], None]]] = {}
_LISTENERS_LOCK = threading.Lock()
# Revisions this process committed (database key -> recording -> revisions), which its listeners are
# called for directly: the watcher of other processes' commits skips them.
_OWN_REVS: dict[str, dict[str, set[int]]] = {}


class LabelConflictError(LabelError):
    """Undo/redo of an edit whose rows someone else has changed since."""


class LabelStoreError(LabelError):
    """The label database cannot be read or written: busy, read-only, full, I/O error, damaged."""


class LabelStoreReadOnlyError(LabelStoreError):
    """An edit of a database opened read-only (or one the file system refuses to write)."""


class LabelStoreFullError(LabelStoreError):
    """The disk (or the database's size limit) is full: the edit was not saved, earlier ones are kept."""


class LabelStoreBusyError(LabelStoreError):
    """Another connection held the database locked for longer than the busy timeout."""


_OPENING = "opening it"


def storage_error(
    db_path: str | Path, error: BaseException, doing: str, busy_timeout_s: float | None = None
) -> LabelStoreError:
    """``error`` (an ``sqlite3.Error``, or the ``OverflowError`` of a too large integer) as one clear
    line naming the database, what was being done and the problem."""
    where = f"labels database {db_path}"
    msg = str(error) or type(error).__name__
    if isinstance(error, OverflowError):
        return LabelStoreError(f"{where}: a number too large to store while {doing} ({msg})")
    code = int(getattr(error, "sqlite_errorcode", -1) or -1) & 0xFF
    name = str(getattr(error, "sqlite_errorname", "") or "")
    low = msg.lower()
    if code == sqlite3.SQLITE_FULL or "database or disk is full" in low:
        return LabelStoreFullError(
            f"{where}: disk full while {doing}: not saved (earlier edits are kept); free some space and retry"
        )
    if code == sqlite3.SQLITE_IOERR or "disk i/o error" in low:
        return LabelStoreError(
            f"{where}: I/O error ({name or msg}) while {doing}: not saved (earlier edits are kept)"
        )
    if code == sqlite3.SQLITE_READONLY or "readonly database" in low:
        return LabelStoreReadOnlyError(f"{where} is read-only: edits are refused ({msg})")
    if code in (sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED) or "database is locked" in low:
        return LabelStoreBusyError(
            f"{where} is busy: another program held it locked for over "
            f"{BUSY_TIMEOUT_S if busy_timeout_s is None else busy_timeout_s:g} s while "
            f"{doing}; try again"
        )
    if code in (sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB) or "malformed" in low:
        return LabelStoreError(f"{where} is damaged or not a label database ({msg}) while {doing}")
    if code in (sqlite3.SQLITE_CANTOPEN, sqlite3.SQLITE_PERM):
        return LabelStoreError(
            f"{where} cannot be opened ({msg})" + ("" if doing == _OPENING else f" while {doing}")
        )
    return LabelStoreError(f"{where}: {msg} while {doing}")


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _guarded(
    doing: str,
) -> Callable[[Callable[Concatenate[LabelStore, _P], _R]], Callable[Concatenate[LabelStore, _P], _R]]:
    """Turn the engine's errors of a store method into :class:`LabelStoreError` (one clear line)."""

    def deco(fn: Callable[Concatenate[LabelStore, _P], _R]) -> Callable[Concatenate[LabelStore, _P], _R]:
        @functools.wraps(fn)
        def wrapper(self: LabelStore, *args: _P.args, **kwargs: _P.kwargs) -> _R:
            try:
                return fn(self, *args, **kwargs)
            except LabelError:
                raise
            except Exception as e:
                if isinstance(e, (OverflowError, *self.engine_errors)):
                    raise self.storage_error(e, doing) from e
                if isinstance(e, TypeError | ValueError):  # a row that does not decode: written elsewhere
                    raise LabelStoreError(
                        f"labels database {self.db_path}: a damaged row while {doing} ({e})"
                    ) from e
                raise

        return wrapper

    return deco


def _is_busy(error: sqlite3.Error) -> bool:
    code = int(getattr(error, "sqlite_errorcode", -1) or -1) & 0xFF
    return code in (sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED) or "database is locked" in str(error).lower()


def _retry_busy(fn: Callable[[], _R], timeout_s: float) -> _R:
    """``fn()``, again while SQLite answers busy without waiting (as switching to WAL can), up to
    ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return fn()
        except sqlite3.OperationalError as e:
            if not _is_busy(e) or time.monotonic() > deadline:
                raise
        time.sleep(random.uniform(0.002, 0.02))


def _rollback(db: Any) -> None:
    """Roll back the open transaction, if SQLite has not already (it does on a full disk)."""
    if db.in_transaction:
        with contextlib.suppress(Exception):  # the engine's error: the connection may be gone too
            db.execute("ROLLBACK")


def _run_script(db: sqlite3.Connection, script: str) -> None:
    # executescript() would COMMIT the migration's transaction halfway; run statement by statement.
    for stmt in script.split(";"):
        if stmt.strip():
            db.execute(stmt)


class _TempSchema:
    """A connection seen by a migration as one that creates its tables as TEMP tables: the schema a
    read-only connection to an older file lacks, empty, for this connection only."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db

    def execute(self, sql: str, *args: Any) -> sqlite3.Cursor:
        stmt = sql.lstrip()
        if stmt.upper().startswith("CREATE TABLE"):
            stmt = "CREATE TEMP TABLE" + stmt[len("CREATE TABLE") :]
        return self.db.execute(stmt, *args)


def _unwritable(db_path: Path) -> str | None:
    """Why the database cannot be written where it is (None when it can), as the file system says.

    ``os.access`` answers for the effective user, and is false even for root on a read-only mount or
    an immutable file.
    """
    folder = db_path.parent
    if not folder.is_dir():
        return None  # opening it fails, and says so
    if db_path.exists():
        if not os.access(db_path, os.W_OK):
            return "the file is not writable"
        for side in ("-wal", "-shm"):
            p = Path(f"{db_path}{side}")
            if p.exists() and not os.access(p, os.W_OK):
                return f"{p.name} is not writable"
    if not os.access(folder, os.W_OK | os.X_OK):
        return "its folder is not writable"
    return None


def _v1(db: sqlite3.Connection) -> None:
    _run_script(
        db,
        """
        CREATE TABLE tracks (
            recording TEXT NOT NULL, track_id INTEGER NOT NULL, label TEXT NOT NULL DEFAULT 'object',
            PRIMARY KEY (recording, track_id));
        CREATE TABLE box_keys (
            recording TEXT NOT NULL, track_id INTEGER NOT NULL, frame INTEGER NOT NULL,
            x REAL, y REAL, w REAL, h REAL, absent INTEGER NOT NULL DEFAULT 0,
            cover INTEGER NOT NULL DEFAULT 8, machine INTEGER NOT NULL DEFAULT 0,
            author TEXT NOT NULL DEFAULT '', t_ns INTEGER NOT NULL DEFAULT 0,
            PRIMARY KEY (recording, track_id, frame));
        CREATE TABLE edits (
            id INTEGER PRIMARY KEY AUTOINCREMENT, recording TEXT NOT NULL, author TEXT NOT NULL,
            session TEXT NOT NULL, t_ns INTEGER NOT NULL, op TEXT NOT NULL, changes TEXT NOT NULL,
            state INTEGER NOT NULL DEFAULT 0);
        CREATE INDEX edits_by_session ON edits (recording, session, state, id);
        CREATE TABLE revisions (recording TEXT PRIMARY KEY, rev INTEGER NOT NULL);
        """,
    )


def _v2(db: sqlite3.Connection) -> None:
    _run_script(
        db,
        """
        CREATE TABLE scores (
            recording TEXT NOT NULL, span_start INTEGER NOT NULL, span_end INTEGER NOT NULL,
            rater TEXT NOT NULL, height REAL, depth REAL, object REAL, pose REAL,
            note TEXT NOT NULL DEFAULT '', attr_pose TEXT NOT NULL DEFAULT '',
            attr_object TEXT NOT NULL DEFAULT '', attr_height TEXT NOT NULL DEFAULT '',
            attr_depth TEXT NOT NULL DEFAULT '', author TEXT NOT NULL DEFAULT '',
            t_ns INTEGER NOT NULL DEFAULT 0,
            PRIMARY KEY (recording, span_start, span_end, rater));
        """,
    )


# MIGRATIONS[i] takes a database at version i to version i + 1.
MIGRATIONS: tuple[Callable[[sqlite3.Connection], None], ...] = (_v1, _v2)

# table -> (key columns, value columns): the rows edits log and undo restores.
_TABLES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "tracks": (("recording", "track_id"), ("label",)),
    "box_keys": (
        ("recording", "track_id", "frame"),
        ("x", "y", "w", "h", "absent", "cover", "machine", "author", "t_ns"),
    ),
    "scores": (
        ("recording", "span_start", "span_end", "rater"),
        (
            "height",
            "depth",
            "object",
            "pose",
            "note",
            "attr_pose",
            "attr_object",
            "attr_height",
            "attr_depth",
            "author",
            "t_ns",
        ),
    ),
}
# Columns that say who and when, not what: ignored when undo checks for conflicting changes.
_STAMP_COLUMNS = {"author", "t_ns"}


@dataclass(frozen=True)
class Track:
    recording: str
    track_id: int
    label: str


@dataclass(frozen=True)
class Edit:
    id: int
    recording: str
    author: str
    session: str
    t_ns: int
    op: str
    n_rows: int
    state: str  # "live", "undone", "dead" (undone, then superseded by a new edit)


_STATES = {0: "live", 1: "undone", 2: "dead"}


def default_author() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 - no user database in some containers
        return "operator"


def db_path_for(folder: str | Path) -> Path:
    return Path(folder) / LABELS_DB_NAME


DB_ENV = "HANDOVER_STUDIO_LABELS_DB"


def parse_db(db: str | None) -> tuple[str, str | None]:
    """``(engine, where)`` of a ``--labels-db`` value (``None``: ``$HANDOVER_STUDIO_LABELS_DB``, else the
    SQLite file beside the recordings, ``("sqlite", None)``).

    ``sqlite:PATH`` or a plain path is a SQLite file; ``postgresql://...`` (or ``postgres://``) a
    PostgreSQL database. Anything else with a scheme is refused with one line naming the valid ones."""
    if db is None:
        db = os.environ.get(DB_ENV) or None
    if db is None or not db.strip():
        return "sqlite", None
    text = db.strip()
    if text.startswith(("postgresql://", "postgres://")):
        return "postgresql", text
    if text.startswith("sqlite:"):
        rest = text[len("sqlite:") :]
        rest = rest[2:] if rest.startswith("//") else rest
        if not rest:
            raise LabelError(f"labels database {db!r}: sqlite: needs a path (sqlite:PATH)")
        return "sqlite", rest
    scheme = text.split("://", 1)[0] if "://" in text else ""
    if scheme:
        raise LabelError(
            f"labels database {db!r}: unknown kind {scheme!r}; use sqlite:PATH or postgresql://user@host:port/db"
        )
    return "sqlite", text


class _Tx:
    """The open transaction of one edit: ``put`` rows; the edit row is written on exit."""

    def __init__(self, store: LabelStore, db: Any, recording: str) -> None:
        self.store = store
        self.db = db
        self.recording = recording
        self.changes: list[dict[str, Any]] = []
        self.t_ns = time.time_ns()

    def get(self, table: str, key: dict[str, Any]) -> dict[str, Any] | None:
        return _get_row(self.db, table, key)

    def put(self, table: str, key: dict[str, Any], values: dict[str, Any] | None) -> None:
        """Write (or with ``None`` delete) one row, remembering its before image for undo."""
        before = _get_row(self.db, table, key)
        after = None
        if values is not None:
            after = {**values}
            if "author" in _TABLES[table][1]:
                after.setdefault("author", self.store.author)
                after.setdefault("t_ns", self.t_ns)
        if _strip(before) == _strip(after) and (before is None) == (after is None):
            return
        _set_row(self.db, table, key, after)
        self.changes.append({"table": table, "key": key, "before": before, "after": after})


def _strip(row: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if row is None else {k: v for k, v in row.items() if k not in _STAMP_COLUMNS}


def _get_row(db: Any, table: str, key: dict[str, Any]) -> dict[str, Any] | None:
    kcols, vcols = _TABLES[table]
    where = " AND ".join(f"{c} = ?" for c in kcols)
    row = db.execute(
        f"SELECT {', '.join(vcols)} FROM {table} WHERE {where}", [key[c] for c in kcols]
    ).fetchone()
    return None if row is None else dict(zip(vcols, row, strict=True))


def _set_row(db: Any, table: str, key: dict[str, Any], values: dict[str, Any] | None) -> None:
    kcols, vcols = _TABLES[table]
    if values is None:
        where = " AND ".join(f"{c} = ?" for c in kcols)
        db.execute(f"DELETE FROM {table} WHERE {where}", [key[c] for c in kcols])
        return
    cols = kcols + tuple(c for c in vcols if c in values)
    params = [key[c] for c in kcols] + [values[c] for c in cols[len(kcols) :]]
    if getattr(db, "dialect", "sqlite") == "postgresql":
        # EXCLUDED holds the defaults of the columns not given: the whole row is replaced, as SQLite's
        # INSERT OR REPLACE does
        db.execute(
            f"INSERT INTO {table} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))}) "
            f"ON CONFLICT ({', '.join(kcols)}) DO UPDATE SET "
            + ", ".join(f"{c} = EXCLUDED.{c}" for c in vcols),
            params,
        )
        return
    db.execute(
        f"INSERT OR REPLACE INTO {table} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})", params
    )


class LabelStore:
    """Labels and scores of the recordings in one folder.

    ``author`` is written on every edit; ``session`` scopes undo/redo (one per browser tab; by default
    one per store object). Thread-safe: each thread gets its own SQLite connection.

    ``read_only``: ``None`` (default) opens read-only when the database (or, for a new one, the
    folder) cannot be written, ``True`` always, ``False`` never. :attr:`read_only_reason` says why.

    ``db``: where the labels live: ``None`` (default: ``$HANDOVER_STUDIO_LABELS_DB``, else the SQLite
    file beside the recordings), ``sqlite:PATH`` (or a plain path) or ``postgresql://user@host:port/db``,
    which makes a :class:`app.labels.store_pg.PgLabelStore` (same interface, same schema).
    """

    engine = "sqlite"
    engine_errors: tuple[type[BaseException], ...] = (sqlite3.Error,)

    def __new__(cls, folder: str | Path, *args: Any, db: str | None = None, **kwargs: Any) -> LabelStore:
        if cls is LabelStore and kwargs.get("db_path") is None:
            kind, _where = parse_db(db)
            if kind == "postgresql":
                from app.labels.store_pg import PgLabelStore

                return object.__new__(PgLabelStore)
        return object.__new__(cls)

    def __init__(
        self,
        folder: str | Path,
        *,
        author: str | None = None,
        session: str | None = None,
        db_path: str | Path | None = None,
        read_only: bool | None = None,
        busy_timeout_s: float | None = None,
        db: str | None = None,
    ) -> None:
        self.folder = Path(folder).resolve()
        if not self.folder.is_dir():
            raise LabelError(f"recordings folder {self.folder} does not exist")
        if db_path is None:
            kind, where = parse_db(db)
            db_path = where if kind == "sqlite" else None
        self.db_path = Path(db_path) if db_path is not None else db_path_for(self.folder)
        self.author = author or default_author()
        self.session = session or uuid.uuid4().hex[:12]
        self.busy_timeout_s = BUSY_TIMEOUT_S if busy_timeout_s is None else float(busy_timeout_s)
        self._local = threading.local()
        self._lock = threading.Lock()
        self._all_conns: list[Any] = []
        self._ro_uri: str | None = None  # how read-only connections open the file (decided once)
        self._snapshot_dir: str | None = None
        if read_only:
            self.read_only_reason: str | None = "opened read-only"
        elif read_only is None:
            self.read_only_reason = _unwritable(self.db_path)
        else:
            self.read_only_reason = None
        try:
            if self.read_only_reason is None:
                self._create_if_missing()
            try:
                self._migrate()
            except sqlite3.Error as e:
                code = int(getattr(e, "sqlite_errorcode", -1) or -1) & 0xFF
                refused = code in (sqlite3.SQLITE_READONLY, sqlite3.SQLITE_CANTOPEN, sqlite3.SQLITE_PERM)
                if read_only is not None or self.read_only_reason is not None or not refused:
                    raise
                if not self.db_path.is_file():
                    raise
                # access() said writable but the file system refuses (a root-squashed share, ...)
                self.close()
                self.read_only_reason = f"the file system refuses writes: {e}"
                self._migrate()
        except sqlite3.Error as e:
            self.close()
            code = int(getattr(e, "sqlite_errorcode", -1) or -1) & 0xFF
            if code == sqlite3.SQLITE_NOTADB:
                raise LabelStoreError(f"{self.db_path} is not a label database: {e}") from e
            raise storage_error(self.db_path, e, _OPENING, self.busy_timeout_s) from e
        except BaseException:
            self.close()
            raise

    @property
    def read_only(self) -> bool:
        return self.read_only_reason is not None

    def storage_error(self, error: BaseException, doing: str) -> LabelStoreError:
        """An error of the engine as one clear line naming the database (:func:`storage_error`)."""
        return storage_error(self.db_path, error, doing, self.busy_timeout_s)

    def _begin(self, db: Any, recording: str) -> None:
        """Open an edit's write transaction (SQLite: one writer at a time, waiting up to the busy timeout)."""
        db.execute("BEGIN IMMEDIATE")

    def _after_load(self, db: Any) -> None:
        """After :func:`load_tables` wrote rows with their ids (SQLite's AUTOINCREMENT follows by itself)."""

    def _listen_key(self) -> str:
        """Which listeners a commit of this store calls: those of the same database."""
        return str(self.db_path.resolve())

    # --- connections and schema -------------------------------------------------------------------
    def _conn(self) -> Any:
        db = getattr(self._local, "db", None)
        if db is None:
            db = self._connect_read_only() if self.read_only_reason is not None else self._connect()
            self._local.db = db
            with self._lock:
                self._all_conns.append(db)
        return db

    def _connect(self) -> sqlite3.Connection:
        timeout = self.busy_timeout_s
        db = sqlite3.connect(self.db_path, timeout=timeout, isolation_level=None, check_same_thread=False)
        try:
            db.execute(f"PRAGMA busy_timeout = {int(timeout * 1000)}")  # first: every later step waits
            # WAL is a property of the file: only a file made elsewhere needs switching. The switch
            # takes a lock SQLite does not wait for (openers racing on a new file saw "database is
            # locked" here), so it is retried while busy.
            mode = _retry_busy(lambda: str(db.execute("PRAGMA journal_mode").fetchone()[0]), timeout)
            if mode.lower() != "wal":
                _retry_busy(lambda: db.execute("PRAGMA journal_mode = WAL").fetchone(), timeout)
            # NORMAL in WAL: a committed transaction survives the process being killed.
            db.execute("PRAGMA synchronous = NORMAL")
            db.execute("PRAGMA foreign_keys = ON")
        except BaseException:
            db.close()
            raise
        return db

    def _connect_read_only(self) -> sqlite3.Connection:
        if not self.db_path.exists():
            # a folder that cannot be written and has no database yet: an empty one, in memory
            db = sqlite3.connect(":memory:", isolation_level=None, check_same_thread=False)
            for v in range(SCHEMA_VERSION):
                MIGRATIONS[v](db)
            db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            db.execute("PRAGMA query_only = ON")
            return db
        with self._lock:
            if self._ro_uri is None:
                self._ro_uri = self._read_only_uri()
            uri = self._ro_uri
        db = sqlite3.connect(
            uri, uri=True, timeout=self.busy_timeout_s, isolation_level=None, check_same_thread=False
        )
        try:
            db.execute(f"PRAGMA busy_timeout = {int(self.busy_timeout_s * 1000)}")
            version = int(
                _retry_busy(lambda: db.execute("PRAGMA user_version").fetchone()[0], self.busy_timeout_s)
            )
            # an older file cannot be migrated here: its missing tables are empty temporary ones
            for v in range(version, SCHEMA_VERSION):
                MIGRATIONS[v](cast(sqlite3.Connection, _TempSchema(db)))
            db.execute("PRAGMA query_only = ON")
        except BaseException:
            db.close()
            raise
        return db

    def _read_only_uri(self) -> str:
        """How to read a WAL database without writing beside it.

        ``mode=ro`` reads the WAL when its ``-shm`` exists or can be made. In a read-only folder
        without a WAL (the file was closed cleanly) that fails, and ``immutable=1`` reads the file
        alone, which then is the whole database. With a WAL but no ``-shm`` SQLite cannot read it in
        place: the file and its WAL are copied to a temporary folder and read there.
        """
        path = self.db_path.resolve()

        def uri(p: Path, extra: str = "") -> str:
            return f"file:{urllib.parse.quote(str(p))}?mode=ro{extra}"

        def works(u: str) -> bool:
            try:
                probe = sqlite3.connect(u, uri=True, timeout=self.busy_timeout_s, isolation_level=None)
            except sqlite3.Error:
                return False
            try:
                probe.execute("PRAGMA user_version").fetchone()
                probe.execute("SELECT count(*) FROM sqlite_master").fetchone()
                return True
            except sqlite3.Error:
                return False
            finally:
                probe.close()

        if works(uri(path)):
            return uri(path)
        wal = Path(f"{path}-wal")
        if not wal.exists() or wal.stat().st_size == 0:
            return uri(path, "&immutable=1")
        snap = tempfile.mkdtemp(prefix="handover-labels-ro-")
        self._snapshot_dir = snap
        shutil.copyfile(path, Path(snap) / path.name)
        shutil.copyfile(wal, Path(snap) / wal.name)
        return uri(Path(snap) / path.name)

    def _create_if_missing(self) -> None:
        """Build a new database under a temporary name and link it into place: openers racing on a new
        folder either link theirs first or find a complete file (never a half-made one)."""
        path = self.db_path
        if path.exists():
            return
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:10]}.new")
        try:
            db = sqlite3.connect(tmp, isolation_level=None)
            try:
                db.execute("PRAGMA journal_mode = WAL")
                db.execute("BEGIN IMMEDIATE")
                for v in range(SCHEMA_VERSION):
                    MIGRATIONS[v](db)
                db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                db.execute("COMMIT")
            finally:
                db.close()  # checkpoints the WAL into the file and removes it
            if not Path(f"{tmp}-wal").exists():
                os.link(tmp, path)
        except FileExistsError:
            pass  # another opener linked its database first: that one is used
        except (OSError, sqlite3.Error):
            pass  # no hard links here, or no room: the in-place path below builds it (or says why not)
        finally:
            for suffix in ("", "-wal", "-shm", "-journal"):
                with contextlib.suppress(OSError):
                    os.unlink(f"{tmp}{suffix}")

    def _migrate(self) -> None:
        db = self._conn()
        version = int(
            _retry_busy(lambda: db.execute("PRAGMA user_version").fetchone()[0], self.busy_timeout_s)
        )
        if version > SCHEMA_VERSION:
            raise LabelError(
                f"{self.db_path} has schema version {version}, newer than this program's {SCHEMA_VERSION}"
            )
        if version == SCHEMA_VERSION or self.read_only_reason is not None:
            return
        _retry_busy(lambda: db.execute("BEGIN IMMEDIATE"), self.busy_timeout_s)
        try:
            version = db.execute("PRAGMA user_version").fetchone()[0]  # another process may have won
            for v in range(version, SCHEMA_VERSION):
                MIGRATIONS[v](db)
                db.execute(f"PRAGMA user_version = {v + 1}")
            db.execute("COMMIT")
        except BaseException:
            _rollback(db)
            raise

    def _refuse_if_read_only(self) -> None:
        if self.read_only_reason is not None:
            raise LabelStoreReadOnlyError(
                f"labels database {self.db_path} is read-only ({self.read_only_reason}): edits are refused"
            )

    @_guarded("reading its schema version")
    def schema_version(self) -> int:
        return int(self._conn().execute("PRAGMA user_version").fetchone()[0])

    def close(self) -> None:
        with self._lock:
            for db in self._all_conns:
                with contextlib.suppress(sqlite3.Error):
                    db.close()
            self._all_conns.clear()
            snap, self._snapshot_dir, self._ro_uri = self._snapshot_dir, None, None
        self._local = threading.local()
        if snap is not None:
            shutil.rmtree(snap, ignore_errors=True)

    def __enter__(self) -> LabelStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- recordings -------------------------------------------------------------------------------
    def recording_key(self, path: str | Path) -> str:
        """The name of a recording in this store: its path relative to the folder, with ``/``."""
        p = Path(path)
        if not p.is_absolute():
            candidate = (self.folder / p).resolve()
            p = candidate if candidate.exists() or not Path(path).exists() else Path(path).resolve()
        p = p.resolve()
        try:
            return p.relative_to(self.folder).as_posix()
        except ValueError:
            raise LabelError(f"recording {path} is not under the labels folder {self.folder}") from None

    @_guarded("listing its recordings")
    def recordings(self) -> list[str]:
        rows = (
            self._conn()
            .execute("SELECT recording FROM tracks UNION SELECT recording FROM scores ORDER BY 1")
            .fetchall()
        )
        return [r[0] for r in rows]

    # --- transactions -----------------------------------------------------------------------------
    @contextlib.contextmanager
    def edit(self, recording: str, op: str) -> Iterator[_Tx]:
        """One edit: every ``put`` inside is one transaction and one undoable step.

        A failure (the body's, or SQLite's: disk full, I/O error) rolls the whole edit back; SQLite's
        errors are raised as :class:`LabelStoreError` naming the database.
        """
        self._refuse_if_read_only()
        doing = f"saving the edit '{op}' of {recording}"
        try:
            db = self._conn()
            self._begin(db, recording)
        except self.engine_errors as e:
            raise self.storage_error(e, doing) from e
        tx = _Tx(self, db, recording)
        try:
            yield tx
            if tx.changes:
                # A new edit ends this session's redo chain.
                db.execute(
                    "UPDATE edits SET state = 2 WHERE recording = ? AND session = ? AND state = 1",
                    (recording, self.session),
                )
                db.execute(
                    "INSERT INTO edits (recording, author, session, t_ns, op, changes) VALUES (?,?,?,?,?,?)",
                    (recording, self.author, self.session, tx.t_ns, op, json.dumps(tx.changes)),
                )
                rev = self._bump(db, recording)
            db.execute("COMMIT")
        except BaseException as e:
            # SQLite may have rolled back already (it does on a full disk): a second ROLLBACK would
            # fail and hide the real error
            _rollback(db)
            self._drop_pending()
            if isinstance(e, (OverflowError, *self.engine_errors)):
                raise self.storage_error(e, doing) from e
            raise
        if tx.changes:
            self._notify(recording, rev)

    def _bump(self, db: Any, recording: str) -> int:
        db.execute(
            "INSERT INTO revisions (recording, rev) VALUES (?, 1) "
            "ON CONFLICT(recording) DO UPDATE SET rev = rev + 1",
            (recording,),
        )
        rev = int(db.execute("SELECT rev FROM revisions WHERE recording = ?", (recording,)).fetchone()[0])
        # marked before COMMIT: the watcher may see the commit before this thread calls the listeners
        key = self._listen_key()
        with _LISTENERS_LOCK:
            _OWN_REVS.setdefault(key, {}).setdefault(recording, set()).add(rev)
        self._local.pending = (key, recording, rev)
        return rev

    def _drop_pending(self) -> None:
        """The transaction that took a revision rolled back: that number is another commit's to come."""
        pending = getattr(self._local, "pending", None)
        self._local.pending = None
        if pending is not None:
            key, recording, rev = pending
            with _LISTENERS_LOCK:
                _OWN_REVS.get(key, {}).get(recording, set()).discard(rev)

    @_guarded("reading a revision")
    def revision(self, recording: str) -> int:
        """A counter that every committed edit, undo or redo of ``recording`` increases (any process)."""
        row = self._conn().execute("SELECT rev FROM revisions WHERE recording = ?", (recording,)).fetchone()
        return int(row[0]) if row else 0

    def subscribe(self, callback: Callable[[str, int], None]) -> Callable[[], None]:
        """Call ``callback(recording, revision)`` after each commit to this database: at once for those
        of any store object of this process (every tab of the dashboard), and within
        :data:`WATCH_S` (a watcher thread polling ``PRAGMA data_version``) for other processes' (another
        dashboard, the CLI). Returns the unsubscribe function.
        """
        key = self._listen_key()
        with _LISTENERS_LOCK:
            _LISTENERS.setdefault(key, []).append(callback)
        self._watch()

        def unsubscribe() -> None:
            with _LISTENERS_LOCK, contextlib.suppress(ValueError):
                _LISTENERS.get(key, []).remove(callback)

        return unsubscribe

    def _watch(self) -> None:
        if self.engine == "sqlite" and self.db_path.is_file():
            _SqliteWatcher.start(self.db_path, self._listen_key())

    def _notify(self, recording: str, rev: int) -> None:
        self._local.pending = None
        with _LISTENERS_LOCK:
            listeners = list(_LISTENERS.get(self._listen_key(), []))
        for cb in listeners:
            try:
                cb(recording, rev)
            except Exception:  # noqa: BLE001 - a dead tab must not break the edit of another
                import logging

                logging.getLogger(__name__).exception("label listener failed")

    # --- undo / redo ------------------------------------------------------------------------------
    def _apply(
        self, recording: str, *, undo: bool, session: str | None, author: str | None = None
    ) -> Edit | None:
        sess = session or self.session
        self._refuse_if_read_only()
        doing = f"{'undoing' if undo else 'redoing'} an edit of {recording}"
        try:
            db = self._conn()
            self._begin(db, recording)
        except self.engine_errors as e:
            raise self.storage_error(e, doing) from e
        try:
            if undo and author is not None:
                row = db.execute(
                    "SELECT id, changes FROM edits WHERE recording = ? AND author = ? AND state = 0 "
                    "ORDER BY id DESC LIMIT 1",
                    (recording, author),
                ).fetchone()
            elif undo:
                row = db.execute(
                    "SELECT id, changes FROM edits WHERE recording = ? AND session = ? AND state = 0 "
                    "ORDER BY id DESC LIMIT 1",
                    (recording, sess),
                ).fetchone()
            else:
                row = db.execute(
                    "SELECT id, changes FROM edits WHERE recording = ? AND session = ? AND state = 1 "
                    "ORDER BY id ASC LIMIT 1",
                    (recording, sess),
                ).fetchone()
            if row is None:
                _rollback(db)
                return None
            edit_id, changes = int(row[0]), json.loads(row[1])
            expect, target = ("after", "before") if undo else ("before", "after")
            for ch in changes:
                cur = _get_row(db, ch["table"], ch["key"])
                if _strip(cur) != _strip(ch[expect]) or (cur is None) != (ch[expect] is None):
                    raise LabelConflictError(
                        f"cannot {'undo' if undo else 'redo'} edit {edit_id} of {recording}: "
                        f"{ch['table']} {ch['key']} was changed since by someone else"
                    )
            for ch in reversed(changes) if undo else changes:
                _set_row(db, ch["table"], ch["key"], ch[target])
            db.execute("UPDATE edits SET state = ? WHERE id = ?", (1 if undo else 0, edit_id))
            rev = self._bump(db, recording)
            db.execute("COMMIT")
        except BaseException as e:
            _rollback(db)
            self._drop_pending()
            if isinstance(e, (OverflowError, *self.engine_errors)):
                raise self.storage_error(e, doing) from e
            raise
        self._notify(recording, rev)
        return self._edit(edit_id)

    def undo(self, recording: str, *, session: str | None = None) -> Edit | None:
        """Undo the latest live edit of ``session`` (default: this store's) on ``recording``; None if none."""
        return self._apply(recording, undo=True, session=session)

    def undo_author(self, recording: str, author: str, last: int = 1) -> list[Edit]:
        """Undo the latest ``last`` live edits of ``author`` on ``recording`` (any tab or process), newest
        first, each its own transaction; stops with :class:`LabelConflictError` at an edit whose rows
        someone else changed since (the ones undone before it stay undone). Returns those undone."""
        done: list[Edit] = []
        for _ in range(last):
            e = self._apply(recording, undo=True, session=None, author=author)
            if e is None:
                break
            done.append(e)
        return done

    def redo(self, recording: str, *, session: str | None = None) -> Edit | None:
        """Redo the most recently undone edit of ``session``; None if there is none to redo."""
        return self._apply(recording, undo=False, session=session)

    @_guarded("reading an edit")
    def _edit(self, edit_id: int) -> Edit:
        r = (
            self._conn()
            .execute(
                "SELECT id, recording, author, session, t_ns, op, changes, state FROM edits WHERE id = ?",
                (edit_id,),
            )
            .fetchone()
        )
        return Edit(r[0], r[1], r[2], r[3], r[4], r[5], len(json.loads(r[6])), _STATES[r[7]])

    @_guarded("reading the edit history")
    def history(self, recording: str, *, limit: int = 1000) -> list[Edit]:
        """Edits of ``recording``, newest first."""
        rows = (
            self._conn()
            .execute(
                "SELECT id, recording, author, session, t_ns, op, changes, state FROM edits "
                "WHERE recording = ? ORDER BY id DESC LIMIT ?",
                (recording, limit),
            )
            .fetchall()
        )
        return [Edit(r[0], r[1], r[2], r[3], r[4], r[5], len(json.loads(r[6])), _STATES[r[7]]) for r in rows]

    # --- tracks -----------------------------------------------------------------------------------
    @_guarded("reading tracks")
    def tracks(self, recording: str) -> list[Track]:
        rows = (
            self._conn()
            .execute("SELECT track_id, label FROM tracks WHERE recording = ? ORDER BY track_id", (recording,))
            .fetchall()
        )
        return [Track(recording, int(r[0]), str(r[1])) for r in rows]

    def add_track(self, recording: str, label: str = "object", *, track_id: int | None = None) -> int:
        with self.edit(recording, "add track") as tx:
            tid = track_id if track_id is not None else self._next_track_id(tx.db, recording)
            tx.put("tracks", {"recording": recording, "track_id": tid}, {"label": label})
        return tid

    @staticmethod
    def _next_track_id(db: Any, recording: str) -> int:
        row = db.execute("SELECT MAX(track_id) FROM tracks WHERE recording = ?", (recording,)).fetchone()
        return 1 if row[0] is None else int(row[0]) + 1

    def ensure_track(self, recording: str, track_id: int = 1, label: str = "object") -> int:
        if not any(t.track_id == track_id for t in self.tracks(recording)):
            self.add_track(recording, label, track_id=track_id)
        return track_id

    def delete_track(self, recording: str, track_id: int) -> None:
        with self.edit(recording, "delete track") as tx:
            for k in self.keys(recording, track_id, db=tx.db):
                tx.put("box_keys", _key_id(recording, track_id, k.frame), None)
            tx.put("tracks", {"recording": recording, "track_id": track_id}, None)

    # --- box keys ---------------------------------------------------------------------------------
    @_guarded("reading box keys")
    def keys(self, recording: str, track_id: int, *, db: Any = None) -> list[BoxKey]:
        rows = (
            (db or self._conn())
            .execute(
                "SELECT frame, x, y, w, h, absent, cover, machine FROM box_keys "
                "WHERE recording = ? AND track_id = ? ORDER BY frame",
                (recording, track_id),
            )
            .fetchall()
        )
        out = []
        for f, x, y, w, h, a, c, m in rows:
            try:
                out.append(BoxKey(int(f), None if a else (x, y, w, h), bool(a), int(c), bool(m)))
            except (LabelError, TypeError, ValueError) as e:  # a row written by something else
                raise LabelStoreError(
                    f"labels database {self.db_path}: the key of {recording} track {track_id} frame {f!r} "
                    f"is damaged ({e})"
                ) from e
        return out

    def put_key(self, tx: _Tx, track_id: int, key: BoxKey) -> None:
        """Inside an :meth:`edit`: set one key (the track is created when missing)."""
        tkey = {"recording": tx.recording, "track_id": track_id}
        if tx.get("tracks", tkey) is None:
            tx.put("tracks", tkey, {"label": "object"})
        tx.put("box_keys", _key_id(tx.recording, track_id, key.frame), _key_values(key))

    def set_key(self, recording: str, track_id: int, key: BoxKey, *, op: str = "set key") -> None:
        with self.edit(recording, op) as tx:
            self.put_key(tx, track_id, key)

    def set_box(
        self,
        recording: str,
        track_id: int,
        frame: int,
        box_xywh: Sequence[float],
        *,
        cover: int | None = None,
        machine: bool = False,
        op: str = "draw box",
    ) -> BoxKey:
        """Make ``frame`` a keyframe with ``box_xywh`` (cover kept from the frame's label if not given)."""
        if cover is None:
            cur = self.label_at(recording, track_id, frame)
            cover = cur.cover if cur is not None and not cur.absent else 8
        key = BoxKey(frame, quantize_box(box_xywh), False, cover, machine)
        self.set_key(recording, track_id, key, op=op)
        return key

    def set_keys(self, recording: str, track_id: int, keys: Sequence[BoxKey], *, op: str) -> None:
        """Many keys in one edit (one undo step): propagation, import."""
        with self.edit(recording, op) as tx:
            for k in keys:
                self.put_key(tx, track_id, k)

    def replace_track(
        self, recording: str, track_id: int, keys: Sequence[BoxKey], *, label: str, op: str
    ) -> None:
        """Replace all keys of a track in one edit (imports)."""
        with self.edit(recording, op) as tx:
            tx.put("tracks", {"recording": recording, "track_id": track_id}, {"label": label})
            new = {k.frame for k in keys}
            for old in self.keys(recording, track_id, db=tx.db):
                if old.frame not in new:
                    tx.put("box_keys", _key_id(recording, track_id, old.frame), None)
            for k in keys:
                tx.put("box_keys", _key_id(recording, track_id, k.frame), _key_values(k))

    def delete_key(self, recording: str, track_id: int, frame: int) -> None:
        with self.edit(recording, "delete key") as tx:
            tx.put("box_keys", _key_id(recording, track_id, frame), None)

    def mark_absent(self, recording: str, track_id: int, frame: int, absent: bool = True) -> None:
        """Key ``frame`` as absent (outside the view), or back to present with the frame's held box."""
        if absent:
            self.set_key(recording, track_id, BoxKey(frame, None, True, 0, False), op="mark absent")
            return
        keys = self.keys(recording, track_id)
        before = [k for k in keys if k.frame < frame and not k.absent]
        if not before:
            raise LabelError(f"frame {frame}: no earlier box to bring back; draw one instead")
        src = before[-1]
        self.set_key(recording, track_id, BoxKey(frame, src.box_xywh, False, 8, False), op="mark present")

    def set_cover(self, recording: str, track_id: int, frame: int, cover: int) -> None:
        """Key ``frame`` with its current box and ``cover`` visible eighths (8 = not occluded).

        The key is a person's from then on (not machine-made), as a drawn box is: whoever judged the
        occlusion looked at the box, and a later propagation must not replace the judgement.
        """
        cur = self.label_at(recording, track_id, frame)
        if cur is None or cur.absent:
            raise LabelError(f"frame {frame} of {recording} has no box to mark occluded")
        self.set_key(recording, track_id, BoxKey(frame, cur.box_xywh, False, cover, False), op="set cover")

    def make_keyframe(self, recording: str, track_id: int, frame: int) -> None:
        """Turn an interpolated frame into a key with its current (interpolated) box."""
        cur = self.label_at(recording, track_id, frame)
        if cur is None:
            raise LabelError(f"frame {frame} of {recording} has no label to key")
        self.set_key(recording, track_id, cur.as_key(), op="keyframe")

    def copy_forward(self, recording: str, track_id: int, frame: int, n: int = 1) -> list[BoxKey]:
        """Copy the label of ``frame`` onto the next ``n`` frames as keys (one edit)."""
        cur = self.label_at(recording, track_id, frame)
        if cur is None:
            raise LabelError(f"frame {frame} of {recording} has no label to copy")
        keys = [BoxKey(frame + i, cur.box_xywh, cur.absent, cur.cover, False) for i in range(1, n + 1)]
        self.set_keys(recording, track_id, keys, op="copy forward")
        return keys

    def accept(self, recording: str, track_id: int, frames: Sequence[int] | None = None) -> int:
        """Clear the machine-made flag of keys (all, or those at ``frames``); returns how many."""
        want = None if frames is None else set(frames)
        todo = [k for k in self.keys(recording, track_id) if k.machine and (want is None or k.frame in want)]
        if todo:
            self.set_keys(
                recording,
                track_id,
                [BoxKey(k.frame, k.box_xywh, k.absent, k.cover, False) for k in todo],
                op="accept",
            )
        return len(todo)

    def label_at(self, recording: str, track_id: int, frame: int) -> FrameLabel | None:
        return resolve_frame(self.keys(recording, track_id), frame)

    def resolve(self, recording: str, track_id: int, n_frames: int) -> list[FrameLabel | None]:
        return resolve(self.keys(recording, track_id), n_frames)

    # --- scores (rows of app.labels.scores.TrialScore) ---------------------------------------------
    def put_score_row(
        self, recording: str, key: dict[str, Any], values: dict[str, Any] | None, op: str
    ) -> None:
        with self.edit(recording, op) as tx:
            tx.put("scores", {"recording": recording, **key}, values)

    @_guarded("reading scores")
    def score_rows(self, recording: str | None = None) -> list[dict[str, Any]]:
        kcols, vcols = _TABLES["scores"]
        cols = kcols + vcols
        sql = f"SELECT {', '.join(cols)} FROM scores"
        args: tuple[Any, ...] = ()
        if recording is not None:
            sql += " WHERE recording = ?"
            args = (recording,)
        rows = self._conn().execute(sql + " ORDER BY recording, span_start, span_end, rater", args).fetchall()
        return [dict(zip(cols, r, strict=True)) for r in rows]


# Every table a database holds, with the columns and order a copy (labels migrate) moves them in.
DUMP_TABLES: dict[str, tuple[str, ...]] = {
    "tracks": ("recording", "track_id", "label"),
    "box_keys": _TABLES["box_keys"][0] + _TABLES["box_keys"][1],
    "edits": ("id", "recording", "author", "session", "t_ns", "op", "changes", "state"),
    "revisions": ("recording", "rev"),
    "scores": _TABLES["scores"][0] + _TABLES["scores"][1],
}
_DUMP_ORDER: dict[str, str] = {
    "tracks": "recording, track_id",
    "box_keys": "recording, track_id, frame",
    "edits": "id",
    "revisions": "recording",
    "scores": "recording, span_start, span_end, rater",
}


def dump_tables(store: LabelStore) -> dict[str, list[tuple[Any, ...]]]:
    """Every row of every table of ``store``, in key order (one read transaction per table)."""
    try:
        db = store._conn()
        return {
            t: [
                tuple(r)
                for r in db.execute(f"SELECT {', '.join(c)} FROM {t} ORDER BY {_DUMP_ORDER[t]}").fetchall()
            ]
            for t, c in DUMP_TABLES.items()
        }
    except store.engine_errors as e:
        raise store.storage_error(e, "reading every table") from e


def load_tables(store: LabelStore, rows: dict[str, list[tuple[Any, ...]]]) -> None:
    """Write ``rows`` (:func:`dump_tables`) into the empty database of ``store``, in one transaction:
    all of them or, on any error, none. A database that already holds labels is refused."""
    store._refuse_if_read_only()
    if any(dump_tables(store).values()):
        raise LabelError(f"labels database {store.db_path} is not empty: a copy goes into an empty one")
    db = store._conn()
    try:
        store._begin(db, "")
        for t, cols in DUMP_TABLES.items():
            sql = f"INSERT INTO {t} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})"
            for r in rows.get(t, []):
                db.execute(sql, list(r))
        store._after_load(db)
        db.execute("COMMIT")
    except BaseException as e:
        _rollback(db)
        if isinstance(e, (OverflowError, *store.engine_errors)):
            raise store.storage_error(e, "copying the labels in") from e
        raise


WATCH_S = 0.05  # how often the watcher asks SQLite whether another process committed


def _fire(key: str, recording: str, rev: int) -> None:
    with _LISTENERS_LOCK:
        listeners = list(_LISTENERS.get(key, []))
    for cb in listeners:
        try:
            cb(recording, rev)
        except Exception:  # noqa: BLE001 - a dead tab must not stop the others' updates
            import logging

            logging.getLogger(__name__).exception("label listener failed")


class _SqliteWatcher:
    """One thread per process and SQLite file: calls the listeners for other processes' commits.

    ``PRAGMA data_version`` changes when another connection has committed; then the revisions table
    says which recordings moved. Reads only (a WAL reader never blocks a writer)."""

    _running: dict[str, _SqliteWatcher] = {}
    _lock = threading.Lock()

    def __init__(self, db_path: Path, key: str) -> None:
        self.db_path = db_path
        self.key = key
        self.stopped = threading.Event()
        self.revs: dict[str, int] = {}
        self.db = sqlite3.connect(
            f"file:{urllib.parse.quote(str(db_path.resolve()))}?mode=ro",
            uri=True,
            timeout=BUSY_TIMEOUT_S,
            isolation_level=None,
            check_same_thread=False,
        )
        self.db.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        self.version = -1
        self._scan(announce=False)
        self.thread = threading.Thread(target=self._run, name=f"labels-watch {db_path.name}", daemon=True)
        self.thread.start()

    @classmethod
    def start(cls, db_path: Path, key: str) -> None:
        with cls._lock:
            if key in cls._running:
                return
            try:
                cls._running[key] = cls(db_path, key)
            except sqlite3.Error as e:  # e.g. a read-only folder whose WAL cannot be read in place
                import logging

                logging.getLogger(__name__).warning(
                    "labels database %s: other processes' edits show on the next frame only (%s)", db_path, e
                )

    @classmethod
    def stop_all(cls) -> None:
        with cls._lock:
            running = list(cls._running.values())
            cls._running.clear()
        for w in running:
            w.stopped.set()
            w.thread.join(2.0)

    def _scan(self, *, announce: bool) -> None:
        version = int(self.db.execute("PRAGMA data_version").fetchone()[0])
        if version == self.version:
            return
        self.version = version
        rows = self.db.execute("SELECT recording, rev FROM revisions").fetchall()
        fire: list[tuple[str, int]] = []
        with _LISTENERS_LOCK:
            own = _OWN_REVS.get(self.key, {})
            for rec, rev in rows:
                rec, rev = str(rec), int(rev)
                if rev <= self.revs.get(rec, 0):
                    continue
                self.revs[rec] = rev
                mine = own.get(rec)
                if announce and not (mine and rev in mine):
                    fire.append((rec, rev))
                if mine:
                    mine.difference_update({r for r in mine if r < rev})
        for rec, rev in fire:
            _fire(self.key, rec, rev)

    def _run(self) -> None:
        idle_since: float | None = None
        while not self.stopped.wait(WATCH_S):
            with _LISTENERS_LOCK:
                listening = bool(_LISTENERS.get(self.key))
            now = time.monotonic()
            idle_since = None if listening else (idle_since or now)
            # nobody listening for a while (every tab unsubscribed), or the file went away: stop
            if (idle_since is not None and now - idle_since > 5.0) or not self.db_path.exists():
                break
            try:
                self._scan(announce=True)
            except sqlite3.Error:
                continue  # busy or gone for a moment: the next poll asks again
        with self._lock:
            if self._running.get(self.key) is self:
                del self._running[self.key]
        self.db.close()


def _key_id(recording: str, track_id: int, frame: int) -> dict[str, Any]:
    return {"recording": recording, "track_id": int(track_id), "frame": int(frame)}


def _key_values(k: BoxKey) -> dict[str, Any]:
    x, y, w, h = k.box_xywh if k.box_xywh is not None else (None, None, None, None)
    return {
        "x": x,
        "y": y,
        "w": w,
        "h": h,
        "absent": int(k.absent),
        "cover": int(k.cover),
        "machine": int(k.machine),
    }


def open_store_for(recording_path: str | Path, **kwargs: Any) -> tuple[LabelStore, str]:
    """The store of a recording's folder and the recording's key in it."""
    p = Path(recording_path).resolve()
    if not p.exists():
        raise LabelError(f"recording {recording_path} not found")
    folder = p.parent
    kind, where = parse_db(kwargs.get("db"))
    if where is None and kwargs.get("db_path") is None:
        # The dashboard keeps one database at the top of the folder it serves: use it when there is one.
        for parent in list(p.parents)[:4]:
            if db_path_for(parent).is_file():
                folder = parent
                break
        store = LabelStore(folder, **kwargs)
        return store, store.recording_key(p)
    # A named database (PostgreSQL, or a SQLite file elsewhere) holds recordings by their path under the
    # folder a dashboard served: the nearest parent under which this recording's key is in it.
    store = LabelStore(folder, **kwargs)
    known = set(store.recordings())
    for parent in list(p.parents)[:4]:
        if p.relative_to(parent).as_posix() in known:
            store.folder = parent
            break
    else:
        if kind == "sqlite" and where is not None and p.is_relative_to(Path(where).resolve().parent):
            store.folder = Path(where).resolve().parent
    return store, store.recording_key(p)


def environment_author() -> str:
    return os.environ.get("HANDOVER_STUDIO_AUTHOR") or default_author()
