"""``handover-studio bench-recording``: open/index time, seek+decode time and peak RSS on a >= 1 GB recording."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from app.commands._args import float_in, int_in, nonnegative_int


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-recording",
        help="benchmark opening, seeking and decoding a large generated recording",
        description="Generate (once; cached) a recording of 640x480 JPEG frames of --size-gb GiB, then measure "
        "open+index time, median/p95 seek+decode of random frames and peak RSS, each in a fresh process, "
        "beside plain mcap iter_decoded_messages. Targets: open <= 5 s, median <= 15 ms, RSS <= 300 MB.",
    )
    p.add_argument(
        "--size-gb", type=float_in(0.001, 1024.0), default=1.0, help="recording size in GiB (default 1.0)"
    )
    p.add_argument(
        "--dir", type=Path, default=None, help="scratch folder (default /tmp/handover-studio-bench)"
    )
    p.add_argument(
        "--seeks",
        type=int_in(1, 1_000_000),
        default=300,
        help="random frames to seek and decode (default 300)",
    )
    p.add_argument(
        "--cache-mb",
        type=int_in(1, 1 << 20),
        default=128,
        help="Recording cache_bytes in MB (default 128, as Recording.open)",
    )
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--delete", action="store_true", help="delete the generated recording afterwards")
    p.add_argument("--json", action="store_true", help="print raw results as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.recording import bench

    result = bench.run(
        args.size_gb,
        args.dir or bench.DEFAULT_DIR,
        seeks=args.seeks,
        seed=args.seed,
        cache_mb=args.cache_mb,
        keep=not args.delete,
    )
    print(json.dumps(result) if args.json else bench.report(result, args.cache_mb))
    return 0
