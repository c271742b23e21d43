"""The Siamese quality model (``pipelines.fast_tracking.siamese_quality``) on the labelled real clips:
collect its examples, score it clip by clip with each clip held out, and fit the shipped model.

``python -m app.eval.siamese_quality collect --out DIR [--model PATH] [--clips A,B] [--jobs J]``
    runs ours (``bench-tracking --real``'s configuration: the defaults, the Siamese in lockstep, from the
    first labelled box) on each real clip with ``--model`` (default: a model of zeros, which is the
    tracker without one) and writes, per clip, ``DIR/<clip>.npz`` (each fused Siamese result's features
    and the two boxes' errors against the truth of the result's own frame) and ``DIR/<clip>.json`` (the
    run's mean / min IoU, scored as the bench scores).
``python -m app.eval.siamese_quality loco --examples DIR [--out DIR2] [--clips A,B] [--jobs J]``
    for each clip, fits the model on every other clip's examples, runs ours with it on the held-out clip
    and prints the per-clip table against the collecting run; ``--out`` keeps the held-out runs' own
    examples (a second round of collection, on the model's own trajectories).
``python -m app.eval.siamese_quality fit --examples DIR[,DIR2] --out PATH``
    fits on every clip's examples (the shipped model: ``pipelines/fast_tracking/weights/``).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from app.eval.tracking_bench.bench import REAL_CACHE as BENCH_REAL_CACHE
from app.eval.tracking_bench.options import BenchOptions

REPO = Path(__file__).resolve().parents[2]
REAL_CACHE = REPO / BenchOptions().cache / BENCH_REAL_CACHE
"""Where the real sequences that need importing are imported: the bench's own cache folder."""


SHARED_DATA = REPO.parent / "shared" / "data"


def _clips(names: str | None) -> list[Any]:
    from app.eval.tracking_bench.real_registry import find_real_clips, select_clips

    clips = find_real_clips(SHARED_DATA)
    return select_clips(clips, tuple(n for n in (names or "").split(",") if n))


def run_one(
    clip: Any, model: str | None, out: Path | None, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Ours on ``clip`` with the quality ``model`` (None: zeros) and the ``TrackerConfig`` ``overrides``:
    its mean / min IoU and, with ``out``, its examples written there."""
    import dataclasses
    import tempfile

    from app.eval.tracking_bench import methods as M
    from app.eval.tracking_bench.real_registry import load_clip
    from app.eval.tracking_bench.real_run import real_config, scored_frames
    from pipelines.common.boxes import clip_to_image
    from pipelines.fast_tracking.siamese_quality import QualityModel, box_errors
    from pipelines.metrics import tracking_metrics

    seq = load_clip(clip, REAL_CACHE, None)
    h, w = seq.frames[0].color.shape[:2]
    skip, _first = scored_frames(seq)
    with tempfile.TemporaryDirectory() as tmp:
        if model is None:
            model = str(Path(tmp) / "zero.json")
            QualityModel.zero().save(Path(model))
        cfg = dataclasses.replace(real_config(overrides or {}), siamese_quality=model)
        rows: list[tuple[np.ndarray, tuple[float, float], tuple[float, float], int]] = []
        step_frame: dict[int, int] = {}

        def on_result(i: int, r: Any) -> None:
            step_frame[len(step_frame) + 1] = i
            ev = r.extras.get("siamese_evidence")
            if ev is None:
                return
            j = step_frame.get(int(ev["step"]))
            if j is None or seq.absent[j] or not np.all(np.isfinite(seq.gt[j])) or seq.gt[j][2] <= 0:
                return
            gt = np.asarray(seq.gt[j], np.float64)
            rows.append((ev["x"], box_errors(ev["box"], gt), box_errors(ev["hint"], gt), j))

        from app.commands.bench_tracking import models_dir

        boxes, _ms = M.track(seq, cfg, models_dir(None, SHARED_DATA), on_result=on_result)
    met = tracking_metrics(clip_to_image(boxes, w, h), seq.gt, skip)
    result = {"clip": clip.name, "iou_mean": float(met["iou_mean"]), "iou_min": float(met["iou_min"])}
    result["examples"] = len(rows)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        np.savez(
            out / f"{clip.name}.npz",
            X=np.array([r[0] for r in rows]).reshape(len(rows), -1),
            es=np.array([r[1] for r in rows]).reshape(len(rows), 2),
            ef=np.array([r[2] for r in rows]).reshape(len(rows), 2),
            frame=np.array([r[3] for r in rows], int),
        )
        (out / f"{clip.name}.json").write_text(json.dumps(result) + "\n")
    print(
        f"  {clip.name}: IoU {result['iou_mean']:.3f} / {result['iou_min']:.3f}, {len(rows)} examples",
        flush=True,
    )
    return result


Job = tuple[Any, str | None, Path | None, dict[str, Any]]


def _job(args: Job) -> dict[str, Any]:
    return run_one(*args)


def _map(jobs: list[Job], n: int) -> list[dict[str, Any]]:
    if n <= 1:
        return [_job(j) for j in jobs]
    with ProcessPoolExecutor(n) as ex:
        return list(ex.map(_job, jobs))


def load_examples(dirs: list[Path]) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each clip's examples from the folders ``collect`` wrote (a clip in several: all of them)."""
    out: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for d in dirs:
        for p in sorted(d.glob("*.npz")):
            z = np.load(p)
            out.setdefault(p.stem, []).append((z["X"], z["es"], z["ef"]))
    return {k: tuple(np.concatenate([v[i] for v in vs]) for i in range(3)) for k, vs in out.items()}  # type: ignore[misc]


def fit_without(examples: dict[str, Any], held_out: str | None, l2: float) -> Any:
    from pipelines.fast_tracking.siamese_quality import fit_model

    names = [k for k in sorted(examples) if k != held_out]
    X = np.concatenate([examples[k][0] for k in names])
    es = np.concatenate([examples[k][1] for k in names])
    ef = np.concatenate([examples[k][2] for k in names])
    return fit_model(X, es, ef, l2=l2, trained_on=tuple(names))


def _overrides(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` items, each VALUE a Python literal, checked against ``TrackerConfig``'s fields."""
    import ast
    import dataclasses

    from pipelines.common.errors import HandoverStudioError
    from pipelines.fast_tracking.config import TrackerConfig

    fields = {f.name for f in dataclasses.fields(TrackerConfig)}
    out: dict[str, Any] = {}
    for item in items:
        name, eq, text = item.partition("=")
        if not eq or name not in fields:
            raise HandoverStudioError(f"--set {item!r}: not NAME=VALUE with NAME a TrackerConfig field")
        try:
            out[name] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise HandoverStudioError(f"--set {item!r}: {text!r} is not a Python literal") from None
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m app.eval.siamese_quality", description=__doc__.split("\n")[0]
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--model", default=None)
    c.add_argument("--clips", default=None)
    c.add_argument("--jobs", type=int, default=1)
    lo = sub.add_parser("loco")
    lo.add_argument("--examples", required=True)
    lo.add_argument("--out", type=Path, default=None)
    lo.add_argument("--clips", default=None)
    lo.add_argument("--jobs", type=int, default=1)
    lo.add_argument("--l2", type=float, default=1.0)
    fi = sub.add_parser("fit")
    fi.add_argument("--examples", required=True)
    fi.add_argument("--out", type=Path, required=True)
    fi.add_argument("--l2", type=float, default=1.0)
    for p in (c, lo):
        p.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="NAME=VALUE",
            help='a TrackerConfig field, VALUE a Python literal (matcher_options=(("size_lr",0.37),))',
        )
    a = ap.parse_args(argv)
    from pipelines.common.errors import HandoverStudioError

    try:
        overrides = _overrides(getattr(a, "set", []))
        if a.cmd == "collect":
            _map([(clip, a.model, a.out, overrides) for clip in _clips(a.clips)], a.jobs)
            return 0
        dirs = [Path(d) for d in a.examples.split(",")]
        examples = load_examples(dirs)
        if not examples:
            raise HandoverStudioError(f"no examples (*.npz) in {a.examples}")
        if a.cmd == "fit":
            model = fit_without(examples, None, a.l2)
            model.save(a.out)
            n = sum(len(v[0]) for v in examples.values())
            print(f"wrote {a.out}: fitted on {n} examples of {len(examples)} clips")
            return 0
        clips = [c for c in _clips(a.clips) if c.name in examples]
        models_dir = (a.out or dirs[0]) / "loco_models"
        jobs: list[Job] = []
        for clip in clips:
            path = models_dir / f"{clip.name}.json"
            fit_without(examples, clip.name, a.l2).save(path)
            jobs.append((clip, str(path), a.out, overrides))
        held = _map(jobs, a.jobs)
        print("\n| clip | collecting run | held-out model | change |\n|---|---|---|---|")
        base_all, new_all = [], []
        for r in held:
            base = json.loads((dirs[0] / f"{r['clip']}.json").read_text())
            base_all.append(base["iou_mean"])
            new_all.append(r["iou_mean"])
            print(
                f"| {r['clip']} | {base['iou_mean']:.3f} / {base['iou_min']:.3f} | "
                f"{r['iou_mean']:.3f} / {r['iou_min']:.3f} | {r['iou_mean'] - base['iou_mean']:+.3f} |"
            )
        print(
            f"| **mean over {len(held)}** | {np.mean(base_all):.3f} | {np.mean(new_all):.3f} | "
            f"{np.mean(new_all) - np.mean(base_all):+.3f} |"
        )
        return 0
    except HandoverStudioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
