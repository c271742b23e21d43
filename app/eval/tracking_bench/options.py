"""What one ``bench-tracking`` run is asked to do, and the checks that refuse a bad request before
anything runs (a wrong ``--set`` or ``--siamese-period`` fails now, not after an hour of runs)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.eval.tracking_bench.methods import DEFAULT_SIAMESE_PERIOD
from pipelines.common.errors import HandoverStudioError

SCENARIOS = ("simple", "fast", "occlusion", "adversarial")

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
"""TrackerConfig fields the bench sets itself on generated recordings, with the option that sets them
(``--set`` refuses them there)."""

REAL_SETS_ITSELF = {
    "siamese_mode": "nothing: the real benchmark runs the Siamese in lockstep, so a run is deterministic",
    "box_in_image": "--raw-boxes",
    "siamese_phase": "--phases",
}
"""TrackerConfig fields the real benchmark sets itself (every other field keeps its default unless set)."""


@dataclass(frozen=True)
class BenchOptions:
    """One bench run. ``load`` given: nothing runs, the saved runs are reported."""

    scenarios: tuple[str, ...] = SCENARIOS
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    seconds: float = 4.0
    object_name: str | None = None
    cache: Path = Path("recordings/bench_tracking")
    extras: tuple[tuple[str, str | None], ...] = ()  # (recording, its ground truth or None)
    matcher: str = "nanotrack-thor"
    depth_segment: str = "parts"
    periods: tuple[int, ...] = (DEFAULT_SIAMESE_PERIOD,)
    raw_boxes: bool = False
    methods: tuple[str, ...] = ()  # substrings of the method names; () = all
    overrides: dict[str, Any] = field(default_factory=dict)  # ours' --set fields on generated recordings
    real_overrides: dict[str, Any] = field(default_factory=dict)  # ours' --set fields on the real clips
    phases: tuple[int, ...] = (0,)  # ours' Siamese schedule phases on the real clips (each clip: their mean)
    max_frames: int | None = None
    models_dir: Path | None = None
    synthetic: bool = False
    real: Path | None = None  # the shared data root of the real sequences; None: none
    clips: tuple[str, ...] = ()  # real clips or sets by name; () = every labelled one
    workers: int = 1  # recordings (real clips) run at once, by the batch engine
    engine: str = "local"
    address: str | None = None
    json_out: Path | None = None
    load: tuple[Path, ...] = ()
    baseline: tuple[Path, ...] = ()

    @property
    def runs_generated(self) -> bool:
        """Whether generated (or ``--extra``) recordings are asked for."""
        return bool(self.scenarios and self.seeds) or bool(self.extras)


def frame_counts(text: str, option: str, lowest: int, example: str) -> list[int]:
    """``option``'s comma-separated whole numbers of frames, each at least ``lowest`` (duplicates dropped,
    order kept); anything else is one error line naming the option and an ``example``."""
    try:
        values = [int(t) for t in str(text).split(",") if t.strip()]
    except ValueError:
        values = []
    if not values or any(v < lowest for v in values):
        raise HandoverStudioError(
            f"{option} {text!r}: give whole numbers of frames >= {lowest}, comma-separated (e.g. {example})"
        )
    return list(dict.fromkeys(values))


def parse_periods(text: str) -> list[int]:
    """``--siamese-period``: ``3`` or ``1,3,15`` -> [3] / [1, 3, 15]."""
    return frame_counts(text, "--siamese-period", 1, "3 or 1,3,15")


def parse_phases(text: str) -> tuple[int, ...]:
    """``--phases``: ``0`` or ``0,1,2`` -> (0,) / (0, 1, 2)."""
    return tuple(frame_counts(text, "--phases", 0, "0,1,2"))


def parse_seeds(text: str) -> list[int]:
    """``--seeds``: ``0,1,2`` -> [0, 1, 2]."""
    try:
        return [int(s) for s in str(text).split(",") if s.strip()]
    except ValueError:
        raise HandoverStudioError(
            f"--seeds {text!r}: give whole numbers, comma-separated (e.g. 0,1,2)"
        ) from None


def names(text: str) -> tuple[str, ...]:
    """``a,b,,c`` -> ("a", "b", "c")."""
    return tuple(t.strip() for t in str(text).split(",") if t.strip())
