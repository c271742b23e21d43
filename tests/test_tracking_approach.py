"""The approach state machine (pipelines/fast_tracking/approach_state.py)."""

from __future__ import annotations

import math

import pytest

from pipelines.fast_tracking.approach_state import (
    ApproachStateMachine,
    approach_state,
    state_agreement,
    states_of,
)


def test_states_from_distance() -> None:
    assert approach_state(None) == "wait"
    assert approach_state(2.0) == "walk"
    assert approach_state(0.5) == "move_ee"
    assert approach_state(0.04) == "grasp"


def test_hysteresis_and_patience() -> None:
    sm = ApproachStateMachine(reach_m=0.9, grasp_m=0.06, margin_m=0.03, lost_frames=3)
    assert [sm.step(d) for d in (1.5, 0.8, 0.05)] == ["walk", "move_ee", "grasp"]
    assert sm.step(0.08) == "grasp"  # within the margin: stays
    assert sm.step(0.2) == "move_ee"
    assert sm.step(0.92) == "move_ee" and sm.step(1.0) == "walk"
    assert [sm.step(None) for _ in range(3)] == ["walk", "walk", "wait"]


def test_reference_states_and_agreement() -> None:
    # the reference goes through the same machine: its hysteresis and patience included
    ref = states_of([1.5, 0.8, 0.92, None, None, 0.5], ApproachStateMachine(lost_frames=2))
    assert ref == ["walk", "move_ee", "move_ee", "move_ee", "wait", "move_ee"]
    assert state_agreement(["walk", "walk", "move_ee", "wait", "wait", "move_ee"], ref) == 4 / 6
    assert math.isnan(state_agreement([], []))
    with pytest.raises(ValueError, match="2 states against 1"):
        state_agreement(["walk", "walk"], ["walk"])
