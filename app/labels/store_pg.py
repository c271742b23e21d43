"""The label store on PostgreSQL (psycopg 3): the same schema, history, undo, migrations and errors as
the SQLite store (:mod:`app.labels.store`), for a team whose dashboards share one database.

- ``LabelStore(folder, db="postgresql://user:pass@host:port/db")`` makes a :class:`PgLabelStore`; every
  method of the SQLite store works the same (the store's SQL is shared: ``?`` becomes ``%s`` here).
- Every edit is one transaction that first takes a transaction-scoped advisory lock on its recording:
  writers of one recording queue as SQLite's ``BEGIN IMMEDIATE`` makes them, writers of different
  recordings run at once. ``lock_timeout`` is the busy timeout (:class:`LabelStoreBusyError`).
- Text columns use the ``C`` collation, so every ``ORDER BY`` sorts as SQLite does (exports are byte
  for byte the same on both engines). The schema version is the row of ``handover_schema``.
- Each commit sends ``NOTIFY handover_labels`` with ``[origin, recording, revision]``; one listener
  thread per process and database (:class:`_Listener`) calls the store's subscribers for the commits of
  other processes (those of this process are called directly, as on SQLite). When the server goes away
  the listener tells the status subscribers (one line), reconnects, and then calls the subscribers for
  every recording whose revision moved meanwhile.
- A lost connection (a server restart) is an error for the edit in flight (not saved, one line); the
  next call opens a new connection.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import re
import select
import threading
import time
import urllib.parse
import uuid
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.labels.boxes import LabelError
from app.labels.store import (
    _LISTENERS,
    _LISTENERS_LOCK,
    BUSY_TIMEOUT_S,
    SCHEMA_VERSION,
    LabelStore,
    LabelStoreBusyError,
    LabelStoreError,
    LabelStoreFullError,
    LabelStoreReadOnlyError,
    _rollback,
    _run_script,
    default_author,
    parse_db,
)

log = logging.getLogger("handover_studio.labels")

CHANNEL = "handover_labels"
ORIGIN = uuid.uuid4().hex  # this process, in the payload of its notifications
_MIGRATE_LOCK = 0x48616E646F766572  # advisory lock key of schema migrations ("Handover")

try:  # the optional dependency: named in the error when missing
    import psycopg
    from psycopg import errors as pg_errors
    from psycopg.pq import TransactionStatus
except ImportError:  # pragma: no cover - exercised only without the team extra
    psycopg = None  # type: ignore[assignment]


def _require_psycopg() -> None:
    if psycopg is None:
        raise LabelStoreError(
            "a PostgreSQL labels database needs psycopg 3: pip install 'psycopg[binary]' "
            "(or: pip install -e '.[team]')"
        )


class DbUrl(str):
    """A PostgreSQL URL without its password, where the SQLite store has its file path (messages)."""

    @property
    def name(self) -> str:
        return str(self)

    def resolve(self) -> DbUrl:
        return self


def redact(url: str) -> str:
    """``url`` without the password (``postgresql://ana@host:5432/labels``)."""
    try:
        u = urllib.parse.urlsplit(url)
    except ValueError:
        return "postgresql://?"
    if u.password is None:
        return url
    netloc = u.netloc.rsplit("@", 1)[1]
    user = u.username or ""
    return urllib.parse.urlunsplit((u.scheme, f"{user}@{netloc}", u.path, u.query, u.fragment))


def _one_line(error: BaseException) -> str:
    text = str(error).strip() or type(error).__name__
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    # libpq: "connection failed: connection to server at "h", port p failed: FATAL:  password ..."
    text = " ".join(lines)
    return re.sub(r"\s+", " ", text)


def pg_error(where: str, error: BaseException, doing: str, busy_timeout_s: float) -> LabelStoreError:
    """A psycopg error as one clear line naming the database (typed as the SQLite store's are)."""
    head = f"labels database {where}"
    msg = _one_line(error)
    low = msg.lower()
    if isinstance(error, OverflowError | pg_errors.NumericValueOutOfRange):
        return LabelStoreError(f"{head}: a number too large to store while {doing} ({msg})")
    if isinstance(error, pg_errors.DiskFull | pg_errors.InsufficientResources):
        return LabelStoreFullError(
            f"{head}: the server's disk is full while {doing}: not saved (earlier edits are kept)"
        )
    if isinstance(error, pg_errors.ReadOnlySqlTransaction | pg_errors.InsufficientPrivilege):
        return LabelStoreReadOnlyError(f"{head} refuses writes: edits are refused ({msg})")
    if isinstance(error, pg_errors.LockNotAvailable | pg_errors.QueryCanceled):
        return LabelStoreBusyError(
            f"{head} is busy: another program held the recording locked for over {busy_timeout_s:g} s "
            f"while {doing}; try again"
        )
    if "password authentication failed" in low or "no password supplied" in low:
        m = re.search(r'for user "([^"]*)"', msg)
        return LabelStoreError(
            f"{head}: the server refused the password{' of user ' + m.group(1) if m else ''}; "
            "check the user and password in the URL"
        )
    if 'database "' in low and "does not exist" in low:
        return LabelStoreError(f"{head}: {msg.split('FATAL:')[-1].strip()} on the server; create it first")
    if isinstance(error, psycopg.OperationalError) and (
        "connection refused" in low or "could not" in low or "timeout" in low or "failed" in low
    ):
        if doing == "opening it":
            reason = re.split(r"\s+Is the server running", msg.split("failed:")[-1].strip())[0]
            return LabelStoreError(
                f"{head}: cannot connect ({reason}): is the server running and the URL right?"
            )
        return LabelStoreError(
            f"{head}: lost the connection to the server while {doing}: not saved (earlier edits are "
            f"kept); it reconnects on the next edit ({msg})"
        )
    if isinstance(error, psycopg.OperationalError | psycopg.InterfaceError):
        return LabelStoreError(
            f"{head}: the connection failed while {doing}: not saved (earlier edits are kept) ({msg})"
        )
    return LabelStoreError(f"{head}: {msg} while {doing}")


def _lock_key(recording: str) -> int:
    """A stable signed 64-bit advisory lock key per recording."""
    return int.from_bytes(hashlib.blake2b(recording.encode(), digest_size=8).digest(), "big", signed=True)


class _PgConn:
    """A psycopg connection as the store's SQL expects it: ``execute(sql with ?, params)``."""

    dialect = "postgresql"

    def __init__(self, raw: Any) -> None:
        self.raw = raw

    def execute(self, sql: str, params: Any = None) -> Any:
        if sql.strip().upper() == "BEGIN IMMEDIATE":
            sql = "BEGIN"
        return self.raw.execute(sql.replace("?", "%s"), params)

    @property
    def in_transaction(self) -> bool:
        return bool(self.raw.info.transaction_status != TransactionStatus.IDLE)

    @property
    def usable(self) -> bool:
        """Open, and (when idle) not sent anything unasked: a server that shut down or restarted sends
        its FATAL message and closes, which psycopg only notices at the next query."""
        if self.raw.closed or self.raw.broken:
            return False
        if self.in_transaction:
            return True
        try:
            readable, _, _ = select.select([self.raw.fileno()], [], [], 0)
        except (OSError, ValueError, psycopg.Error):
            return False
        return not readable

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.raw.close()

    def __del__(self) -> None:  # a thread's connection goes with the thread
        self.close()


# One connection per thread and (database, read-only, busy timeout), shared by every store of the
# process: a dashboard's tabs each have a store and viser runs callbacks on a pool of threads, so
# connections per store would multiply (PostgreSQL allows 100 by default). Calls on one thread never
# interleave two stores' transactions.
_SHARED = threading.local()
_OPEN: weakref.WeakSet[_PgConn] = weakref.WeakSet()
_OPEN_LOCK = threading.Lock()


def close_connections() -> None:
    """Close every connection of this process (each thread opens a new one on its next call)."""
    with _OPEN_LOCK:
        conns = list(_OPEN)
        _OPEN.clear()
    for c in conns:
        c.close()


_C = 'COLLATE "C"'


def _pg_v1(db: Any) -> None:
    _run_script(
        db,
        f"""
        CREATE TABLE tracks (
            recording TEXT {_C} NOT NULL, track_id BIGINT NOT NULL, label TEXT {_C} NOT NULL DEFAULT 'object',
            PRIMARY KEY (recording, track_id));
        CREATE TABLE box_keys (
            recording TEXT {_C} NOT NULL, track_id BIGINT NOT NULL, frame BIGINT NOT NULL,
            x DOUBLE PRECISION, y DOUBLE PRECISION, w DOUBLE PRECISION, h DOUBLE PRECISION,
            absent BIGINT NOT NULL DEFAULT 0, cover BIGINT NOT NULL DEFAULT 8, machine BIGINT NOT NULL DEFAULT 0,
            author TEXT {_C} NOT NULL DEFAULT '', t_ns BIGINT NOT NULL DEFAULT 0,
            PRIMARY KEY (recording, track_id, frame));
        CREATE TABLE edits (
            id BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY, recording TEXT {_C} NOT NULL,
            author TEXT {_C} NOT NULL, session TEXT {_C} NOT NULL, t_ns BIGINT NOT NULL, op TEXT {_C} NOT NULL,
            changes TEXT NOT NULL, state BIGINT NOT NULL DEFAULT 0);
        CREATE INDEX edits_by_session ON edits (recording, session, state, id);
        CREATE TABLE revisions (recording TEXT {_C} PRIMARY KEY, rev BIGINT NOT NULL);
        """,
    )


def _pg_v2(db: Any) -> None:
    _run_script(
        db,
        f"""
        CREATE TABLE scores (
            recording TEXT {_C} NOT NULL, span_start BIGINT NOT NULL, span_end BIGINT NOT NULL,
            rater TEXT {_C} NOT NULL, height DOUBLE PRECISION, depth DOUBLE PRECISION,
            object DOUBLE PRECISION, pose DOUBLE PRECISION,
            note TEXT {_C} NOT NULL DEFAULT '', attr_pose TEXT {_C} NOT NULL DEFAULT '',
            attr_object TEXT {_C} NOT NULL DEFAULT '', attr_height TEXT {_C} NOT NULL DEFAULT '',
            attr_depth TEXT {_C} NOT NULL DEFAULT '', author TEXT {_C} NOT NULL DEFAULT '',
            t_ns BIGINT NOT NULL DEFAULT 0,
            PRIMARY KEY (recording, span_start, span_end, rater));
        """,
    )


# PG_MIGRATIONS[i] takes a database at version i to i + 1: the same steps as the SQLite store's.
PG_MIGRATIONS: tuple[Callable[[Any], None], ...] = (_pg_v1, _pg_v2)
assert len(PG_MIGRATIONS) == SCHEMA_VERSION


class PgLabelStore(LabelStore):
    """:class:`LabelStore` on a PostgreSQL database (made by ``LabelStore(folder, db=URL)``)."""

    engine = "postgresql"
    engine_errors: tuple[type[BaseException], ...] = ()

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
        _require_psycopg()
        self.engine_errors = (psycopg.Error,)
        self.folder = Path(folder).resolve()
        if not self.folder.is_dir():
            raise LabelError(f"recordings folder {self.folder} does not exist")
        kind, url = parse_db(db)
        assert kind == "postgresql" and url is not None
        self.url = url
        self.db_path = DbUrl(redact(url))  # type: ignore[assignment]
        self.author = author or default_author()
        self.session = session or uuid.uuid4().hex[:12]
        self.busy_timeout_s = BUSY_TIMEOUT_S if busy_timeout_s is None else float(busy_timeout_s)
        self._local = threading.local()
        self._lock = threading.Lock()
        self._all_conns: list[Any] = []
        self._ro_uri = None
        self._snapshot_dir = None
        self.read_only_reason = "opened read-only" if read_only else None
        try:
            self._migrate()
        except psycopg.Error as e:
            self.close()
            raise self.storage_error(e, "opening it") from e
        except BaseException:
            self.close()
            raise

    def storage_error(self, error: BaseException, doing: str) -> LabelStoreError:
        return pg_error(str(self.db_path), error, doing, self.busy_timeout_s)

    # --- connections and schema -------------------------------------------------------------------
    def _conn(self) -> _PgConn:
        conns: dict[tuple[str, bool, int], _PgConn] | None = getattr(_SHARED, "conns", None)
        if conns is None:
            conns = _SHARED.conns = {}
        key = (self.url, self.read_only_reason is not None, int(self.busy_timeout_s * 1000))
        db = conns.get(key)
        if db is not None and not db.usable:  # the server restarted, or the connection broke
            db.close()
            db = None
        if db is None:
            db = self._connect()
            conns[key] = db
            with _OPEN_LOCK:
                _OPEN.add(db)
        return db

    def _connect(self) -> _PgConn:  # type: ignore[override]
        raw = psycopg.connect(
            self.url,
            autocommit=True,
            connect_timeout=max(2, int(self.busy_timeout_s)),
            application_name="handover-studio",
        )
        try:
            raw.execute(f"SET lock_timeout = {int(self.busy_timeout_s * 1000)}")
            if self.read_only_reason is not None:
                raw.execute("SET default_transaction_read_only = on")
        except BaseException:
            raw.close()
            raise
        return _PgConn(raw)

    def _version(self, db: _PgConn) -> int | None:
        row = db.execute(
            "SELECT 1 FROM information_schema.tables WHERE table_schema = current_schema() "
            "AND table_name = 'handover_schema'"
        ).fetchone()
        if row is None:
            return None
        v = db.execute("SELECT version FROM handover_schema").fetchone()
        return None if v is None else int(v[0])

    def _migrate(self) -> None:
        db = self._conn()
        version = self._version(db)
        if version is not None and version > SCHEMA_VERSION:
            raise LabelError(
                f"{self.db_path} has schema version {version}, newer than this program's {SCHEMA_VERSION}"
            )
        if version == SCHEMA_VERSION:
            return
        if self.read_only_reason is not None:
            raise LabelStoreError(
                f"labels database {self.db_path} has no label tables (schema version {version or 0}) and "
                "is opened read-only: open it once read-write to create them"
            )
        db.execute("BEGIN")
        try:
            db.execute("SELECT pg_advisory_xact_lock(?)", (_MIGRATE_LOCK,))
            db.execute("CREATE TABLE IF NOT EXISTS handover_schema (version INTEGER NOT NULL)")
            version = self._version(db)  # another process may have won
            if version is None:
                db.execute("INSERT INTO handover_schema (version) VALUES (0)")
                version = 0
            for v in range(version, SCHEMA_VERSION):
                PG_MIGRATIONS[v](db)
                db.execute("UPDATE handover_schema SET version = ?", (v + 1,))
            db.execute("COMMIT")
        except BaseException:
            _rollback(db)
            raise

    def schema_version(self) -> int:
        try:
            return int(self._version(self._conn()) or 0)
        except psycopg.Error as e:
            raise self.storage_error(e, "reading its schema version") from e

    def close(self) -> None:
        """Nothing to free: connections are the thread's, shared (:func:`close_connections`)."""

    # --- transactions -----------------------------------------------------------------------------
    def _begin(self, db: Any, recording: str) -> None:
        try:
            # one round trip (no parameters: the simple protocol takes both statements)
            db.raw.execute(f"BEGIN; SELECT pg_advisory_xact_lock({int(_lock_key(recording))})")
        except BaseException:
            _rollback(db)  # a lock timeout leaves the transaction open, aborted
            raise

    def _bump(self, db: Any, recording: str) -> int:
        # the notification is delivered to the listeners at COMMIT, not at all on a rollback
        row = db.execute(
            "WITH r AS (INSERT INTO revisions (recording, rev) VALUES (?, 1) "
            "ON CONFLICT (recording) DO UPDATE SET rev = revisions.rev + 1 RETURNING rev) "
            "SELECT rev, pg_notify(?, json_build_array(?::text, ?::text, rev)::text) FROM r",
            (recording, CHANNEL, ORIGIN, recording),
        ).fetchone()
        return int(row[0])

    def _after_load(self, db: Any) -> None:
        db.execute(
            "SELECT setval(pg_get_serial_sequence('edits', 'id'), COALESCE(MAX(id), 0) + 1, false) FROM edits"
        )

    def _listen_key(self) -> str:
        return f"pg:{self.db_path}"

    def subscribe(self, callback: Callable[[str, int], None]) -> Callable[[], None]:
        """As on SQLite, and also the commits of every other process on the database (LISTEN/NOTIFY)."""
        unsub = super().subscribe(callback)
        _listener_for(self.url, self._listen_key())
        return unsub

    def subscribe_status(self, callback: Callable[[bool, str], None]) -> Callable[[], None]:
        """Call ``callback(False, line)`` when the listener loses the server, ``(True, line)`` when it is
        back; returns the unsubscribe function."""
        lst = _listener_for(self.url, self._listen_key())
        with lst.lock:
            lst.status_listeners.append(callback)

        def unsubscribe() -> None:
            with lst.lock, contextlib.suppress(ValueError):
                lst.status_listeners.remove(callback)

        return unsubscribe


class _Listener:
    """One thread per process and database: LISTEN, and call the subscribers of other processes' commits."""

    RETRY_S = 0.25

    def __init__(self, url: str, key: str) -> None:
        self.url = url
        self.key = key
        self.lock = threading.Lock()
        self.status_listeners: list[Callable[[bool, str], None]] = []
        self.revs: dict[str, int] = {}
        self.ready = threading.Event()
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._run, name=f"labels-listen {key}", daemon=True)
        self.thread.start()

    def _fire(self, recording: str, rev: int) -> None:
        with _LISTENERS_LOCK:
            listeners = list(_LISTENERS.get(self.key, []))
        for cb in listeners:
            try:
                cb(recording, rev)
            except Exception:  # noqa: BLE001 - a dead tab must not stop the others' updates
                log.exception("label listener failed")

    def _status(self, ok: bool, line: str) -> None:
        with self.lock:
            listeners = list(self.status_listeners)
        for cb in listeners:
            try:
                cb(ok, line)
            except Exception:  # noqa: BLE001
                log.exception("label status listener failed")

    def _catch_up(self, conn: Any, announce: bool) -> None:
        rows = conn.execute("SELECT recording, rev FROM revisions").fetchall()
        for rec, rev in rows:
            if self.revs.get(rec) != int(rev):
                self.revs[rec] = int(rev)
                if announce:
                    self._fire(str(rec), int(rev))

    def _handle(self, payload: str) -> None:
        try:
            origin, rec, rev = json.loads(payload)
            rec, rev = str(rec), int(rev)
        except (ValueError, TypeError):
            return
        self.revs[rec] = max(rev, self.revs.get(rec, 0))
        if origin != ORIGIN:
            self._fire(rec, rev)

    def _run(self) -> None:
        where = redact(self.url)
        lost = False
        first = True
        while not self.stopped.is_set():
            try:
                with psycopg.connect(self.url, autocommit=True, connect_timeout=3) as conn:
                    conn.execute(f"LISTEN {CHANNEL}")
                    with contextlib.suppress(psycopg.Error):
                        self._catch_up(conn, announce=not first)
                    if lost:
                        log.warning("labels database %s: reconnected; live updates resume", where)
                        self._status(True, f"labels database {where}: reconnected; live updates resume")
                    lost = False
                    first = False
                    self.ready.set()
                    while not self.stopped.is_set():
                        for n in conn.notifies(timeout=0.5):
                            self._handle(n.payload)
            except psycopg.Error as e:
                if self.stopped.is_set():
                    return

                if not lost:
                    line = (
                        f"labels database {where}: lost the connection to the server "
                        f"({_one_line(e)[:160]}); edits fail until it is back, reconnecting"
                    )
                    log.warning("%s", line)
                    self._status(False, line)
                lost = True
                self.ready.set()
            time.sleep(self.RETRY_S)


_LISTENERS_BY_KEY: dict[str, _Listener] = {}
_LISTENER_LOCK = threading.Lock()


def stop_listeners() -> None:
    """Stop every listener thread of this process (tests, before their server goes away)."""
    with _LISTENER_LOCK:
        listeners = list(_LISTENERS_BY_KEY.values())
        _LISTENERS_BY_KEY.clear()
    for lst in listeners:
        lst.stopped.set()
    for lst in listeners:
        lst.thread.join(2.0)


def _listener_for(url: str, key: str) -> _Listener:
    with _LISTENER_LOCK:
        lst = _LISTENERS_BY_KEY.get(key)
        if lst is None:
            lst = _Listener(url, key)
            _LISTENERS_BY_KEY[key] = lst
    lst.ready.wait(5.0)
    return lst
