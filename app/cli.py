"""The ``handover-studio`` command. Each subcommand lives in ``app/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``. Heavy imports stay
inside each command's ``func`` so ``--help`` is instant."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import NoReturn

from pipelines.common.errors import HandoverStudioError

log = logging.getLogger("handover_studio.cli")

# Order is the order shown in --help. Module names use underscores; commands use dashes.
COMMANDS: tuple[str, ...] = (
    # recordings
    "info",
    "convert",
    "import_video",
    "import_rgbd",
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
    "batch",
    "robots",
    # benchmarks (each prints a peer measured in the same run)
    "bench_recording",
    "bench_generate",
    "bench_geometry",
    "bench_tracking",
    "bench_pose",
    "bench_dashboard",
    "bench_labels",
    "bench_batch",
)


def one_line(text: object) -> str:
    """``text`` as one printable line: line breaks become `` / `` and other control characters
    (a terminal escape in a file name, say) are shown escaped, so a message never spans lines or
    drives the terminal."""
    out = []
    for ch in " / ".join(part.strip() for part in str(text).strip().splitlines()):
        if ch == "\t":
            out.append(" ")
        elif ch.isprintable():
            out.append(ch)
        else:
            out.append(ascii(ch)[1:-1])
    return "".join(out)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (``PROG: error: ... (see PROG --help)``), exit 2.

    ``add_subparsers`` makes every subcommand's parser of the same class, so this holds for all of them.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{one_line(f'{self.prog}: error: {message} (see {self.prog} --help)')}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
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
    argv = list(sys.argv[1:] if argv is None else argv)
    head, tail = _split_batch_options(argv)
    args = parser.parse_args(head)
    if getattr(args, "command", None) == "batch":
        args.batch_options = tail
    elif tail is not None:
        args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    command = " ".join(
        str(v) for v in (args.command, *(getattr(args, a, None) for a in _ACTIONS)) if v is not None
    )
    try:
        return int(args.func(args) or 0)
    except HandoverStudioError as e:
        print(one_line(f"handover-studio {command}: error: {e}"), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except OSError as e:  # the machine refused a file operation (no space, no permission, not a folder)
        log.debug("OSError", exc_info=True)
        print(one_line(f"handover-studio {command}: error: {_os_error(e)}"), file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - the safety net: a bug still ends in one line and exit 2
        # Every bad input a command knows of raises a HandoverStudioError naming the file and the problem;
        # reaching here is a bug. -v logs the traceback.
        log.debug("internal error", exc_info=True)
        print(
            one_line(f"handover-studio {command}: internal error (a bug): {type(e).__name__}: {e}"),
            file=sys.stderr,
        )
        return 2


def _split_batch_options(argv: list[str]) -> tuple[list[str], list[str] | None]:
    """``batch ... -- OPTIONS``: the options after the first ``--`` go to each single run unparsed."""
    if "batch" in argv and "--" in argv and argv.index("batch") < argv.index("--"):
        i = argv.index("--")
        return argv[:i], argv[i + 1 :]
    return argv, None


def _os_error(e: OSError) -> str:
    """``FILE: what the system said`` (``FILE -> FILE2`` for a rename)."""
    what = e.strerror or str(e)
    if e.filename is None:
        return what
    name = f"{e.filename} -> {e.filename2}" if e.filename2 is not None else str(e.filename)
    return f"{name}: {what}"


# the sub-action attributes of commands that have them (labels export, eval tracking, ...)
_ACTIONS = ("labels_command", "scores_command", "eval_command", "family")


if __name__ == "__main__":
    sys.exit(main())
