"""The ``handover-studio`` command. Each subcommand lives in ``app/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``. Heavy imports stay
inside each command's ``func`` so ``--help`` is instant."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from pipelines.common.errors import HandoverStudioError

# Order is the order shown in --help. Module names use underscores; commands use dashes.
COMMANDS: tuple[str, ...] = (
    # recordings
    "info",
    "convert",
    "import_video",
    "generate",
    "contact_sheet",
    # the dashboard and the pipelines
    "serve",
    "track",
    "pose",
    "train_pose",
    # labels, scores, evaluation
    "labels",
    "scores",
    "eval",
    "robots",
    # benchmarks (each prints a peer measured in the same run)
    "bench_recording",
    "bench_generate",
    "bench_geometry",
    "bench_tracking",
    "bench_pose",
    "bench_dashboard",
    "bench_labels",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="handover-studio",
        description="Replay handover recordings, run perception pipelines, label and score.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"app.commands.{name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        return int(args.func(args) or 0)
    except HandoverStudioError as e:
        print(f"handover-studio {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
