"""``handover-studio eval tracking|pose|scores``: the papers' tables from recordings, labels and scores.

- ``eval tracking REC... --pred METHOD=DIR`` (GOT-10k-style ``DIR/NAME.txt`` per recording) and/or
  ``--run full,simple,...`` (the fast tracker with those ablations): Tables 1-2 (IoU, min IoU, P, nCLE)
  by scenario and method, CSV and PNG; with ``--out``, ``runs.json`` holds each run's figures (what
  ``batch eval`` builds its whole-set tables from).
  Those are the ``paper`` protocol's figures; the same runs by the ``got10k`` (AO, SR50, SR75) and
  ``otb`` (success AUC, 20 px precision) protocols are printed too and written to
  ``tracking_got10k.csv``, ``tracking_otb.csv`` and ``protocols.json`` (each block with what it counts).
- ``eval pose REC...``: the pose pipeline against the recorded joints: Table I (MAE, RMSE, RT) and the
  breakdowns by object, pose, height, depth.
- ``eval scores FOLDER``: Table II and Fig. 5 from the subjective scores.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.commands._args import positive_int
from app.commands._labels_db import add_to_all


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "eval",
        help="tracking (Tables 1-2), pose (Table I) and score (Table II) tables with PNG plots",
        description=__doc__,
    )
    esub = p.add_subparsers(dest="eval_command", metavar="WHAT", required=True)
    t = esub.add_parser("tracking", help="tracker results vs ground-truth boxes")
    t.add_argument("recordings", nargs="+")
    t.add_argument(
        "--pred", action="append", default=[], metavar="METHOD=DIR", help="result files DIR/NAME.txt"
    )
    t.add_argument(
        "--run", default="", help="comma-separated fast-tracker ablations to run, e.g. full,simple"
    )
    t.add_argument("--models-dir", default=None)
    t.add_argument("--out", default=None, help="folder for tracking.csv and PNG plots")
    t.set_defaults(func=run_tracking)

    q = esub.add_parser("pose", help="pose predictions vs recorded joints")
    q.add_argument("recordings", nargs="+")
    q.add_argument(
        "--keypoints", default="mediapipe", help="keypoint backend (topic: the recording's keypoints)"
    )
    q.add_argument("--model", default=None, help="pose model path (default: the project's)")
    q.add_argument("--stride", type=positive_int, default=1, help="evaluate every N-th frame")
    q.add_argument("--out", default=None)
    q.set_defaults(func=run_pose)

    s = esub.add_parser("scores", help="Table II and Fig. 5 from the subjective scores of a folder")
    s.add_argument("folder")
    s.add_argument("--out", default=None)
    s.set_defaults(func=run_scores)
    add_to_all(esub)


def _write(out: str | None, name: str, text: str) -> None:
    if out:
        from app import atomic
        from app.labels.boxes import LabelError

        d = Path(out)
        try:
            atomic.write_text(d / name, text)
        except OSError as e:
            raise LabelError(f"{e.filename or d / name}: cannot write: {e.strerror or e}") from None
        print(f"-> {d / name}")


def run_tracking(args: argparse.Namespace) -> int:
    from app.batch.summary import runs_json
    from app.eval import tracking as ev
    from app.eval.tables import csv_text, text_table
    from app.labels.boxes import LabelError
    from app.recording.reader import Recording

    preds: dict[str, Path] = {}
    for item in args.pred:
        method, sep, folder = item.partition("=")
        if not sep:
            raise LabelError(f"--pred needs METHOD=DIR, got {item!r}")
        preds[method] = Path(folder)
    ablations = [a for a in args.run.split(",") if a]
    if not preds and not ablations:
        raise LabelError("give tracker results with --pred METHOD=DIR or run the tracker with --run full")
    from app.labels.io import recording_info

    runs = []
    for path in map(Path, args.recordings):
        with Recording.open(path) as rec:
            gt = ev.ground_truth(path, rec)
            scenario = ev.scenario_of(rec)
            info = recording_info(path, rec)
            size = (info.width, info.height)  # GOT-10k's clip bound
            for method, folder in preds.items():
                pred = ev.predictions_from_file(folder / f"{path.stem}.txt", len(rec))
                runs.append(ev.evaluate_run(path.name, scenario, method, pred, gt, size))
            for ablation in ablations:
                models = Path(args.models_dir) if args.models_dir else None
                pred = ev.run_fast_tracker(rec, gt, ablation=ablation, models_dir=models)
                runs.append(ev.evaluate_run(path.name, scenario, ablation, pred, gt, size))
            print(f"{path.name}: ground truth from {gt.source}")
    rows = ev.table_rows(runs)
    print(f"paper: {ev.PROTOCOL_COUNTS['paper']}")
    print(text_table(rows, ev.TABLE_COLUMNS))
    _write(args.out, "tracking.csv", csv_text(rows, ev.TABLE_COLUMNS))
    protocols = ev.protocol_rows(runs)
    for name, columns in (("got10k", ev.GOT10K_COLUMNS), ("otb", ev.OTB_COLUMNS)):
        print(f"\n{name}: {ev.PROTOCOL_COUNTS[name]}")
        print(text_table(protocols[name], columns))
        _write(args.out, f"tracking_{name}.csv", csv_text(protocols[name], columns))
    import json

    _write(args.out, "protocols.json", json.dumps(ev.protocol_report(runs), indent=1) + "\n")
    _write(args.out, "runs.json", runs_json(runs))
    if args.out:
        for p in ev.plot_rows(rows, Path(args.out)):
            print(f"-> {p}")
    return 0


def run_pose(args: argparse.Namespace) -> int:
    from app.batch.summary import runs_json
    from app.eval import pose as ev
    from app.eval.tables import csv_text, text_table
    from app.recording.reader import Recording
    from pipelines.occlusion_pose.runner import PoseConfig, PosePipeline

    pipeline = PosePipeline(
        PoseConfig(keypoints=args.keypoints), model_path=Path(args.model) if args.model else None
    )
    runs = []
    for path in map(Path, args.recordings):
        with Recording.open(path) as rec:
            runs.append(ev.run_pose(rec, pipeline, stride=args.stride))
    rows = ev.table_rows(runs)
    print(text_table(rows, ev.TABLE_COLUMNS))
    _write(args.out, "pose.csv", csv_text(rows, ev.TABLE_COLUMNS))
    _write(args.out, "runs.json", runs_json(runs))
    if args.out:
        from app.eval.tables import bar_plot

        for metric in ("MAE", "RMSE", "RT"):
            groups = [f"{r['group']}:{r['value']}" for r in rows]
            p = bar_plot(
                groups,
                {metric: [r[metric] for r in rows]},
                Path(args.out) / f"pose_{metric.lower()}.png",
                title=metric,
            )
            print(f"-> {p}")
    return 0


def run_scores(args: argparse.Namespace) -> int:
    from app.labels.scores import load_scores, plot_summary, summarize, summary_csv, table_text
    from app.labels.store import LabelStore

    summary = summarize(load_scores(LabelStore(args.folder)))
    print(table_text(summary))
    _write(args.out, "scores_summary.csv", summary_csv(summary))
    if args.out:
        p = Path(args.out) / "scores_fig5.png"
        plot_summary(summary, p, title="Subjective testing success rates")
        print(f"-> {p}")
    return 0
