"""``handover-studio bench-tracking``: the fast tracker, its ablations and OpenCV's trackers, side by side.

On generated approach recordings (``app.generate``; cached under ``recordings/bench_tracking/``, a folder
tagged ``CACHEDIR.TAG`` that the dashboard does not list), all four scenarios x ``--seeds``, plus any
labelled recording given with ``--extra``: every method runs in this process on the same decoded frames,
initialised on the first ground-truth box (one-pass evaluation). Prints the paper's Table 1 and Table 2
as published next to the same tables measured here, and the fused tracker's per-frame latency
(everything but the asynchronous Siamese worker) against CSRT's. Timings on a shared machine are noisy:
read the ratio, measured in the same run. With several ``--siamese-period`` values ours runs at each,
and a delay sweep follows the tables.

The real benchmark (``--real [DIR]``, DIR the shared data root, default ``../shared/data``): every
labelled real sequence (the project's labels in ``recordings/labels/``: the CORSMAL clips, the CORSMAL
benchmark clips, the RGB-D mug; OTB's Coke with its own truth), ours from the first labelled box, CSRT,
KCF and NanoTrack alone (``cv2.TrackerNano``, the same ONNX) from the same box, and ours from its
default start (no box: the detector, then the wrist). A per-clip table of mean / min IoU, the mean over
the clips and the targets. ``--real`` given alone runs only the real benchmark; without it, both run.

Every method's box is scored by its part inside the image, as the truth is the object's visible extent
(``pipelines.common.boxes.clip_to_image``; ours reports that part itself, ``TrackerConfig.box_in_image``);
``--raw-boxes`` scores the boxes as the trackers give them, ours' whole box too, as the earliest saved
runs were. Each saved run says which (``"boxes"``: ``in_image`` or ``raw``; runs saved before
have none, and count as ``raw``). The logic is in ``app/eval/tracking_bench/``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from app.commands._args import add_engine_args, float_in, positive_int
from app.commands._overrides import add_set_option
from app.commands.track import DEPTH_SEGMENT_CHOICES
from app.eval.tracking_bench.methods import DEFAULT_SIAMESE_PERIOD
from app.eval.tracking_bench.options import (
    BENCH_SETS_ITSELF,
    REAL_SETS_ITSELF,
    SCENARIOS,
    BenchOptions,
    names,
    parse_periods,
    parse_phases,
    parse_seeds,
)

DEFAULT_SEEDS = "0,1,2,3,4,5"
DEFAULT_REAL = "../shared/data"


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-tracking",
        help="the fast tracker, its ablations and OpenCV CSRT/KCF/MIL/NanoTrack on the same frames (Tables 1, 2), "
        "and on the labelled real sequences (--real)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenarios", default=None, help=f"comma-separated scenarios (default: {','.join(SCENARIOS)})"
    )
    p.add_argument(
        "--seeds",
        default=None,
        help=f"comma-separated generator seeds per scenario (default {DEFAULT_SEEDS}; constants were chosen "
        "looking at 0-5; 6-11 held out)",
    )
    p.add_argument(
        "--seconds",
        type=float_in(0.0, 600.0, lo_open=True),
        default=4.0,
        help="length of each generated recording",
    )
    p.add_argument(
        "--object",
        default=None,
        help="generate every approach with this object (e.g. 'cup': plain, untextured); default: drawn by the seed",
    )
    p.add_argument("--cache", default="recordings/bench_tracking", help="where generated recordings are kept")
    p.add_argument(
        "--extra",
        action="append",
        default=[],
        metavar="REC[=GT]",
        help="a further labelled recording or video (repeatable); =GT names its ground truth like `track --gt` "
        "(a GOT-10k folder or groundtruth.txt, e.g. from `labels export --format got10k`), else its gt topic "
        "or REC.gt/",
    )
    p.add_argument(
        "--real",
        nargs="?",
        default=None,
        const=DEFAULT_REAL,
        metavar="DIR",
        help=f"the real benchmark on every labelled real sequence whose data is in DIR (the shared data root, "
        f"default {DEFAULT_REAL}); given alone (no --scenarios, --seeds, --extra, --object or --synthetic) "
        f"only the real benchmark runs; 'none' skips it; without --real both run",
    )
    p.add_argument(
        "--clips",
        default="",
        metavar="NAME[,NAME...]",
        help="only these real clips or sets (e.g. handover_c2,otb_coke or corsmal_benchmark); implies --real",
    )
    p.add_argument(
        "--matcher",
        default="nanotrack-thor",
        help="our Siamese matcher: nanotrack-thor (default), nanotrack (cv2.TrackerNano) or ncc",
    )
    p.add_argument(
        "--depth-segment",
        default="parts",
        choices=DEPTH_SEGMENT_CHOICES,
        help="our depth segment: the best one and the parts at its depth that complete it (default), or the "
        "best one alone (the paper's); with --json and --baseline, the two compared on the same recordings",
    )
    p.add_argument(
        "--siamese-period",
        default=str(DEFAULT_SIAMESE_PERIOD),
        metavar="N[,N...]",
        help="our Siamese worker takes every Nth frame and delivers it N frames late (3 = the paper's 10 Hz at "
        "30 fps); several (e.g. 1,3,15) run ours at each and print the delay sweep, the tables at the first",
    )
    p.add_argument(
        "--phases",
        default="0",
        metavar="K[,K...]",
        help="real benchmark: ours (both starts) at each phase of its Siamese's schedule (its first frame after "
        "the start K frames later; which frames it sees, as a real worker's timing shifts them), each clip's "
        "figure the mean over them (e.g. 0,1,2; default 0)",
    )
    p.add_argument(
        "--raw-boxes",
        action="store_true",
        help="score every method's boxes as the tracker gives them, ours' whole box too (the part hanging off "
        "the image included), as the earliest saved runs; default: each box's part inside the image",
    )
    p.add_argument(
        "--methods",
        default="",
        help="only these methods (comma-separated substrings; with --real, of ours, CSRT, KCF, NanoTrack, 'ours default start': the targets are then not judged)",
    )
    add_set_option(
        p,
        "a field of our TrackerConfig for every one of ours' runs (repeatable; e.g. thor_iou_threshold=0.85, "
        "siamese_std=0.04,0.1); saved with each run, and --baseline says when the two ran with different ones",
    )
    p.add_argument(
        "--max-frames", type=positive_int, default=None, help="use the first N frames of each recording"
    )
    p.add_argument(
        "--models-dir",
        default=None,
        help="model weights folder (default: $HANDOVER_STUDIO_MODELS, else the folder models/ beside the real "
        "data root, ../shared/models)",
    )
    p.add_argument(
        "--synthetic", action="store_true", help="use the built-in synthetic scenes, not the generator"
    )
    p.add_argument("--json", default=None, help="also write every run's metrics to this JSON file")
    add_engine_args(
        p, "recordings (real clips)", 1, "; more runs at once measure the latencies under that load"
    )
    p.add_argument(
        "--load",
        action="append",
        default=[],
        metavar="JSON",
        help="print the tables from runs saved with --json instead of running anything (repeatable: the runs "
        "of several files, e.g. seeds run in two processes, are merged)",
    )
    p.add_argument(
        "--baseline",
        action="append",
        default=[],
        metavar="JSON",
        help="also print each method's change against these saved runs (repeatable, merged as --load): "
        "this run minus the baseline's, paired over the recordings both ran, by scenario and by object",
    )
    p.set_defaults(func=run)


def tracker_overrides(items: list[str], reserved: dict[str, str]) -> dict[str, Any]:
    """``--set NAME=VALUE`` items -> TrackerConfig fields (a wrong one fails before anything runs)."""
    from app.commands._overrides import apply_overrides, parse_overrides
    from pipelines.fast_tracking.config import TrackerConfig

    out = parse_overrides(TrackerConfig, items, reserved=reserved)
    apply_overrides(TrackerConfig(), out).check()
    return out


def options(args: argparse.Namespace) -> BenchOptions:
    """The command line as a :class:`BenchOptions`; a bad value fails here, before anything runs."""
    clips = names(args.clips)
    generated_asked = args.scenarios is not None or args.seeds is not None
    generated_asked |= bool(args.extra) or args.object is not None or args.synthetic
    real_only = (args.real not in (None, "none") or bool(clips)) and not generated_asked and not args.load
    real = None if args.real == "none" else Path(args.real or DEFAULT_REAL)
    periods = parse_periods(args.siamese_period)  # a bad value fails now, not after the runs
    sets = getattr(args, "overrides", [])
    return BenchOptions(
        scenarios=()
        if real_only
        else names(",".join(SCENARIOS) if args.scenarios is None else args.scenarios),
        seeds=() if real_only else tuple(parse_seeds(DEFAULT_SEEDS if args.seeds is None else args.seeds)),
        seconds=args.seconds,
        object_name=args.object,
        cache=Path(args.cache),
        extras=tuple((rec, gt or None) for rec, _, gt in (e.partition("=") for e in args.extra)),
        matcher=args.matcher,
        depth_segment=args.depth_segment,
        periods=tuple(periods),
        raw_boxes=args.raw_boxes,
        methods=names(args.methods),
        # so does a bad --set, by the fields each benchmark sets itself
        overrides={} if real_only else tracker_overrides(sets, BENCH_SETS_ITSELF),
        real_overrides={} if real is None else tracker_overrides(sets, REAL_SETS_ITSELF),
        phases=parse_phases(args.phases),
        max_frames=args.max_frames,
        models_dir=models_dir(args.models_dir, real),
        synthetic=args.synthetic,
        real=real,
        clips=clips,
        workers=args.workers or 1,
        engine=args.engine,
        address=args.address,
        json_out=Path(args.json) if args.json else None,
        load=tuple(Path(p) for p in args.load),
        baseline=tuple(Path(p) for p in args.baseline),
    )


def models_dir(given: str | None, real: Path | None) -> Path | None:
    """``--models-dir``, else ``$HANDOVER_STUDIO_MODELS``, else ``models/`` beside the real data root
    (``../shared/models`` beside ``../shared/data``) when there is one, else ``../shared/models`` beside the
    repository (``models_dir_from``); None: the tracker says what is missing."""
    from pipelines.common.detectors import ENV_MODELS_DIR, models_dir_from

    if given is not None or os.environ.get(ENV_MODELS_DIR):
        return models_dir_from(given)
    if real is not None and (real.parent / "models").is_dir():
        return real.parent / "models"
    return models_dir_from(None)


def run(args: argparse.Namespace) -> int:
    from app.eval.tracking_bench.bench import run_bench

    return run_bench(options(args))
