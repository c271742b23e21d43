"""``handover-studio batch track|pose|eval RECORDING_OR_FOLDER... --out DIR [-- OPTIONS...]``: one command
over many recordings, in parallel on this machine or on a Ray cluster.

Each recording gets ``DIR/<stem>/`` with exactly what the single command writes there (``track REC --out
DIR/<stem> OPTIONS``; ``eval`` runs ``eval tracking`` unless OPTIONS start with ``pose``), written under a
temporary name and renamed when complete. ``DIR/summary.csv`` and ``summary.json`` hold a row a recording
(status, seconds, the one-line error of a failure, the key metrics); the tables ``eval`` writes come over
the whole set (``tracking.csv`` and its plots, ``pose.csv``). What each run printed is in ``DIR/logs/``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.commands._args import positive_int


def register(sub: Any) -> None:
    from app.batch.jobs import KINDS

    p: argparse.ArgumentParser = sub.add_parser(
        "batch",
        help="track, pose or eval over many recordings (local processes or a Ray cluster)",
        description=__doc__,
        epilog="Options after -- go to each single run, e.g. "
        "`batch track recordings/ --out runs -- --init-box gt --max-frames 100`.",
    )
    p.add_argument("kind", choices=KINDS, metavar="track|pose|eval", help="the command each recording runs")
    p.add_argument(
        "recordings", nargs="+", metavar="RECORDING_OR_FOLDER", help="recordings, or folders of them"
    )
    p.add_argument("--out", required=True, help="output folder: DIR/<stem>/ a recording, summary.csv/json")
    p.add_argument("--engine", default="local", choices=("local", "ray"), help="local processes or Ray tasks")
    p.add_argument(
        "--address",
        default=None,
        help="--engine ray: an existing cluster (auto, or ray://HOST:10001); default: a local Ray instance",
    )
    p.add_argument("--workers", type=positive_int, default=None, help="parallel runs (default: the cores)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="skip recordings whose folder is complete; re-run the others (half-written ones included)",
    )
    p.set_defaults(func=run, batch_options=None)


def run(args: argparse.Namespace) -> int:
    from app.batch.run import run_batch
    from app.cli import one_line

    options = list(args.batch_options or [])
    report = run_batch(
        args.kind,
        args.recordings,
        Path(args.out),
        options,
        engine=args.engine,
        workers=args.workers,
        address=args.address,
        resume=args.resume,
    )
    for r in report.results:
        if r.status in ("failed",):
            print(one_line(f"{r.stem}: {r.error}"))
    ok, failed, skipped = report.count("ok"), report.count("failed"), report.count("skipped")
    print(
        f"batch {args.kind}: {ok} done, {failed} failed, {skipped} complete already, in {report.seconds:.1f} s "
        f"-> {Path(args.out) / 'summary.csv'}"
    )
    for t in report.tables:
        print(f"-> {t}")
    if report.interrupted:
        return 130
    return 1 if failed else 0
