"""``--labels-db``: which label database a command uses (also ``$HANDOVER_STUDIO_LABELS_DB``).

``sqlite:PATH`` (or a plain path), ``postgresql://user[:password]@host:port/db``; unset: the SQLite file
beside the recordings. The option sets the variable for the command's run (and restores it after), so
every store the command opens, the dashboard's tabs included, uses the same database.
"""

from __future__ import annotations

import argparse
import functools
import os
from collections.abc import Callable
from typing import Any

DB_ENV = "HANDOVER_STUDIO_LABELS_DB"  # = app.labels.store.DB_ENV (not imported: --help stays instant)
HELP = (
    f"label database: sqlite:PATH or postgresql://user@host:port/db (default: ${DB_ENV}, else "
    "handover_labels.sqlite beside the recordings)"
)


def add_labels_db(p: argparse.ArgumentParser) -> None:
    """Add ``--labels-db`` to ``p`` and make its ``func`` run with it."""
    p.add_argument("--labels-db", dest="labels_db", default=None, metavar="URL", help=HELP)
    fn = p.get_default("func")
    if fn is not None:
        p.set_defaults(func=with_labels_db(fn))


def with_labels_db(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    @functools.wraps(fn)
    def run(args: argparse.Namespace) -> int:
        value = getattr(args, "labels_db", None)
        if value is None:
            return fn(args)
        from app.labels.store import parse_db

        parse_db(value)  # a bad value: one line before anything runs
        old = os.environ.get(DB_ENV)
        os.environ[DB_ENV] = value
        try:
            return fn(args)
        finally:
            if old is None:
                os.environ.pop(DB_ENV, None)
            else:
                os.environ[DB_ENV] = old

    return run


def add_to_all(sub: Any) -> None:
    """``--labels-db`` on every subcommand of a subparsers object (``labels``, ``scores``, ``eval``)."""
    for p in {id(v): v for v in sub.choices.values()}.values():
        add_labels_db(p)
