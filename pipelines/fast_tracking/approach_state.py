"""The robot's approach state machine (fast-perception paper, section 4), for display.

Four states from the end-effector-to-object distance: ``walk`` (base walks to the object),
``move_ee`` (the object is within reach: the arm moves), ``grasp`` (close enough to close the
gripper) and ``wait`` (no object: stand still, waiting for a detection). Thresholds have a
hysteresis so noise on the distance does not make the state flicker.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WALK, MOVE_EE, GRASP, WAIT = "walk", "move_ee", "grasp", "wait"
STATES: tuple[str, ...] = (WALK, MOVE_EE, GRASP, WAIT)


def approach_state(distance_m: float | None, *, reach_m: float = 0.9, grasp_m: float = 0.06) -> str:
    """The state of one distance (None = no object), without memory."""
    if distance_m is None or not np.isfinite(distance_m):
        return WAIT
    if distance_m <= grasp_m:
        return GRASP
    if distance_m <= reach_m:
        return MOVE_EE
    return WALK


@dataclass
class ApproachStateMachine:
    """``step(distance)`` with hysteresis ``margin_m`` and ``lost_frames`` of patience before ``wait``."""

    reach_m: float = 0.9
    grasp_m: float = 0.06
    margin_m: float = 0.03
    lost_frames: int = 5
    state: str = WAIT
    _lost: int = 0

    def step(self, distance_m: float | None) -> str:
        if distance_m is None or not np.isfinite(distance_m):
            self._lost += 1
            if self._lost >= self.lost_frames:
                self.state = WAIT
            return self.state
        self._lost = 0
        raw = approach_state(distance_m, reach_m=self.reach_m, grasp_m=self.grasp_m)
        order = {WALK: 0, MOVE_EE: 1, GRASP: 2}
        # from wait, or getting closer: switch at the threshold
        if self.state == WAIT or raw == self.state or order[raw] > order[self.state]:
            self.state = raw
        else:  # moving away: only past the threshold plus the margin
            back = approach_state(distance_m - self.margin_m, reach_m=self.reach_m, grasp_m=self.grasp_m)
            if order[back] < order[self.state]:
                self.state = back
        return self.state


def states_of(distances_m: list[float | None], machine: ApproachStateMachine | None = None) -> list[str]:
    """The states ``machine`` (a fresh default one when None) goes through on a sequence of distances:
    of the true object, the reference the tracker's states are scored on."""
    machine = ApproachStateMachine() if machine is None else machine
    return [machine.step(d) for d in distances_m]


def state_agreement(states: list[str], reference: list[str]) -> float:
    """The fraction of frames whose state is the reference's (nan for none)."""
    if len(states) != len(reference):
        raise ValueError(f"{len(states)} states against {len(reference)} reference states")
    if not states:
        return float("nan")
    return sum(a == b for a, b in zip(states, reference, strict=True)) / len(states)


def end_effector_distance(object_cam_m: np.ndarray, ee_cam_m: np.ndarray) -> float:
    """Euclidean distance (m) between the object centre and the end effector, both in the camera frame."""
    return float(np.linalg.norm(np.asarray(object_cam_m, float) - np.asarray(ee_cam_m, float)))
