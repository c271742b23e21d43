"""Every method over every sequence, one dict a run (what ``--json`` saves and ``--load`` reads back),
and the helpers that pick runs by the Siamese period they ran at, their ``--set`` config and scoring.

A run: ``recording, scenario, method, metrics`` (:func:`pipelines.metrics.tracking_metrics`), ``boxes``
(``in_image`` or ``raw``; runs saved before the field have none and count as ``raw``),
``latency_ms_median``; ours' runs add ``siamese_period`` and ``config`` (the ``--set`` fields); runs of a
generated recording add ``object`` and the approach-state figures; 640x480 runs ``latency_ms_frames``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.eval.tracking_bench import methods as M
from app.eval.tracking_bench.data import Sequence_, SequenceSpec, load_spec, sequence_specs, true_distances
from app.eval.tracking_bench.options import BenchOptions
from pipelines.common.errors import HandoverStudioError


def period_of(run: dict[str, Any]) -> int | None:
    """The Siamese period one of ours ran at (runs saved before the field: the default); None for a peer."""
    if run["method"] not in M.OURS:
        return None
    return int(run.get("siamese_period", M.DEFAULT_SIAMESE_PERIOD))


def config_of(run: dict[str, Any]) -> str:
    """One of ours' ``--set`` fields as saved, ``defaults`` when none (a peer: ``-``)."""
    if run["method"] not in M.OURS:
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


def run_all(opts: BenchOptions, methods: list[str], engine: Any = None) -> list[dict[str, Any]]:
    """Every method on every recording, ours at each of ``opts.periods`` (the Siamese's); one dict per
    run, in the recordings' order. Serial: one recording in memory at a time. With an ``engine`` of more
    than one worker (``app.batch.engines``), each worker loads and runs its own recordings."""
    specs = sequence_specs(opts)
    if engine is not None and getattr(engine, "workers", 1) > 1 and len(specs) > 1:
        per_sequence = engine.map(_sequence_job, [(opts, methods, spec) for spec in specs])
        return [run for runs in per_sequence for run in runs]
    runs: list[dict[str, Any]] = []
    for spec in specs:
        runs += _sequence_job((opts, methods, spec))
    return runs


def _sequence_job(job: tuple[BenchOptions, list[str], SequenceSpec]) -> list[dict[str, Any]]:
    """One recording loaded and every method run on it (a batch engine's unit of work)."""
    opts, methods, spec = job
    return runs_of_sequence(opts, methods, load_spec(opts, spec))


def runs_of_sequence(opts: BenchOptions, methods: list[str], seq: Sequence_) -> list[dict[str, Any]]:
    """Every method on one recording, ours at each of ``opts.periods``."""
    from pipelines.common.boxes import clip_to_image
    from pipelines.metrics import tracking_metrics

    periods = list(opts.periods)
    scoring = "raw" if opts.raw_boxes else "in_image"
    runs: list[dict[str, Any]] = []
    h, w = seq.frames[0].color.shape[:2]
    print(f"{seq.name} ({seq.scenario}, {len(seq.frames)} frames, {w}x{h})", flush=True)
    for m, period in [(name, p) for name in methods for p in (periods if name in M.OURS else [None])]:
        t0 = time.perf_counter()
        states: list[str] = []
        boxes, ms = (
            M.run_ours(
                seq,
                M.OURS[m],
                opts.matcher,
                opts.models_dir,
                period,
                states,
                opts.depth_segment,
                not opts.raw_boxes,
                opts.overrides,
            )
            if period is not None
            else M.run_peer(seq, m, opts.models_dir)
        )
        if not opts.raw_boxes:
            boxes = clip_to_image(boxes, w, h)
        met = tracking_metrics(boxes, seq.gt, seq.absent)
        run = {"recording": seq.name, "scenario": seq.scenario, "method": m, "metrics": met, "boxes": scoring,
               "latency_ms_median": float(np.median(ms)) if ms else float("nan")}  # fmt: skip
        if period is not None:
            run["siamese_period"] = period
            if opts.overrides:
                run["config"] = {k: list(v) if isinstance(v, tuple) else v for k, v in opts.overrides.items()}
        if seq.obj:
            run["object"] = seq.obj
        if states:
            run.update(approach_metrics(seq, states))
        if (w, h) == (640, 480):  # the latency target's image size
            run["latency_ms_frames"] = [round(float(v), 4) for v in ms]
        runs.append(run)
        label = m if period is None or len(periods) == 1 else f"{m} @{period}"
        print(
            f"  {seq.name:<32} {label:<18} IoU {met['iou_mean']:.3f} worst frame {met['iou_min']:.3f} P {met['precision']:.3f} "
            f"nCLE {met['ncle']:.3f} lost {int(met['n_lost'])}  {np.median(ms) if ms else float('nan'):.1f} ms/frame "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    return runs


def approach_metrics(seq: Sequence_, states: list[str]) -> dict[str, float]:
    """Ours' approach states (from its first frame) against those of the true object position."""
    from pipelines.fast_tracking.approach_state import state_agreement, states_of
    from pipelines.fast_tracking.config import TrackerConfig

    dist = true_distances(seq, TrackerConfig().ee_offset_cam_m)
    if dist is None:
        return {}
    ref = states_of(dist[M.first_box(seq) :])
    return {
        "approach_agreement": state_agreement(states, ref),
        "approach_wait_frames": float(sum(s == "wait" for s in states)),
        "approach_true_wait_frames": float(sum(s == "wait" for s in ref)),
        "approach_frames": float(len(states)),
    }


def save_runs(path: Path, runs: list[dict[str, Any]], real: list[dict[str, Any]]) -> None:
    """``{"runs": [...]}`` (and ``"real": [...]``, the real benchmark's clips, when it ran) to ``path``."""
    data: dict[str, Any] = {"runs": runs}
    if real:
        data["real"] = real
    Path(path).write_text(json.dumps(data, indent=1, default=float) + "\n")


def load_runs(paths: list[Path]) -> list[dict[str, Any]]:
    """The runs saved with ``--json``, merged; the same recording, method and Siamese period twice is an error."""
    return load_saved(paths)[0]


def load_saved(paths: list[Path]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """``(runs, real clips)`` saved with ``--json``, merged; the same recording, method and Siamese period
    twice, or the same real clip twice, is an error naming both files."""
    runs: list[dict[str, Any]] = []
    real: list[dict[str, Any]] = []
    seen: dict[tuple[str, str, int | None], Path] = {}
    seen_clips: dict[str, Path] = {}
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
            file_real = data.get("real", [])
            for c in file_real:
                _ = c["set"], c["frames"], c["methods"]  # what the real table reads: fail here, by name
                if c["clip"] in seen_clips:
                    raise HandoverStudioError(
                        f"{p}: real clip {c['clip']} is also in {seen_clips[c['clip']]}"
                    )
                seen_clips[c["clip"]] = p
        except FileNotFoundError:
            raise HandoverStudioError(f"--load {p}: no such file") from None
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise HandoverStudioError(f"--load {p}: not a bench-tracking --json file ({e!r})") from None
        runs += file_runs
        real += file_real
    return runs, real
