"""``handover-studio labels export|import|show|set|accept|propagate|history|undo|migrate``: ground-truth boxes.

Labels live in the recordings folder's database (``handover_labels.sqlite``), or the one ``--labels-db``
names (SQLite or PostgreSQL); recordings are never modified. Exports write every frame (interpolated
ones included).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.commands._args import frame_number, int_in, positive_int, track_id
from app.commands._image_limit import add_max_image_pixels
from app.commands._labels_db import add_to_all

FORMATS = ("got10k", "mot", "coco", "cvat", "mcap")


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "labels",
        help="export, import, show or propagate a recording's ground-truth boxes",
        description="Ground-truth boxes of a recording, kept in the recordings folder's label database.",
    )
    lsub = p.add_subparsers(dest="labels_command", metavar="ACTION", required=True)

    e = lsub.add_parser(
        "export", help="write the labels as GOT-10k, MOT, COCO, CVAT video 1.1 or an MCAP sidecar"
    )
    e.add_argument("recording", help="the .mcap recording")
    e.add_argument("--format", required=True, choices=FORMATS)
    e.add_argument(
        "--out", required=True, help="folder (got10k, mot) or file (coco .json, cvat .xml, mcap .mcap)"
    )
    e.add_argument("--track", type=track_id, default=None, help="got10k: which track (default: the first)")
    e.add_argument(
        "--labels-only",
        action="store_true",
        help="got10k: the label files without the frames (labels to commit beside third-party video); "
        "the toolkit's loaders need the frames",
    )
    add_max_image_pixels(e)
    e.set_defaults(func=run_export)

    i = lsub.add_parser(
        "import",
        help="read labels into the database (new tracks and keys; --replace to overwrite existing keys)",
    )
    i.add_argument("recording")
    i.add_argument("--format", required=True, choices=FORMATS)
    i.add_argument(
        "path", help="a GOT-10k folder or groundtruth.txt, a MOT gt.txt, a COCO .json, a CVAT .xml"
    )
    i.add_argument(
        "--author",
        default=None,
        help="written in the edit history (default: $HANDOVER_STUDIO_AUTHOR or the user)",
    )
    i.add_argument(
        "--replace",
        action="store_true",
        help="overwrite the keys the database already has for the tracks in the file (their other keys "
        "are removed); without it an import that would change an existing key is refused",
    )
    add_max_image_pixels(i)
    i.set_defaults(func=run_import)

    s = lsub.add_parser("show", help="list the tracks and keys of a recording")
    s.add_argument("recording")
    add_max_image_pixels(s)
    s.set_defaults(func=run_show)

    k = lsub.add_parser(
        "set",
        help="key one frame: a box (x,y,w,h pixels), or absent; the operator's key, not machine-made",
    )
    k.add_argument("recording")
    k.add_argument("--frame", type=frame_number, required=True)
    what = k.add_mutually_exclusive_group(required=True)
    what.add_argument("--box", default=None, metavar="X,Y,W,H", help="the box's top-left corner and size")
    what.add_argument("--absent", action="store_true", help="the object is out of view on this frame")
    k.add_argument(
        "--cover",
        type=int_in(0, 8, "visible eighths 0..8"),
        default=None,
        help="visible eighths of the object (8 = not occluded; default: the frame's current value, else 8)",
    )
    k.add_argument("--track", type=track_id, default=1, help="the track (created if new; default 1)")
    k.add_argument("--author", default=None)
    add_max_image_pixels(k)
    k.set_defaults(func=run_set)

    a = lsub.add_parser(
        "accept", help="mark machine-made keys as reviewed (a person's): all, or those of --frames A-B"
    )
    a.add_argument("recording")
    a.add_argument("--track", type=track_id, default=1)
    a.add_argument("--frames", default=None, metavar="A-B", help="only keys on frames A..B (inclusive)")
    a.add_argument("--author", default=None)
    a.set_defaults(func=run_accept)

    g = lsub.add_parser("propagate", help="track a labelled box over a span of frames (machine-made keys)")
    g.add_argument("recording")
    g.add_argument("--track", type=track_id, default=1)
    g.add_argument("--from", dest="start", type=frame_number, required=True, help="a frame with a box")
    g.add_argument(
        "--to",
        dest="stop",
        type=frame_number,
        required=True,
        help="last frame (smaller than --from: backward)",
    )
    g.add_argument("--backend", default="fast", help="fast (the fast tracker), nanotrack, csrt or kcf")
    g.add_argument(
        "--models-dir", default=None, help="folder of the ONNX weights (default $HANDOVER_STUDIO_MODELS)"
    )
    g.add_argument("--author", default=None)
    add_max_image_pixels(g)
    g.set_defaults(func=run_propagate)

    h = lsub.add_parser("history", help="list a recording's edits: when, who, what, how many rows")
    h.add_argument("recording")
    h.add_argument("--author", default=None, help="only this author's edits")
    h.add_argument("--limit", type=positive_int, default=50, help="newest first, at most this many (50)")
    h.set_defaults(func=run_history)

    u = lsub.add_parser(
        "undo", help="undo a person's last edits of a recording (refused where someone changed a box since)"
    )
    u.add_argument("recording")
    u.add_argument("--author", required=True, help="whose edits (as `labels history` lists them)")
    u.add_argument("--last", type=positive_int, default=1, help="how many of their latest edits (1)")
    u.set_defaults(func=run_undo)
    add_to_all(lsub)

    m = lsub.add_parser(
        "migrate",
        help="copy a label database to another (SQLite <-> PostgreSQL): everything, checked by exports",
        description="Copy every track, key, edit (history and undo state), revision and score into an "
        "empty database, then check it: every table row for row, and every recording's export in every "
        "format byte for byte.",
    )
    m.add_argument(
        "--from", dest="source", required=True, metavar="URL", help="sqlite:PATH or postgresql://..."
    )
    m.add_argument(
        "--to", dest="target", required=True, metavar="URL", help="sqlite:PATH or postgresql://..."
    )
    m.add_argument(
        "--recordings",
        default=None,
        help="the recordings folder (default: the SQLite side's folder): the exports are checked there",
    )
    m.set_defaults(func=run_migrate)


def _open(recording: str, author: str | None = None) -> tuple[Any, str, Any]:
    from app.labels.io import recording_info
    from app.labels.store import environment_author, open_store_for

    store, key = open_store_for(recording, author=author or environment_author())
    return store, key, recording_info(recording)


def run_export(args: argparse.Namespace) -> int:
    from app.labels.formats import export_labels
    from app.labels.io import tracks_from_store
    from app.labels.store import LabelError

    store, key, info = _open(args.recording)
    tracks = tracks_from_store(store, key)
    if not tracks:
        raise LabelError(f"no labels for {key} in {store.db_path}")
    if args.format == "got10k" and not args.labels_only:  # a GOT-10k sequence holds its frames
        from app.labels.io import frame_jpegs
        from app.recording.reader import Recording

        with Recording.open(args.recording) as rec:
            paths = export_labels(
                args.format, tracks, info, args.out, track_id=args.track, images=frame_jpegs(rec)
            )
        n_images = sum(1 for p in paths if p.suffix == ".jpg")
        paths = [p for p in paths if p.suffix != ".jpg"]
        print(f"{n_images} frames as {args.out}/00000001.jpg...")
    else:
        paths = export_labels(args.format, tracks, info, args.out, track_id=args.track)
    for p in paths:
        print(p)
    return 0


def run_import(args: argparse.Namespace) -> int:
    from app.labels.io import import_recording

    store, key, info = _open(args.recording, args.author)
    done = import_recording(store, key, info, args.format, args.path, replace=args.replace)
    for t in done:
        print(
            f"track {t.track_id} ({t.label}): {t.keys} keys: {t.added} added, {t.replaced} replaced, "
            f"{t.removed} removed, {t.unchanged} unchanged" + (", label renamed" if t.relabelled else "")
        )
    added, replaced, removed = (sum(getattr(t, a) for t in done) for a in ("added", "replaced", "removed"))
    print(f"{added} keys added, {replaced} replaced, {removed} removed, into {store.db_path}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from app.labels.io import tracks_from_store

    store, key, info = _open(args.recording)
    print(f"{key}: {info.n_frames} frames {info.width}x{info.height}, database {store.db_path}")
    for t in tracks_from_store(store, key):
        labels = t.frames(info.n_frames)
        present = sum(1 for lab in labels if lab is not None and not lab.absent)
        machine = sum(1 for lab in labels if lab is not None and lab.machine)
        print(
            f"track {t.track_id} ({t.label}): {len(t.keys)} keys, {present} frames with a box, {machine} machine-made"
        )
        for k in t.keys:
            box = "absent" if k.absent else ",".join(f"{v:g}" for v in k.box_xywh or ())
            print(f"  {k.frame:6d} {box} cover {k.cover}/8{' machine' if k.machine else ''}")
    return 0


def _frame_in(frame: int, n_frames: int, recording: str) -> None:
    from app.labels.store import LabelError

    if not 0 <= frame < n_frames:
        raise LabelError(f"--frame {frame}: {recording} has frames 0..{n_frames - 1}")


def run_set(args: argparse.Namespace) -> int:
    from app.commands.track import check_box_on_image, parse_box
    from app.labels.store import LabelError

    store, key, info = _open(args.recording, args.author)
    _frame_in(args.frame, info.n_frames, args.recording)
    store.ensure_track(key, args.track)
    if args.absent:
        if args.cover is not None:
            raise LabelError("--cover: an absent frame has no box to cover")
        store.mark_absent(key, args.track, args.frame)
        print(f"track {args.track} frame {args.frame}: absent (a key by {store.author})")
        return 0
    box = parse_box(args.box, "--box")
    check_box_on_image(box, info.width, info.height, "--box")
    k = store.set_box(key, args.track, args.frame, box, cover=args.cover, op="set box")
    shown = ",".join(f"{v:g}" for v in k.box_xywh or ())
    print(f"track {args.track} frame {args.frame}: {shown} cover {k.cover}/8 (a key by {store.author})")
    return 0


def _frame_span(text: str) -> range:
    from app.labels.store import LabelError

    a, sep, b = text.partition("-")
    try:
        lo, hi = int(a), int(b if sep else a)
    except ValueError:
        raise LabelError(f"--frames must be A-B frame numbers, got {text!r}") from None
    if not 0 <= lo <= hi < 2**31:
        raise LabelError(f"--frames must be A-B with 0 <= A <= B, got {text!r}")
    return range(lo, hi + 1)


def run_accept(args: argparse.Namespace) -> int:
    store, key, _info = _open(args.recording, args.author)
    span = None if args.frames is None else _frame_span(args.frames)
    keys = store.keys(key, args.track)
    frames = None if span is None else [k.frame for k in keys if k.frame in span]
    n = store.accept(key, args.track, frames) if frames is None or frames else 0
    where = "" if span is None else f" on frames {span.start}-{span.stop - 1}"
    print(f"track {args.track}: {n} machine-made keys{where} accepted by {store.author}")
    return 0


def run_propagate(args: argparse.Namespace) -> int:
    from app.labels.propagation import propagate
    from app.labels.store import LabelError
    from app.recording.reader import Recording

    store, key, _info = _open(args.recording, args.author)
    with Recording.open(args.recording) as rec:
        for flag, f in (("--from", args.start), ("--to", args.stop)):
            if not 0 <= f < len(rec):
                raise LabelError(f"{flag} {f}: {args.recording} has frames 0..{len(rec) - 1}")

        def progress(done: int, total: int) -> None:
            if done % 25 == 0 or done == total:
                print(f"\r{done}/{total}", end="", file=sys.stderr, flush=True)

        res = propagate(
            store,
            key,
            args.track,
            rec.frame,
            args.start,
            args.stop,
            backend=args.backend,
            progress=progress,
            models_dir_path=args.models_dir,
        )
    print(file=sys.stderr)
    print(
        f"{len(res.keys)} frames propagated ({res.reason}) to frame {res.reached} in {res.seconds:.2f} s ({res.fps:.1f} fps)"
    )
    return 0


def run_history(args: argparse.Namespace) -> int:
    import datetime as dt

    store, key, _info = _open(args.recording)
    edits = [e for e in store.history(key, limit=100_000) if args.author is None or e.author == args.author]
    print(
        f"{key}: {len(edits)} edits in {store.db_path}"
        + ("" if len(edits) <= args.limit else f", newest {args.limit}:")
    )
    for e in edits[: args.limit]:
        when = dt.datetime.fromtimestamp(e.t_ns / 1e9, dt.UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]
        print(f"  {e.id:6d} {when}Z  {e.author:<20} {e.op:<14} {e.n_rows:4d} rows  {e.state}")
    return 0


def run_undo(args: argparse.Namespace) -> int:
    from app.labels.store import LabelConflictError

    store, key, _info = _open(args.recording, args.author)
    done: list[Any] = []
    while len(done) < args.last:
        try:
            got = store.undo_author(key, args.author, 1)
        except LabelConflictError as e:
            raise LabelConflictError(f"{len(done)} undone, then refused: {e}" if done else str(e)) from None
        if not got:
            print(f"{args.author} has {'no more' if done else 'no'} live edits of {key}")
            break
        done.append(got[0])
        print(f"undone: edit {got[0].id} ({got[0].op}, {got[0].n_rows} rows) by {got[0].author}")
    return 0


def _store_at(url: str, folder: Any) -> Any:
    from pathlib import Path

    from app.labels.store import LabelError, LabelStore, parse_db

    kind, where = parse_db(url)
    if where is None:
        raise LabelError(f"{url!r}: name the database (sqlite:PATH or postgresql://...)")
    if kind == "sqlite":
        return LabelStore(folder or Path(where).resolve().parent, db_path=Path(where))
    return LabelStore(folder or Path.cwd(), db=url)


def run_migrate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from app.labels.store import LabelError, parse_db
    from app.labels.store_migrate import migrate

    folder = Path(args.recordings) if args.recordings else None
    if folder is None:
        for url in (args.source, args.target):
            kind, where = parse_db(url)
            if kind == "sqlite" and where is not None:
                folder = Path(where).resolve().parent
                break
    if folder is None:
        raise LabelError("--recordings: name the recordings folder (neither side is a SQLite file)")
    if not folder.is_dir():
        raise LabelError(f"--recordings {folder}: not a folder")
    if parse_db(args.source)[0] == "sqlite" and not Path(parse_db(args.source)[1] or "").is_file():
        raise LabelError(f"--from {args.source}: no such database file")
    src = _store_at(args.source, folder)
    dst = _store_at(args.target, folder)
    report = migrate(src, dst, folder, say=print)
    print(
        f"copied into {dst.db_path}: "
        + ", ".join(f"{n} {t}" for t, n in report.rows.items())
        + f"; checked: every table row for row, {report.exports_checked} exports byte for byte"
    )
    if report.recordings_missing:
        print(
            f"not export-checked (no file under {folder}): {', '.join(report.recordings_missing[:5])}"
            + (" ..." if len(report.recordings_missing) > 5 else "")
        )
    return 0
