"""Argument types that refuse a bad number at parse time, as one argparse error line (exit 2).

``type=positive_int`` and friends: argparse reports ``argument --every: must be a positive integer, got
'0'``. Integers are also bounded (:data:`MAX_INT`) so that a frame number or a track id reaches SQLite,
numpy and the range() of a loop as a sane value.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any

MAX_INT = 2**31 - 1


def _int(text: str, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None


def int_in(lo: int, hi: int = MAX_INT, what: str = "") -> Callable[[str], int]:
    """An integer in ``lo..hi``."""
    desc = what or f"an integer in {lo}..{hi}"

    def parse(text: str) -> int:
        v = _int(text, desc)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be {desc}, got {text!r}")
        return v

    parse.__name__ = "integer"  # argparse names the type in "invalid <name> value"
    return parse


positive_int = int_in(1, MAX_INT, "a positive integer")
nonnegative_int = int_in(0, MAX_INT, "an integer >= 0")
track_id = int_in(0, MAX_INT, f"a track id in 0..{MAX_INT}")
frame_number = int_in(0, MAX_INT, "a frame number >= 0")


def float_in(
    lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False, what: str = ""
) -> Callable[[str], float]:
    """A finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``); NaN and infinity are refused."""
    if not what:
        left = "(" if lo_open else "["
        what = f"a finite number in {left}{lo:g}, {hi:g}]" if math.isfinite(lo) or math.isfinite(hi) else ""
        what = what or "a finite number"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


finite_float = float_in()
positive_float = float_in(0.0, lo_open=True, what="a positive finite number")
nonnegative_float = float_in(0.0, what="a finite number >= 0")


def add_engine_args(
    p: argparse.ArgumentParser, what: str = "recordings", default_workers: int | None = None, why: str = ""
) -> None:
    """``--workers`` / ``--engine`` / ``--address``: the batch engine a command's own loop runs on."""
    default = "the cores" if default_workers is None else str(default_workers)
    p.add_argument(
        "--workers",
        type=positive_int,
        default=default_workers,
        help=f"{what} processed at once (default: {default}{why})",
    )
    p.add_argument("--engine", default="local", choices=("local", "ray"), help="local processes or Ray tasks")
    p.add_argument("--address", default=None, help="--engine ray: an existing cluster (default: a local Ray)")


def engine_from_args(args: argparse.Namespace) -> Any:
    from app.batch.engines import make_engine

    return make_engine(args.engine, args.workers, args.address)
