"""``handover-studio bench-batch``: the same generated recordings run serially, with ``batch --engine
local`` and with ``batch --engine ray``, in one run: wall time, speed-up over serial, overhead a task, and
whether every engine's results are byte for byte the serial ones."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.commands._args import positive_int


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-batch",
        help="benchmark batch runs: serial against the local and Ray engines on the same recordings",
        description=__doc__,
    )
    p.add_argument("--kind", default="track", choices=("track", "pose"), help="the command each runs")
    p.add_argument("--recordings", type=positive_int, default=8, help="generated recordings (default 8)")
    p.add_argument("--seconds", type=float, default=3.0, help="length of each (default 3 s)")
    p.add_argument("--workers", type=positive_int, default=None, help="parallel runs (default: the cores)")
    p.add_argument("--engines", default="local,ray", help="engines to time beside serial (default local,ray)")
    p.add_argument(
        "--dir", type=Path, default=Path("/tmp/handover-studio-bench-batch"), help="scratch folder"
    )
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=run, batch_options=None)


def run(args: argparse.Namespace) -> int:
    import json

    from app.batch import bench

    engines = [e for e in args.engines.split(",") if e]
    result = bench.run(
        args.kind,
        n=args.recordings,
        seconds=args.seconds,
        workers=args.workers,
        engines=engines,
        scratch=args.dir,
        options=list(args.batch_options or []),
    )
    print(json.dumps(result, indent=2) if args.json else bench.report(result))
    return 0
