"""``handover-studio scores export|add|summary``: subjective scores (Experiment 2 of the occlusion paper)."""

from __future__ import annotations

import argparse
from typing import Any

from app.commands._args import finite_float, frame_number
from app.commands._labels_db import add_to_all


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "scores",
        help="export, add or summarise subjective trial scores (Table II, Fig. 5)",
        description="Subjective scores of handover trials: height, depth, object, pose; each 1 right, "
        "0.25 off per minor deviation, 0 wrong.",
    )
    ssub = p.add_subparsers(dest="scores_command", metavar="ACTION", required=True)
    e = ssub.add_parser(
        "export", help="write the scores (CSV), and optionally the summary CSV and Fig. 5 PNG"
    )
    e.add_argument("folder", help="the recordings folder (its label database)")
    e.add_argument("--out", required=True, help="CSV of every trial score")
    e.add_argument("--summary", default=None, help="CSV of Table II and the Fig. 5 breakdowns")
    e.add_argument("--plot", default=None, help="PNG of Fig. 5")
    e.set_defaults(func=run_export)

    s = ssub.add_parser("summary", help="print Table II and the breakdowns by object, pose, height, depth")
    s.add_argument("folder")
    s.set_defaults(func=run_summary)

    a = ssub.add_parser("add", help="score a trial (for scripting; the dashboard has a panel)")
    a.add_argument("recording")
    a.add_argument("--rater", required=True)
    for attr in ("height", "depth", "object", "pose"):
        a.add_argument(f"--{attr}", type=finite_float, default=None, help="0, 0.25, 0.5, 0.75 or 1")
    a.add_argument("--note", default="")
    a.add_argument(
        "--span", default=None, metavar="START:END", help="a frame span of the recording (default: all)"
    )
    for g in ("pose-type", "object-name", "height-level", "depth-level"):
        a.add_argument(
            f"--{g}", default=None, help="trial attribute (default: from the recording's metadata)"
        )
    a.set_defaults(func=run_add)
    add_to_all(ssub)


def _store(folder: str) -> Any:
    from app.labels.store import LabelStore, environment_author

    return LabelStore(folder, author=environment_author())


def run_export(args: argparse.Namespace) -> int:
    from app import atomic
    from app.labels.scores import load_scores, plot_summary, scores_csv, summarize, summary_csv
    from app.labels.store import LabelError

    scores = load_scores(_store(args.folder))
    try:
        atomic.write_text(args.out, scores_csv(scores))
        print(f"{len(scores)} scores -> {args.out}")
        if args.summary:
            atomic.write_text(args.summary, summary_csv(summarize(scores)))
            print(f"summary -> {args.summary}")
    except OSError as e:
        raise LabelError(f"{e.filename}: cannot write: {e.strerror or e}") from None
    if args.plot:
        plot_summary(summarize(scores), args.plot, title="Subjective testing success rates")
        print(f"plot -> {args.plot}")
    return 0


def run_summary(args: argparse.Namespace) -> int:
    from app.labels.scores import load_scores, summarize, table_text

    print(table_text(summarize(load_scores(_store(args.folder)))))
    return 0


def run_add(args: argparse.Namespace) -> int:
    from app.labels.scores import WHOLE, TrialScore, save_score, trial_attributes_from_metadata
    from app.labels.store import LabelError, environment_author, open_store_for

    store, key = open_store_for(args.recording, author=environment_author())
    attrs: dict[str, str] = {}
    try:
        from app.recording.reader import Recording

        with Recording.open(args.recording) as rec:
            attrs = trial_attributes_from_metadata(rec.metadata)
    except Exception as e:  # noqa: BLE001 - attributes are a convenience; the score is what matters
        print(f"note: could not read the recording's metadata ({e}); attributes left empty")
    for flag, name in (
        ("pose_type", "pose"),
        ("object_name", "object"),
        ("height_level", "height"),
        ("depth_level", "depth"),
    ):
        if getattr(args, flag) is not None:
            attrs[name] = getattr(args, flag)
    start, end = 0, WHOLE
    if args.span:
        try:
            a, b = args.span.split(":")
            start, end = frame_number(a), frame_number(b)
        except (ValueError, argparse.ArgumentTypeError):
            raise LabelError(f"--span needs START:END frames, got {args.span!r}") from None
    s = save_score(
        store,
        TrialScore(
            key, args.rater, start, end, args.height, args.depth, args.object, args.pose, args.note, attrs
        ),
    )
    print(f"{s.trial} by {s.rater}: height {s.height} depth {s.depth} object {s.object} pose {s.pose}")
    return 0
