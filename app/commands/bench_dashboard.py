"""``handover-studio bench-dashboard``: playback rate, seek latency and server memory with a real
headless Chromium as the client (see :mod:`app.server.bench`)."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

from app.commands._args import float_in, int_in, nonnegative_int

DEFAULT_RECORDING = Path("/tmp/handover-studio-bench/bench_1gb.mcap")


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-dashboard",
        help="measure the dashboard in headless Chromium: fps, seek latency, server memory",
        description="Serve the 1 GB benchmark recording (generated if missing), load it in headless Chromium, "
        "play it with overlays and pipelines off, seek to random frames and report the browser-side frame "
        "rate, the seek latency and the server's peak memory.",
    )
    p.add_argument(
        "--recording",
        type=Path,
        default=DEFAULT_RECORDING,
        help="recording to serve (default: the recordings benchmark's 1 GB file, generated if missing)",
    )
    p.add_argument(
        "--play-s",
        type=float_in(0.0, 3600.0, lo_open=True),
        default=10.0,
        help="seconds of playback measured (default 10; 20 with --pipelines)",
    )
    p.add_argument("--seeks", type=int_in(1, 100_000), default=20, help="random seeks measured (default 20)")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--port", type=int_in(1, 65534, "a port in 1..65534"), default=8765)
    p.add_argument(
        "--overlays", action="store_true", help="measure with overlays on (frames decoded, drawn, re-encoded)"
    )
    p.add_argument("--no-peer", action="store_true", help="skip the peer (a plain viser replay loop)")
    p.add_argument(
        "--pipelines",
        action="store_true",
        help="instead: both pipelines on, on make run's sample made longer (or --recording when given): fresh "
        "results a second the page receives against the same pipelines run offline in the same run (target "
        ">= 0.8x), and the time to both first results after ticking the Run boxes",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="--pipelines: measure this many times, offline then the page each time, and judge the median "
        "ratio (the machine's load moves both; a pair measured together shares most of it)",
    )
    p.add_argument("--models-dir", type=Path, default=None, help="model weights (default ../shared/models)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.server import bench

    if args.pipelines:
        given = args.recording if args.recording != DEFAULT_RECORDING else None
        play = args.play_s if args.play_s != 10.0 else 20.0
        if args.repeats < 1:
            print(f"bench-dashboard: --repeats {args.repeats}: give 1 or more", file=sys.stderr)
            return 2
        runs = []
        for k in range(args.repeats):
            rp = bench.run_pipelines(given, play_s=play, port=args.port, models_dir=args.models_dir)
            runs.append(rp)
            if not args.json:
                print(
                    (f"run {k + 1} of {args.repeats}\n" if args.repeats > 1 else "")
                    + bench.report_pipelines(rp)
                )
        if args.repeats > 1:
            ratios = sorted(r["ratio"] for r in runs)
            median = statistics.median(ratios)
            summary = {"ratios": ratios, "median_ratio": median, "pass_median_ratio_0_8": median >= 0.8}
            if not args.json:
                print(
                    f"ratio page / offline over {args.repeats} runs: "
                    + ", ".join(f"{v:.2f}" for v in ratios)
                    + f"; median {median:.2f}x   target >= 0.8"
                )
        if args.json:
            print(json.dumps(runs[0] if args.repeats == 1 else {"runs": runs, **summary}, indent=2))
        return 0

    r = bench.run(
        args.recording,
        play_s=args.play_s,
        seeks=args.seeks,
        seed=args.seed,
        port=args.port,
        peer=not args.no_peer,
        overlays=args.overlays,
    )
    print(json.dumps(r, indent=2) if args.json else bench.report(r))
    return 0
