"""Every parameter the pipelines panel offers builds its control's spec (the panel failed as a whole on
one field with an infinite default, a bound that is off)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.server import limits as L
from app.server.workers import PIPELINES, PipelineSpec


@dataclass(frozen=True)
class BoundsConfig:
    max_ratio: float = float("inf")
    gain: float = 0.5


def test_an_infinite_default_is_left_out_of_the_panel() -> None:
    spec = PipelineSpec("x", "x", runner=f"{__name__}:BoundsConfig", config=f"{__name__}:BoundsConfig")
    assert [p.name for p in spec.params()] == ["gain"]


def test_every_real_pipeline_parameter_builds_its_control() -> None:
    for name, spec in PIPELINES.items():
        if spec.availability() is not None:
            continue
        for p in spec.params():
            assert not (isinstance(p.default, float) and not math.isfinite(p.default)), (name, p.name)
            L.pipeline_param(p.kind, p.name, p.default, p.choices)  # raises on a value it cannot show
