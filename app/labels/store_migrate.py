"""``labels migrate``: copy a label database to another engine (SQLite <-> PostgreSQL), checked.

Everything moves: tracks, keys (their flags, authors and times), the edit history (ids, sessions,
before/after images, undone state, so undo and redo go on after the move), revisions and scores. The
copy is one transaction into an empty database. Then it is checked two ways: every table read back
row for row, and every recording (whose file is in the recordings folder) exported in every format
from both databases, byte for byte.
"""

from __future__ import annotations

import hashlib
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from app.labels.boxes import LabelError
from app.labels.store import LabelStore, dump_tables, load_tables

EXPORT_FORMATS = ("got10k", "mot", "coco", "cvat", "mcap")


@dataclass
class MigrateReport:
    rows: dict[str, int]
    exports_checked: int = 0  # (recording, format) pairs compared byte for byte
    recordings_missing: list[str] = field(default_factory=list)  # no file to read frame times from


def export_digests(store: LabelStore, recording: str, recording_path: Path) -> dict[str, str]:
    """``{format/file: sha256}`` of every file of every export format of ``recording``'s labels."""
    from app.labels.formats import export_labels
    from app.labels.io import recording_info, tracks_from_store

    info = recording_info(recording_path)
    tracks = tracks_from_store(store, recording)
    if not tracks:
        return {}
    out: dict[str, str] = {}
    stem = Path(recording).stem
    with tempfile.TemporaryDirectory(prefix="handover-migrate-") as tmp:
        for fmt in EXPORT_FORMATS:
            target = {
                "coco": Path(tmp) / fmt / f"{stem}.coco.json",
                "cvat": Path(tmp) / fmt / f"{stem}.cvat.xml",
                "mcap": Path(tmp) / fmt / f"{stem}.labels.mcap",
            }.get(fmt, Path(tmp) / fmt / "val" / stem)
            target.parent.mkdir(parents=True, exist_ok=True)
            for p in export_labels(fmt, tracks, info, target):
                out[f"{fmt}/{p.relative_to(Path(tmp) / fmt).as_posix()}"] = hashlib.sha256(
                    p.read_bytes()
                ).hexdigest()
    return out


def migrate(
    src: LabelStore, dst: LabelStore, folder: Path, *, say: Callable[[str], None] = lambda _s: None
) -> MigrateReport:
    """Copy every row of ``src`` into the empty ``dst`` and check the copy (raises :class:`LabelError`
    naming the first difference; the copy is then left in ``dst`` for inspection)."""
    rows = dump_tables(src)
    before: dict[str, dict[str, str]] = {}
    missing: list[str] = []
    for rec in src.recordings():
        path = folder / rec
        if path.is_file():
            before[rec] = export_digests(src, rec, path)
        else:
            missing.append(rec)
    say(f"{src.db_path}: " + ", ".join(f"{len(v)} {k}" for k, v in rows.items()))
    load_tables(dst, rows)
    back = dump_tables(dst)
    for table, want in rows.items():
        got = back[table]
        if got != want:
            diff = next(
                (i for i, (a, b) in enumerate(zip(want, got, strict=False)) if a != b),
                min(len(want), len(got)),
            )
            raise LabelError(
                f"copy check failed: table {table} of {dst.db_path} differs from {src.db_path} at row {diff} "
                f"({len(got)} rows against {len(want)})"
            )
    n = 0
    for rec, digests in before.items():
        after = export_digests(dst, rec, folder / rec)
        if after != digests:
            bad = sorted(k for k in set(digests) | set(after) if digests.get(k) != after.get(k))
            raise LabelError(
                f"copy check failed: the export of {rec} differs after the move: {', '.join(bad)}"
            )
        n += len({k.split("/", 1)[0] for k in digests})
    return MigrateReport({k: len(v) for k, v in rows.items()}, n, missing)
