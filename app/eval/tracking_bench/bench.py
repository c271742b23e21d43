"""One ``bench-tracking`` run, start to end: the runs (or the saved ones, ``--load``), the report on
the generated recordings, then the real benchmark's table, and the runs saved with ``--json``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from app.eval.tracking_bench import report
from app.eval.tracking_bench.methods import OURS, PEERS
from app.eval.tracking_bench.options import BenchOptions
from app.eval.tracking_bench.real_registry import find_real_clips, select_clips
from app.eval.tracking_bench.real_report import print_real
from app.eval.tracking_bench.real_run import run_real, selected_real_methods
from app.eval.tracking_bench.runs import (
    at_period,
    load_runs,
    load_saved,
    main_period,
    period_of,
    run_all,
    save_runs,
    scorings,
)
from app.eval.tracking_bench.targets import check_targets

REAL_CACHE = "real"
"""The real sequences that need importing go into this folder of the bench's cache."""


def selected_methods(wanted: tuple[str, ...]) -> list[str]:
    """Ours' and the peers' names that contain one of ``wanted`` (case-insensitive; none: all)."""
    methods = list(OURS) + list(PEERS)
    if wanted:
        keys = [k.lower() for k in wanted]
        methods = [m for m in methods if any(k in m.lower() for k in keys)]
    return methods


def run_bench(opts: BenchOptions) -> int:
    """Run (or reload) and report; returns the exit status."""
    t_start = time.perf_counter()
    methods = selected_methods(opts.methods)
    # read first: a wrong path or clip name fails now, not after the runs
    baseline = load_runs(list(opts.baseline)) if opts.baseline else None
    real: list[dict[str, Any]]
    if opts.load:
        runs, real = load_saved(list(opts.load))
        methods = [m for m in methods if any(r["method"] == m for r in runs)]
        runs = [r for r in runs if r["method"] in methods]
        if opts.clips:
            real = [c for c in real if c["clip"] in opts.clips or c["set"] in opts.clips]
        also = f" and {len(real)} real clips" if real else ""
        print(f"{len(runs)} runs of {len(methods)} methods{also} from {', '.join(map(str, opts.load))}")
        if len(scored := scorings(runs)) > 1:
            print(
                f"  (these runs' boxes are scored in two ways, {' and '.join(sorted(scored))}: the tables mix them)"
            )
    else:
        clips = select_clips(find_real_clips(opts.real), opts.clips) if opts.real is not None else []
        from app.batch.engines import make_engine

        engine = make_engine(opts.engine, opts.workers, opts.address)
        if opts.workers > 1:
            print(
                f"{opts.workers} recordings at once ({opts.engine}): the latencies are measured under that load"
            )
        runs = run_all(opts, methods, engine) if opts.runs_generated else []
        real = run_real(
            clips,
            Path(opts.cache) / REAL_CACHE,
            opts.models_dir,
            opts.real_overrides,
            max_frames=opts.max_frames,
            raw_boxes=opts.raw_boxes,
            engine=engine,
            methods=selected_real_methods(opts.methods),
            phases=opts.phases,
        )
    if runs or not real:
        report_generated(runs, methods, opts, baseline)
    if real:
        print_real(real)
    print(f"\nbench-tracking took {time.perf_counter() - t_start:.0f} s (shared CPU: timings are noisy)")
    if opts.json_out and not opts.load:
        save_runs(opts.json_out, runs, real)
    return 0


def report_generated(
    runs: list[dict[str, Any]],
    methods: list[str],
    opts: BenchOptions,
    baseline: list[dict[str, Any]] | None,
) -> None:
    """Tables 1 and 2, the latency, the steps, by object, the approach state, the delay sweep, the
    change against the baseline and the targets, at the Siamese period asked for first."""
    asked = opts.periods[0]
    all_runs = runs
    present = sorted({p for r in runs if (p := period_of(r)) is not None})
    main = main_period(runs, asked)
    if main != asked:
        print(f"no run of ours at Siamese period {asked} here: the tables are at period {main}")
    runs = at_period(runs, main)
    if len(present) > 1:
        print(
            f"Tables 1 and 2, the steps and the targets below: ours with the Siamese every {main} frames, {main} late"
        )
    lat = {m: [v for r in runs if r["method"] == m for v in r.get("latency_ms_frames", [])] for m in methods}
    scenarios = list(dict.fromkeys(r["scenario"] for r in runs))
    report.print_tables(runs, scenarios, methods)
    report.print_latency(lat, methods)
    report.print_steps(runs, scenarios, methods)
    report.print_by_object(runs, methods)
    report.print_approach(runs, methods)
    if len(present) > 1:
        report.print_delay_sweep(all_runs, scenarios, methods, present)
    if baseline is not None:
        # the baseline at the same period, or at its own (a change of period is what it may measure)
        report.print_against_baseline(runs, at_period(baseline, main_period(baseline, main)), methods)
    print("\nTargets:")
    for line in check_targets(runs, scenarios, lat):
        print(f"  {line}")
