"""The tables' figures: a method's aggregate over a scenario's runs (the paper's IoU, min IoU, P, nCLE)
and paired differences between two methods over the recordings both ran, with their verdicts."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from pipelines.metrics import MIN_RUNS_TO_RESOLVE

if TYPE_CHECKING:
    from pipelines.metrics import PairedDifference

STEPS = (  # (scenario-independent) ablation steps of Table 2, each expected to raise IoU
    ("THOR-f (siamese only)", "THOR-fo (+flow)"),
    ("THOR-fo (+flow)", "THOR-fod (ours, full)"),
    ("simple KF", "compensated (no adaptation)"),
    ("compensated (no adaptation)", "THOR-fod (ours, full)"),
)


def aggregate(runs: list[dict[str, Any]], scenario: str, method: str) -> dict[str, float] | None:
    """The method's row over the scenario's runs (IoU, min IoU and P in %), None when it has none.

    min IoU is the lowest of the runs' mean IoU (the paper's "minimum value of the IoU among all the
    experiments in the specific scenario")."""
    from pipelines.metrics import scenario_min_iou

    rs = [r for r in runs if r["scenario"] == scenario and r["method"] == method]
    if not rs:
        return None

    def mean(k: str) -> float:
        v = [r["metrics"][k] for r in rs if not math.isnan(r["metrics"][k])]
        return float(np.mean(v)) if v else float("nan")

    return {
        "IoU": 100 * mean("iou_mean"),
        "min IoU": 100 * scenario_min_iou([r["metrics"]["iou_mean"] for r in rs]),
        "P": 100 * mean("precision"),
        "nCLE": mean("ncle"),
        "runs": float(len(rs)),
    }


def worst_run(runs: list[dict[str, Any]], scenario: str, method: str) -> str:
    """The recording whose mean IoU is the method's min IoU in the scenario."""
    rs = [r for r in runs if r["scenario"] == scenario and r["method"] == method]
    rs = [r for r in rs if not math.isnan(r["metrics"]["iou_mean"])]
    return min(rs, key=lambda r: r["metrics"]["iou_mean"])["recording"] if rs else "-"


def step_difference(runs: list[dict[str, Any]], scenario: str, a: str, b: str) -> PairedDifference:
    """``pipelines.metrics.PairedDifference`` of ``b - a`` in IoU points over the recordings both ran."""
    from pipelines.metrics import paired_difference

    def per_run(m: str) -> dict[str, float]:
        return {
            r["recording"]: 100 * r["metrics"]["iou_mean"]
            for r in runs
            if r["scenario"] == scenario and r["method"] == m
        }

    ra, rb = per_run(a), per_run(b)
    common = [k for k in ra if k in rb]
    return paired_difference([ra[k] for k in common], [rb[k] for k in common])


def short(m: str) -> str:
    """A method's short name: ``THOR-fo``, ``simple``, ``compensated``, ``CSRT``."""
    return m.split(" (")[0] if m.startswith("THOR") else m.split(" (")[0].replace(" KF", "")


def format_difference(d: PairedDifference) -> str:
    tied = f", {d.ties} tied" if d.ties else ""
    return f"{d.mean:+.1f} [{d.lo:+.1f}, {d.hi:+.1f}] points, won {d.wins}/{d.n} runs{tied}"


def verdict(d: PairedDifference) -> str:
    """Whether the runs resolve a paired difference: its interval excludes 0 over enough runs."""
    if d.resolved:
        return "resolved"
    return "within run-to-run noise" if d.n >= MIN_RUNS_TO_RESOLVE else f"{d.n} run(s): too few to resolve"
