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
    "info",
    "convert",
    "import_video",
    "bench_recording",
    "serve",
    "bench_dashboard",
    "labels",
    "scores",
    "eval",
    "bench_labels",
    "pose",
    "train_pose",
    "bench_pose",
    "generate",
    "contact_sheet",
    "bench_generate",
    "robots",
    "bench_geometry",
    "track",
    "bench_tracking",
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
