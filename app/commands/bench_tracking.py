"""``handover-studio bench-tracking``: the fast tracker, its ablations and OpenCV's trackers, side by side.

On generated approach recordings (``app.generate``; cached under ``recordings/bench_tracking/``, a folder
tagged ``CACHEDIR.TAG`` that the dashboard does not list), all
four scenarios x ``--seeds``, the real CORSMAL clips with the project's labels (``recordings/labels/corsmal``,
when ``../shared/data/corsmal`` is there; scenario ``real``), plus any labelled recording given with
``--extra``: every method runs in
this process on the same decoded frames, initialised on the first ground-truth box (one-pass
evaluation). Prints the paper's Table 1 and Table 2 as published next to the same tables measured
here, and the fused tracker's per-frame latency (everything but the asynchronous Siamese worker)
against CSRT's. Timings on a shared machine are noisy: read the ratio, measured in the same run. With
several ``--siamese-period`` values ours runs at each, and a delay sweep follows the tables.

Every method's box is scored by its part inside the image, as the truth is the object's visible extent
(``pipelines.common.boxes.clip_to_image``; ours reports that part itself, ``TrackerConfig.box_in_image``);
``--raw-boxes`` scores the boxes as the trackers give them, ours' whole box too, as every run saved
before dc8e7f3 was. Each saved run says which (``"boxes"``: ``in_image`` or ``raw``; runs saved before
have none, and count as ``raw``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from app.cache_dir import mark_cache_dir
from app.commands._overrides import add_set_option
from app.commands.track import DEPTH_SEGMENT_CHOICES
from pipelines.common.errors import HandoverStudioError
from pipelines.metrics import MIN_RUNS_TO_RESOLVE

if TYPE_CHECKING:
    from pipelines.metrics import PairedDifference

log = logging.getLogger(__name__)

SCENARIOS = ("simple", "fast", "occlusion", "adversarial")
OURS = {  # method name -> ablation; rows of the paper's Table 2
    "THOR-f (siamese only)": "siamese",
    "THOR-fo (+flow)": "siamese_flow",
    "THOR-fod (ours, full)": "full",
    "compensated (no adaptation)": "compensated",
    "simple KF": "simple",
}
PEERS = ("CSRT", "KCF", "MIL", "NanoTrack")
DEFAULT_SIAMESE_PERIOD = 3  # the paper's 10 Hz Siamese at 30 fps; runs saved without the field had it


def parse_periods(text: str) -> list[int]:
    """``--siamese-period``: ``3`` or ``1,3,15`` -> [3] / [1, 3, 15] (duplicates dropped, order kept)."""
    try:
        periods = [int(t) for t in str(text).split(",") if t.strip()]
    except ValueError:
        periods = []
    if not periods or any(p < 1 for p in periods):
        raise HandoverStudioError(
            f"--siamese-period {text!r}: give whole numbers of frames >= 1, comma-separated (e.g. 3 or 1,3,15)"
        )
    return list(dict.fromkeys(periods))


def period_of(run: dict[str, Any]) -> int | None:
    """The Siamese period one of ours ran at (runs saved before the field: the default); None for a peer."""
    if run["method"] not in OURS:
        return None
    return int(run.get("siamese_period", DEFAULT_SIAMESE_PERIOD))


BENCH_SETS_ITSELF = {
    "ablation": "--methods",
    "siamese_mode": "--siamese-period (the bench runs the Siamese in lockstep)",
    "siamese_period": "--siamese-period",
    "matcher": "--matcher",
    "depth_segment": "--depth-segment",
    "box_in_image": "--raw-boxes",
    "detector": "nothing: the bench starts every method from the first truth box",
    "keypoints": "nothing: the bench starts every method from the first truth box",
}
"""TrackerConfig fields the bench sets itself, with the option that sets them (``--set`` refuses them)."""


def tracker_overrides(items: list[str]) -> dict[str, Any]:
    """``--set NAME=VALUE`` items -> TrackerConfig fields (a wrong one fails before anything runs)."""
    from app.commands._overrides import apply_overrides, parse_overrides
    from pipelines.fast_tracking.config import TrackerConfig

    out = parse_overrides(TrackerConfig, items, reserved=BENCH_SETS_ITSELF)
    apply_overrides(TrackerConfig(), out).check()
    return out


def config_of(run: dict[str, Any]) -> str:
    """One of ours' ``--set`` fields as saved, ``defaults`` when none (a peer: ``-``)."""
    if run["method"] not in OURS:
        return "-"
    cfg = run.get("config") or {}
    return ", ".join(f"{k}={v}" for k, v in sorted(cfg.items())) or "defaults"


def scorings(runs: list[dict[str, Any]]) -> set[str]:
    """How these runs' boxes were scored: ``in_image`` or ``raw`` (runs saved before the field: raw)."""
    return {r.get("boxes", "raw") for r in runs}


def at_period(runs: list[dict[str, Any]], period: int) -> list[dict[str, Any]]:
    """Ours' runs at ``period`` and every peer's run (a peer has no Siamese period)."""
    return [r for r in runs if period_of(r) in (None, period)]


def main_period(runs: list[dict[str, Any]], wanted: int) -> int:
    """The period the tables read: ``wanted`` when ours ran at it, else the one ours ran at most."""
    counts: dict[int, int] = {}
    for r in runs:
        if (p := period_of(r)) is not None:
            counts[p] = counts.get(p, 0) + 1
    if not counts or wanted in counts:
        return wanted
    return max(counts, key=lambda p: counts[p])


# The paper's tables as published (IoU %, min IoU %, P %, nCLE).
PAPER_TABLE1 = {
    "simple": {"Yolov7-f": (71.17, 24.70, 91.13, 0.75), "THOR": (63.69, 17.80, 82.15, 0.78),
               "STARK": (71.22, 31.04, 90.41, 0.84), "ours": (71.93, 34.15, 92.37, 0.67)},
    "fast": {"Yolov7-f": (65.50, 25.21, 85.89, 0.78), "THOR": (59.28, 8.40, 69.32, 0.82),
             "STARK": (65.78, 0.0, 86.46, 0.98), "ours": (66.79, 25.82, 86.79, 0.69)},
    "occlusion": {"Yolov7-f": (52.76, 0.0, 53.60, 0.88), "THOR": (47.92, 0.0, 31.82, 0.83),
                  "STARK": (55.51, 0.0, 60.21, 0.80), "ours": (58.22, 10.97, 65.17, 0.78)},
    "adversarial": {"Yolov7-f": (65.24, 14.96, 70.23, 0.83), "THOR": (55.20, 15.91, 63.22, 0.82),
                    "STARK": (54.98, 2.52, 62.75, 0.96), "ours": (66.54, 31.19, 73.60, 0.68)},
}  # fmt: skip
PAPER_TABLE2 = {
    "simple": {"THOR-f": (63.42, 18.13, 76.25, 0.74), "THOR-fo": (65.69, 23.98, 85.85, 0.74),
               "THOR-fod (ours)": (70.51, 30.48, 92.89, 0.66), "compensated": (64.70, 16.79, 77.76, 0.77),
               "simple": (60.27, 15.20, 68.33, 0.79)},
    "fast": {"THOR-f": (59.39, 10.62, 84.02, 0.67), "THOR-fo": (61.88, 17.96, 86.70, 0.66),
             "THOR-fod (ours)": (66.79, 25.82, 86.79, 0.69), "compensated": (60.30, 14.79, 73.80, 0.73),
             "simple": (51.04, 9.97, 52.83, 0.79)},
    "occlusion": {"THOR-f": (48.26, 0.00, 42.39, 0.83), "THOR-fo": (52.68, 9.12, 52.79, 0.79),
                  "THOR-fod (ours)": (58.22, 10.97, 65.17, 0.78), "compensated": (54.92, 0.0, 55.90, 0.80),
                  "simple": (48.31, 0.0, 48.30, 0.86)},
    "adversarial": {"THOR-f": (55.33, 18.56, 57.42, 0.76), "THOR-fo": (60.55, 27.31, 67.61, 0.72),
                    "THOR-fod (ours)": (66.54, 31.19, 73.60, 0.68), "compensated": (59.61, 10.64, 69.40, 0.76),
                    "simple": (48.53, 2.75, 45.86, 0.97)},
}  # fmt: skip
PAPER_LATENCY_S = {"THOR": 0.1036, "Yolov7-f": 0.0352, "STARK": 0.0333, "ours": 0.0183}


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-tracking",
        help="the fast tracker, its ablations and OpenCV CSRT/KCF/MIL/NanoTrack on the same frames (Tables 1, 2)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated scenarios")
    p.add_argument(
        "--seeds",
        default="0,1,2,3,4,5",
        help="comma-separated generator seeds per scenario (constants were chosen looking at 0-5; 6-11 held out)",
    )
    p.add_argument("--seconds", type=float, default=4.0, help="length of each generated recording")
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
        default="../shared/data/corsmal",
        metavar="DIR",
        help="folder of the CORSMAL clips labelled in recordings/labels/corsmal (scenario 'real'); 'none' skips",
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
        "--raw-boxes",
        action="store_true",
        help="score every method's boxes as the tracker gives them, ours' whole box too (the part hanging off "
        "the image included), as the runs saved before dc8e7f3; default: each box's part inside the image",
    )
    p.add_argument("--methods", default="", help="only these methods (comma-separated substrings)")
    add_set_option(
        p,
        "a field of our TrackerConfig for every one of ours' runs (repeatable; e.g. thor_iou_threshold=0.85, "
        "siamese_std=0.04,0.1); saved with each run, and --baseline says when the two ran with different ones",
    )
    p.add_argument("--max-frames", type=int, default=None, help="use the first N frames of each recording")
    p.add_argument(
        "--models-dir", default=None, help="model weights folder (default: $HANDOVER_STUDIO_MODELS)"
    )
    p.add_argument(
        "--synthetic", action="store_true", help="use the built-in synthetic scenes, not the generator"
    )
    p.add_argument("--json", default=None, help="also write every run's metrics to this JSON file")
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


# --- data ---------------------------------------------------------------------------------------------
class Sequence_:
    def __init__(
        self,
        name: str,
        scenario: str,
        frames: list[Any],
        gt: np.ndarray,
        absent: np.ndarray,
        obj: str = "",
    ) -> None:
        self.name, self.scenario, self.frames, self.gt, self.absent = name, scenario, frames, gt, absent
        self.obj = obj  # the generator's object ("" when the recording does not say)


def load_recording(
    path: Path, scenario: str | None, max_frames: int | None, gt_arg: str | None = None
) -> Sequence_:
    """A recording or video with its ground truth (``gt_arg``: a GOT-10k folder, or the recording's
    own), its frames decoded into memory; scenario ``real`` when it has none of the generator's."""
    from app.commands.track import load_ground_truth, open_source
    from app.eval.tracking import object_of, scenario_of

    src = open_source(path)
    try:
        gt = load_ground_truth(path, src, gt_arg)
        if gt is None:
            raise HandoverStudioError(f"{path}: no ground truth (gt topic or {path.with_suffix('.gt')}/)")
        n = len(src) if max_frames is None else min(len(src), max_frames)
        frames = [src.frame(i) for i in range(n)]
        # a recording without the generator's scenario (a robot bag, a video) is a row of its own
        has_meta = hasattr(src, "metadata")  # a video has none
        sc = scenario or (scenario_of(src) if has_meta else "all")
        sc = "real" if sc == "all" else sc
        obj = object_of(src) if has_meta else ""
    finally:
        src.close()
    return Sequence_(path.stem, sc, frames, gt[0][:n], gt[1][:n], obj)


def load_sequences(args: argparse.Namespace) -> Iterator[Sequence_]:
    """The bench's recordings, one at a time (a 4 s recording decoded is ~250 MB with its depth, so
    only the one being run is kept in memory), generated into ``--cache`` when missing."""
    scenarios = [s for s in args.scenarios.split(",") if s]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    extras = [e.partition("=") for e in args.extra]
    for rec, _, _gt in extras:  # a wrong path is reported before anything runs
        if not Path(rec).exists():
            raise HandoverStudioError(f"--extra {rec}: no such file")
    gen = None
    version = 0
    if not args.synthetic:
        try:
            from app.generate.approach import generate_approach
            from app.generate.scenes.approach import APPROACH_VERSION

            gen = generate_approach
            version = APPROACH_VERSION
        except ImportError as e:
            log.warning("scenario generator unavailable (%s): using the built-in synthetic scenes", e)
    for sc in scenarios:
        for seed in seeds:
            if gen is None:
                from pipelines.fast_tracking.synthetic import make_sequence

                n = int(round(args.seconds * 30))
                s = make_sequence(
                    sc, seed=seed, n_frames=n if args.max_frames is None else min(n, args.max_frames)
                )
                yield Sequence_(f"synthetic_{sc}_s{seed}", sc, s.frames, s.gt_xywh, s.absent)
                continue
            obj = f"_{args.object}" if args.object else ""
            # the generator's version in the name: a recording cached by another version is not reused
            path = Path(args.cache) / f"approach_{sc}_s{seed}_{args.seconds:g}s{obj}_v{version}.mcap"
            mark_cache_dir(path.parent, "handover-studio bench-tracking")  # the dashboard leaves it out
            if not path.is_file():
                t0 = time.perf_counter()
                gen(path, scenario=sc, seed=seed, seconds=args.seconds, object_name=args.object)
                print(f"generated {path} in {time.perf_counter() - t0:.0f} s", flush=True)
            yield load_recording(path, sc, args.max_frames)
    for video, labels in real_clips(args.real):
        yield load_recording(video, None, args.max_frames, str(labels))
    for rec, _, gt_arg in extras:
        yield load_recording(Path(rec), None, args.max_frames, gt_arg or None)


REAL_LABELS = Path(__file__).resolve().parents[2] / "recordings" / "labels" / "corsmal"
"""The project's GOT-10k labels of the CORSMAL clips, one folder per clip (see its README)."""


def real_clips(real_dir: str) -> list[tuple[Path, Path]]:
    """(video, label folder) of every labelled clip found in ``real_dir`` ('none': none)."""
    if real_dir == "none":
        return []
    if not Path(real_dir).is_dir():
        log.warning("%s not found: the real clips are left out (pass --real DIR, or --real none)", real_dir)
        return []
    out = []
    for labels in sorted(p for p in REAL_LABELS.glob("*") if (p / "groundtruth.txt").is_file()):
        video = Path(real_dir) / f"{labels.name}.mp4"
        if video.is_file():
            out.append((video, labels))
        else:
            log.warning("%s has labels but %s is missing", labels.name, video)
    return out


# --- methods ----------------------------------------------------------------------------------------------
def _first_box(seq: Sequence_) -> int:
    for i in range(len(seq.gt)):
        if not seq.absent[i] and np.all(np.isfinite(seq.gt[i])) and seq.gt[i][2] > 0:
            return i
    return -1


def true_distances(seq: Sequence_, ee_cam_m: tuple[float, float, float]) -> list[float | None] | None:
    """The end effector's distance to the true object on each frame (None where it is absent), from the
    generator's object pose in the colour camera's frame; None when the recording has no such pose."""
    out: list[float | None] = []
    for f, absent in zip(seq.frames, seq.absent, strict=True):
        g = f.extras.get("gt_object") if f.extras else None
        if not isinstance(g, dict) or g.get("position_m") is None:
            return None
        if f.camera is not None and g.get("frame_id") not in (None, "", f.camera.frame_id):
            return None
        p = np.asarray(g["position_m"], dtype=np.float64)
        out.append(None if absent else float(np.linalg.norm(p - np.asarray(ee_cam_m))))
    return out


def run_ours(
    seq: Sequence_,
    ablation: str,
    matcher: str,
    models_dir: Path | None,
    period: int = 3,
    states: list[str] | None = None,
    depth_segment: str = "parts",
    box_in_image: bool = True,
    overrides: dict[str, Any] | None = None,
) -> tuple[np.ndarray, list[float]]:
    from app.commands._overrides import apply_overrides
    from pipelines.fast_tracking.config import TrackerConfig
    from pipelines.fast_tracking.runner import FastTracker

    cfg = TrackerConfig(
        matcher=matcher,
        ablation=ablation,
        depth_segment=depth_segment,
        box_in_image=box_in_image,
        siamese_mode="lockstep",
        siamese_period=period,
        detector=None,
        keypoints=None,
    )
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    tracker = FastTracker(cfg, models_dir=models_dir)
    out = np.full((len(seq.frames), 4), np.nan)
    lat: list[float] = []
    first = _first_box(seq)
    try:
        x, y, w, h = (float(v) for v in seq.gt[first])
        tracker.reset((x, y, w, h))
        for i in range(first, len(seq.frames)):
            r = tracker.step(seq.frames[i])
            if r.box_xywh is not None:
                out[i] = r.box_xywh
            if i > first:
                lat.append(r.latency_ms["fused"])
            if states is not None:
                states.append(r.approach_state)
    finally:
        tracker.close()
    return out, lat


def make_opencv_tracker(name: str, models_dir: Path | None) -> Any:
    import cv2

    from pipelines.common.detectors import find_model

    if name == "NanoTrack":
        p = cv2.TrackerNano_Params()  # type: ignore[attr-defined]
        p.backbone = str(find_model("nanotrack_v2_backbone.onnx", models_dir, what="NanoTrack backbone"))
        p.neckhead = str(find_model("nanotrack_v2_head.onnx", models_dir, what="NanoTrack head"))
        return cv2.TrackerNano_create(p)  # type: ignore[attr-defined]
    factory = getattr(cv2, f"Tracker{name}_create", None) or getattr(cv2.legacy, f"Tracker{name}_create")
    return factory()


def run_peer(seq: Sequence_, name: str, models_dir: Path | None) -> tuple[np.ndarray, list[float]]:
    out = np.full((len(seq.frames), 4), np.nan)
    lat: list[float] = []
    first = _first_box(seq)
    tr = make_opencv_tracker(name, models_dir)
    x, y, w, h = (int(round(v)) for v in seq.gt[first])
    tr.init(np.ascontiguousarray(seq.frames[first].color[..., ::-1]), (x, y, max(w, 2), max(h, 2)))
    out[first] = seq.gt[first]
    for i in range(first + 1, len(seq.frames)):
        bgr = np.ascontiguousarray(seq.frames[i].color[..., ::-1])
        t0 = time.perf_counter()
        ok, box = tr.update(bgr)
        lat.append((time.perf_counter() - t0) * 1e3)
        if ok:
            out[i] = box
    return out, lat


# --- tables ---------------------------------------------------------------------------------------------
def aggregate(runs: list[dict[str, Any]], scenario: str, method: str) -> dict[str, float] | None:
    from pipelines.metrics import scenario_min_iou

    rs = [r for r in runs if r["scenario"] == scenario and r["method"] == method]
    if not rs:
        return None

    def mean(k: str) -> float:
        v = [r["metrics"][k] for r in rs if not math.isnan(r["metrics"][k])]
        return float(np.mean(v)) if v else float("nan")

    return {
        "IoU": 100 * mean("iou_mean"),
        "min IoU": 100 * scenario_min_iou([r["metrics"]["iou_mean"] for r in rs]),
        "P": 100 * mean("precision"),
        "nCLE": mean("ncle"),
        "runs": float(len(rs)),
    }


def _row(label: str, vals: tuple[float, ...] | None, width: int = 30) -> str:
    if vals is None:
        return f"  {label:<{width}} {'-':>7} {'-':>7} {'-':>7} {'-':>6}"
    iou_, mn, p, ncle = vals[:4]
    return f"  {label:<{width}} {iou_:7.2f} {mn:7.2f} {p:7.2f} {ncle:6.2f}"


def print_tables(runs: list[dict[str, Any]], scenarios: list[str], methods: list[str]) -> None:
    head = f"  {'method':<30} {'IoU':>7} {'minIoU':>7} {'P':>7} {'nCLE':>6}"
    t1 = [m for m in methods if m == "THOR-fod (ours, full)" or m in PEERS]
    t2 = [m for m in methods if m in OURS]
    for title, paper, ours in (
        ("Table 1: comparison (paper: Yolov7-f, THOR, STARK; here: OpenCV trackers)", PAPER_TABLE1, t1),
        ("Table 2: ablation of measurement sources (M) and the Kalman filter (KF)", PAPER_TABLE2, t2),
    ):
        print(f"\n{title}")
        for sc in scenarios:
            print(f"{sc}: paper (as published){' ' * 14}| measured here")
            left = [_row(k, v, 22) for k, v in paper.get(sc, {}).items()]
            right = []
            for m in ours:
                a = aggregate(runs, sc, m)
                right.append(_row(m, None if a is None else (a["IoU"], a["min IoU"], a["P"], a["nCLE"])))
            print(f"  {'':<22} {'IoU':>7} {'minIoU':>7} {'P':>7} {'nCLE':>6} |{head[1:]}")
            for i in range(max(len(left), len(right))):
                lt = left[i] if i < len(left) else " " * 54
                rt = right[i][1:] if i < len(right) else ""
                print(f"{lt} |{rt}")


STEPS = (  # (scenario-independent) ablation steps of Table 2, each expected to raise IoU
    ("THOR-f (siamese only)", "THOR-fo (+flow)"),
    ("THOR-fo (+flow)", "THOR-fod (ours, full)"),
    ("simple KF", "compensated (no adaptation)"),
    ("compensated (no adaptation)", "THOR-fod (ours, full)"),
)


def step_difference(runs: list[dict[str, Any]], scenario: str, a: str, b: str) -> PairedDifference:
    """``pipelines.metrics.PairedDifference`` of ``b - a`` in IoU points over the recordings both ran."""
    from pipelines.metrics import paired_difference

    def per_run(m: str) -> dict[str, float]:
        return {
            r["recording"]: 100 * r["metrics"]["iou_mean"]
            for r in runs
            if r["scenario"] == scenario and r["method"] == m
        }

    ra, rb = per_run(a), per_run(b)
    common = [k for k in ra if k in rb]
    return paired_difference([ra[k] for k in common], [rb[k] for k in common])


def _short(m: str) -> str:
    return m.split(" (")[0] if m.startswith("THOR") else m.split(" (")[0].replace(" KF", "")


def format_difference(d: PairedDifference) -> str:
    tied = f", {d.ties} tied" if d.ties else ""
    return f"{d.mean:+.1f} [{d.lo:+.1f}, {d.hi:+.1f}] points, won {d.wins}/{d.n} runs{tied}"


def verdict(d: PairedDifference) -> str:
    """Whether the runs resolve a paired difference: its interval excludes 0 over enough runs."""
    if d.resolved:
        return "resolved"
    return "within run-to-run noise" if d.n >= MIN_RUNS_TO_RESOLVE else f"{d.n} run(s): too few to resolve"


def print_steps(runs: list[dict[str, Any]], scenarios: list[str], methods: list[str]) -> None:
    """Each ablation step as a paired difference with its bootstrap interval: whether the runs resolve it."""
    print(
        "\nAblation steps, paired over recordings (b - a in mean IoU points, 95 % bootstrap CI, runs b won):"
    )
    for sc in scenarios:
        for a, b in STEPS:
            if a in methods and b in methods:
                d = step_difference(runs, sc, a, b)
                print(f"  {sc:<12} {_short(a):>10} -> {_short(b):<12} {format_difference(d)}  ({verdict(d)})")


def print_delay_sweep(
    runs: list[dict[str, Any]], scenarios: list[str], methods: list[str], periods: list[int]
) -> None:
    """Ours' rows at each Siamese period: mean IoU over the recordings run at every period, and delay
    compensation's step (simple KF -> compensated) paired per scenario at each period."""
    ours = [
        m for m in methods if m in OURS and any(period_of(r) is not None and r["method"] == m for r in runs)
    ]
    keys = {(r["recording"], r["method"], period_of(r)) for r in runs}
    recs = sorted(
        {r["recording"] for r in runs if all((r["recording"], m, p) in keys for m in ours for p in periods)}
    )
    print(
        "\nSiamese delay sweep (ours' rows; the Siamese takes every Nth frame and delivers it N frames late): "
        f"mean IoU (%) over the {len(recs)} recordings run at every period"
    )
    if not recs:
        print("  (no recording was run at every period with every one of these methods)")
        return
    comp = ("simple KF", "compensated (no adaptation)")
    with_step = all(m in ours for m in comp)
    print(f"  {'period':>6}  " + "  ".join(f"{_short(m):>12}" for m in ours)
          + ("   simple -> compensated, by scenario" if with_step else ""))  # fmt: skip
    for p in periods:
        at = [r for r in runs if period_of(r) == p and r["recording"] in recs]
        means = [np.mean([100 * r["metrics"]["iou_mean"] for r in at if r["method"] == m]) for m in ours]
        line = f"  {p:>6}  " + "  ".join(f"{v:12.1f}" for v in means)
        if with_step:
            steps = []
            for sc in scenarios:
                d = step_difference(at, sc, *comp)
                steps.append(f"{sc} {d.mean:+.1f} [{d.lo:+.1f}, {d.hi:+.1f}]{'*' if d.resolved else ''}")
            line += "   " + ", ".join(steps)
        print(line)
    if with_step:
        print("  (* resolved: the 95 % bootstrap interval excludes 0)")


def print_against_baseline(
    runs: list[dict[str, Any]], baseline: list[dict[str, Any]], methods: list[str]
) -> None:
    """Each method's change against ``baseline`` (saved runs of the same recordings, before a change):
    this run's mean IoU minus the baseline's, paired over the recordings both ran, over all of them, by
    scenario and by object, with the bootstrap interval and whether the runs resolve it."""
    from pipelines.metrics import paired_difference

    print(
        "\nAgainst the baseline (this run - the baseline, mean IoU points, paired over the recordings both ran, "
        "95 % bootstrap CI, runs won):"
    )
    cfgs = {config_of(r) for r in runs} - {"-"}, {config_of(r) for r in baseline} - {"-"}
    if cfgs[0] != cfgs[1]:
        print(
            f"  (ours ran with {'; '.join(sorted(cfgs[0]))}; the baseline with {'; '.join(sorted(cfgs[1]))})"
        )
    scored = scorings(runs), scorings(baseline)
    if scored[0] != scored[1]:
        print(
            f"  (the boxes are scored differently: this run {'/'.join(sorted(scored[0]))}, the baseline "
            f"{'/'.join(sorted(scored[1]))}; --raw-boxes scores as the runs saved before dc8e7f3)"
        )
    any_pair = False
    for m in methods:
        a = {r["recording"]: r for r in baseline if r["method"] == m}
        b = {r["recording"]: r for r in runs if r["method"] == m}
        common = [k for k in b if k in a]
        if not common:
            continue
        any_pair = True
        if all(a[k]["metrics"]["iou_mean"] == b[k]["metrics"]["iou_mean"] for k in common):
            print(f"  {m:<30} {'all':<12} unchanged on all {len(common)} runs")
            continue
        groups: list[tuple[str, list[str]]] = [("all", common)]
        groups += [
            (sc, [k for k in common if b[k]["scenario"] == sc])
            for sc in dict.fromkeys(b[k]["scenario"] for k in common)
        ]
        objects = sorted({b[k]["object"] for k in common if b[k].get("object")})
        groups += [(o, [k for k in common if b[k].get("object") == o]) for o in objects]
        for name, keys in groups:
            d = paired_difference(
                [100 * a[k]["metrics"]["iou_mean"] for k in keys],
                [100 * b[k]["metrics"]["iou_mean"] for k in keys],
            )
            print(f"  {m:<30} {name:<12} {format_difference(d)}  ({verdict(d)})")
    if not any_pair:
        print(
            f"  (no recording and method in both: this run has e.g. {runs[0]['recording'] if runs else '-'}, "
            f"the baseline {baseline[0]['recording'] if baseline else '-'})"
        )


def print_by_object(runs: list[dict[str, Any]], methods: list[str]) -> None:
    """Mean IoU (%) of each method per object, over every scenario, and the objects of ours' worst runs.

    Runs saved before the object was recorded (no ``object`` key) are left out."""
    objects = sorted({r["object"] for r in runs if r.get("object")})
    if not objects:
        return
    print("\nMean IoU (%) by object, all scenarios (runs):")
    print(f"  {'method':<30}" + "".join(f" {o:>16}" for o in objects))
    for m in methods:
        cells = []
        for o in objects:
            v = [r["metrics"]["iou_mean"] for r in runs if r["method"] == m and r.get("object") == o]
            v = [x for x in v if not math.isnan(x)]
            cells.append(f" {f'{100 * float(np.mean(v)):.1f} ({len(v)})':>16}" if v else f" {'-':>16}")
        if any(c.strip() != "-" for c in cells):
            print(f"  {m:<30}" + "".join(cells))
    ours = "THOR-fod (ours, full)"
    worst = []
    for sc in dict.fromkeys(r["scenario"] for r in runs):
        rs = [r for r in runs if r["scenario"] == sc and r["method"] == ours and r.get("object")]
        rs = [r for r in rs if not math.isnan(r["metrics"]["iou_mean"])]
        if rs:
            w = min(rs, key=lambda r: r["metrics"]["iou_mean"])
            worst.append(f"{sc} {w['object']} ({100 * w['metrics']['iou_mean']:.1f})")
    if worst:
        print(f"  ours' worst run per scenario: {', '.join(worst)}")


def _worst_run(runs: list[dict[str, Any]], scenario: str, method: str) -> str:
    """The recording whose mean IoU is the method's min IoU in the scenario."""
    rs = [r for r in runs if r["scenario"] == scenario and r["method"] == method]
    rs = [r for r in rs if not math.isnan(r["metrics"]["iou_mean"])]
    return min(rs, key=lambda r: r["metrics"]["iou_mean"])["recording"] if rs else "-"


def check_targets(runs: list[dict[str, Any]], scenarios: list[str], lat: dict[str, list[float]]) -> list[str]:
    out = []
    ours = "THOR-fod (ours, full)"
    if ours in lat and lat[ours]:
        med = float(np.median(lat[ours]))
        out.append(
            f"fused latency median {med:.2f} ms: target <= 10 ms at 640x480: {'met' if med <= 10 else 'MISSED'}"
        )
        if lat.get("CSRT"):
            csrt_ms = float(np.median(lat["CSRT"]))
            out.append(
                f"CSRT update median {csrt_ms:.2f} ms; ours / CSRT = {med / csrt_ms:.2f}: target <= 0.33: "
                f"{'met' if med / csrt_ms <= 1 / 3 else 'MISSED'}"
            )
    for sc in scenarios:
        a = aggregate(runs, sc, ours)
        if a is None:
            continue
        c = aggregate(runs, sc, "CSRT")
        if c is not None:
            out.append(
                f"{sc}: mean IoU ours {a['IoU']:.1f} vs CSRT {c['IoU']:.1f}: {'met' if a['IoU'] >= c['IoU'] else 'MISSED'}"
            )
        peers = {m: aggregate(runs, sc, m) for m in PEERS}
        best = max(
            ((m, v["min IoU"]) for m, v in peers.items() if v is not None), key=lambda t: t[1], default=None
        )
        if best is not None:
            ok = a["min IoU"] > best[1]
            out.append(
                f"{sc}: min IoU ours {a['min IoU']:.1f} ({_worst_run(runs, sc, ours)}) vs best peer {best[0]} "
                f"{best[1]:.1f} ({_worst_run(runs, sc, best[0])}): {'met' if ok else 'MISSED'}"
            )
        chain = [aggregate(runs, sc, m) for m in ("THOR-f (siamese only)", "THOR-fo (+flow)", ours)]
        if all(v is not None for v in chain):
            ious = [v["IoU"] for v in chain if v is not None]
            ok = ious[0] <= ious[1] <= ious[2]
            kf = [aggregate(runs, sc, m) for m in ("simple KF", "compensated (no adaptation)", ours)]
            kious = [v["IoU"] for v in kf if v is not None]
            ok_kf = len(kious) == 3 and kious[0] <= kious[1] <= kious[2]
            why = [
                f"{_short(sa)} -> {_short(sb)} {format_difference(d)}"
                + ("" if d.resolved else f", {verdict(d)}")
                for sa, sb in STEPS
                if (d := step_difference(runs, sc, sa, sb)).n and d.mean < 0
            ]
            out.append(
                f"{sc}: ablation IoU siamese {ious[0]:.1f} <= +flow {ious[1]:.1f} <= +depth {ious[2]:.1f}: "
                f"{'met' if ok else 'MISSED'}; simple {kious[0] if kious else float('nan'):.1f} <= compensated "
                f"{kious[1] if len(kious) > 1 else float('nan'):.1f} <= adaptive: {'met' if ok_kf else 'MISSED'}"
                + (f" ({'; '.join(why)})" if why else "")
            )
    return out


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    methods = list(OURS) + list(PEERS)
    asked = parse_periods(args.siamese_period)  # a bad value fails now, not after the runs
    args.tracker_overrides = tracker_overrides(getattr(args, "overrides", []))  # so does a bad --set
    if args.methods:
        keys = [k.strip().lower() for k in args.methods.split(",") if k.strip()]
        methods = [m for m in methods if any(k in m.lower() for k in keys)]
    # read first: a wrong path fails now, not after the runs
    baseline = load_runs([Path(p) for p in args.baseline]) if args.baseline else None
    if args.load:
        runs = load_runs([Path(p) for p in args.load])
        methods = [m for m in methods if any(r["method"] == m for r in runs)]
        runs = [r for r in runs if r["method"] in methods]
        print(f"{len(runs)} runs of {len(methods)} methods from {', '.join(args.load)}")
        if len(scored := scorings(runs)) > 1:
            print(
                f"  (these runs' boxes are scored in two ways, {' and '.join(sorted(scored))}: the tables mix them)"
            )
    else:
        runs = run_all(args, methods, asked)
    all_runs = runs
    present = sorted({p for r in runs if (p := period_of(r)) is not None})
    main = main_period(runs, asked[0])
    if main != asked[0]:
        print(f"no run of ours at Siamese period {asked[0]} here: the tables are at period {main}")
    runs = at_period(runs, main)
    if len(present) > 1:
        print(
            f"Tables 1 and 2, the steps and the targets below: ours with the Siamese every {main} frames, {main} late"
        )
    lat = {m: [v for r in runs if r["method"] == m for v in r.get("latency_ms_frames", [])] for m in methods}
    scenarios = list(dict.fromkeys(r["scenario"] for r in runs))
    print_tables(runs, scenarios, methods)
    print(
        "\nPer-frame latency at 640x480, median over all frames (ms; ours = fused, without the async Siamese worker):"
    )
    for m in methods:
        if lat[m]:
            print(f"  {m:<30} {np.median(lat[m]):7.2f}")
    if not any(lat.values()):
        print("  (no 640x480 recording in this run)")
    print(
        f"  paper (Jetson Xavier): ours {PAPER_LATENCY_S['ours'] * 1e3:.1f} ms, THOR {PAPER_LATENCY_S['THOR'] * 1e3:.1f} ms"
    )
    print_steps(runs, scenarios, methods)
    print_by_object(runs, methods)
    print_approach(runs, methods)
    if len(present) > 1:
        print_delay_sweep(all_runs, scenarios, methods, present)
    if baseline is not None:
        # the baseline at the same period, or at its own (a change of period is what it may measure)
        print_against_baseline(runs, at_period(baseline, main_period(baseline, main)), methods)
    print("\nTargets:")
    for line in check_targets(runs, scenarios, lat):
        print(f"  {line}")
    print(f"\nbench-tracking took {time.perf_counter() - t_start:.0f} s (shared CPU: timings are noisy)")
    if args.json and not args.load:
        Path(args.json).write_text(json.dumps({"runs": all_runs}, indent=1, default=float) + "\n")
    return 0


def run_all(args: argparse.Namespace, methods: list[str], periods: list[int]) -> list[dict[str, Any]]:
    """Every method on every recording (one recording in memory at a time), ours at each of ``periods``
    (the Siamese's); one dict per run."""
    from pipelines.common.boxes import clip_to_image
    from pipelines.metrics import tracking_metrics

    models_dir = Path(args.models_dir) if args.models_dir else None
    scoring = "raw" if args.raw_boxes else "in_image"
    runs: list[dict[str, Any]] = []
    for seq in load_sequences(args):
        h, w = seq.frames[0].color.shape[:2]
        print(f"{seq.name} ({seq.scenario}, {len(seq.frames)} frames, {w}x{h})", flush=True)
        for m, period in [(name, p) for name in methods for p in (periods if name in OURS else [None])]:
            t0 = time.perf_counter()
            states: list[str] = []
            boxes, ms = (
                run_ours(
                    seq,
                    OURS[m],
                    args.matcher,
                    models_dir,
                    period,
                    states,
                    args.depth_segment,
                    not args.raw_boxes,
                    args.tracker_overrides,
                )
                if period is not None
                else run_peer(seq, m, models_dir)
            )
            if not args.raw_boxes:
                boxes = clip_to_image(boxes, w, h)
            met = tracking_metrics(boxes, seq.gt, seq.absent)
            run = {"recording": seq.name, "scenario": seq.scenario, "method": m, "metrics": met, "boxes": scoring,
                   "latency_ms_median": float(np.median(ms)) if ms else float("nan")}  # fmt: skip
            if period is not None:
                run["siamese_period"] = period
                if args.tracker_overrides:
                    run["config"] = {
                        k: list(v) if isinstance(v, tuple) else v for k, v in args.tracker_overrides.items()
                    }
            if seq.obj:
                run["object"] = seq.obj
            if states:
                run.update(approach_metrics(seq, states))
            if (w, h) == (640, 480):  # the latency target's image size
                run["latency_ms_frames"] = [round(float(v), 4) for v in ms]
            runs.append(run)
            label = m if period is None or len(periods) == 1 else f"{m} @{period}"
            print(
                f"  {label:<30} IoU {met['iou_mean']:.3f} worst frame {met['iou_min']:.3f} P {met['precision']:.3f} "
                f"nCLE {met['ncle']:.3f} lost {int(met['n_lost'])}  {np.median(ms) if ms else float('nan'):.1f} ms/frame "
                f"({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
        del seq  # the next recording replaces it
    return runs


def approach_metrics(seq: Sequence_, states: list[str]) -> dict[str, float]:
    """Ours' approach states (from its first frame) against those of the true object position."""
    from pipelines.fast_tracking.approach_state import state_agreement, states_of
    from pipelines.fast_tracking.config import TrackerConfig

    dist = true_distances(seq, TrackerConfig().ee_offset_cam_m)
    if dist is None:
        return {}
    ref = states_of(dist[_first_box(seq) :])
    return {
        "approach_agreement": state_agreement(states, ref),
        "approach_wait_frames": float(sum(s == "wait" for s in states)),
        "approach_true_wait_frames": float(sum(s == "wait" for s in ref)),
        "approach_frames": float(len(states)),
    }


def print_approach(runs: list[dict[str, Any]], methods: list[str]) -> None:
    """The approach state (section 4) of each of ours against the true object's, over all its frames."""
    rows = [(m, [r for r in runs if r["method"] == m and "approach_agreement" in r]) for m in methods]
    rows = [(m, rs) for m, rs in rows if rs]
    if not rows:
        return
    print("\nApproach state (walk / move_ee / grasp / wait) against the state of the true object position:")
    for m, rs in rows:
        n = sum(r["approach_frames"] for r in rs)
        agree = sum(r["approach_agreement"] * r["approach_frames"] for r in rs) / n
        wait = sum(r["approach_wait_frames"] for r in rs)
        true_wait = sum(r["approach_true_wait_frames"] for r in rs)
        print(
            f"  {m:<30} {100 * agree:5.1f} % of {int(n)} frames; 'wait' on {int(wait)} (the truth's: {int(true_wait)})"
        )


def load_runs(paths: list[Path]) -> list[dict[str, Any]]:
    """The runs saved with ``--json``, merged; the same recording, method and Siamese period twice is an error."""
    runs: list[dict[str, Any]] = []
    seen: dict[tuple[str, str, int | None], Path] = {}
    for p in paths:
        try:
            data = json.loads(p.read_text())
            file_runs = data["runs"]
            for r in file_runs:
                key = (r["recording"], r["method"], period_of(r))
                _ = r["scenario"], r["metrics"]["iou_mean"]  # what the tables read: fail here, by name
                if key in seen:
                    at = "" if key[2] is None else f" at Siamese period {key[2]}"
                    raise HandoverStudioError(f"{p}: {key[1]} on {key[0]}{at} is also in {seen[key]}")
                seen[key] = p
        except FileNotFoundError:
            raise HandoverStudioError(f"--load {p}: no such file") from None
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise HandoverStudioError(f"--load {p}: not a bench-tracking --json file ({e!r})") from None
        runs += file_runs
    return runs
