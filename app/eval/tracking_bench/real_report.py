"""The real benchmark's table and targets.

Per clip: mean / min IoU (the worst scored frame) of ours, CSRT, KCF, NanoTrack and ours' default start,
the best peer, and two verdicts:

- *vs peers*: ours' mean IoU >= the best peer's mean, and ours' min IoU >= the best peer's min - 0.05
  (each statistic against the peer best at it);
- *default start*: ours started the default way has a mean IoU no more than 0.05 below ours started
  from the given box (one-sided: a better default start passes).

Over all clips: *vs peers* on every clip; ours' mean IoU over the clips >= the best peer's + 0.03 (the
peer with the highest mean over the clips); *default start* on every clip. After the verdicts, ours'
lead on that peer paired by clip, with its 95 % bootstrap interval over the clips (:func:`lead_on_best`):
how far 18 clips can resolve the +0.03.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.eval.tracking_bench.real_run import REAL_DEFAULT_START, REAL_OURS, REAL_PEERS

MIN_MARGIN = 0.05  # ours' min IoU may be this far below the best peer's, on every clip
MEAN_MARGIN = 0.03  # ours' mean over the clips must be this far above the best peer's
DEFAULT_START_MARGIN = 0.05  # the default start's mean IoU may be this far below the given box's

Scores = dict[str, tuple[float, float]]
"""method -> (mean IoU, min IoU) on one clip."""


@dataclass(frozen=True)
class ClipVerdict:
    best_mean: tuple[str, float]  # the peer with the highest mean IoU, and its mean
    best_min: tuple[str, float]  # the peer with the highest min IoU, and its min
    vs_peers: bool
    default_start: bool


def _best(scores: Scores, k: int) -> tuple[str, float]:
    vals = [(m, scores[m][k]) for m in REAL_PEERS if m in scores and math.isfinite(scores[m][k])]
    return max(vals, key=lambda t: t[1]) if vals else ("-", float("nan"))


def clip_verdict(scores: Scores) -> ClipVerdict:
    """The two per-clip targets on one clip's scores (a NaN or missing figure fails its target)."""
    ours_mean, ours_min = scores.get(REAL_OURS, (float("nan"), float("nan")))
    best_mean, best_min = _best(scores, 0), _best(scores, 1)
    vs_peers = ours_mean >= best_mean[1] and ours_min >= best_min[1] - MIN_MARGIN
    default = scores.get(REAL_DEFAULT_START, (float("nan"), float("nan")))[0]
    return ClipVerdict(best_mean, best_min, bool(vs_peers), bool(default >= ours_mean - DEFAULT_START_MARGIN))


def mean_scores(clips: list[Scores]) -> Scores:
    """Each method's mean over the clips of its mean IoU and of its min IoU."""
    methods = [
        m for m in (REAL_OURS, *REAL_PEERS, REAL_DEFAULT_START) if clips and all(m in c for c in clips)
    ]
    return {
        m: (float(np.mean([c[m][0] for c in clips])), float(np.mean([c[m][1] for c in clips])))
        for m in methods
    }


def overall_verdicts(clips: dict[str, Scores]) -> list[tuple[str, bool]]:
    """The three targets over all clips: ``(what was measured against what, met)`` each."""
    verdicts = {name: clip_verdict(s) for name, s in clips.items()}
    lost = [n for n, v in verdicts.items() if not v.vs_peers]
    late = [n for n, v in verdicts.items() if not v.default_start]
    n = len(clips)
    mean = mean_scores(list(clips.values()))
    best = _best(mean, 0)
    ours = mean.get(REAL_OURS, (float("nan"), float("nan")))[0]
    default = mean.get(REAL_DEFAULT_START, (float("nan"), float("nan")))[0]
    return [
        (
            f"on every clip, ours' mean IoU >= the best peer's and ours' min >= the best peer's - {MIN_MARGIN:g}: "
            + (f"{n - len(lost)} of {n} clips" + (f" (not on {', '.join(lost)})" if lost else "")),
            n > 0 and not lost,
        ),
        (
            f"over all {n} clips, ours' mean IoU {ours:.3f} >= the best peer's ({best[0]} {best[1]:.3f}) + "
            f"{MEAN_MARGIN:g}",
            n > 0 and ours >= best[1] + MEAN_MARGIN,
        ),
        (
            f"on every clip, the default start within {DEFAULT_START_MARGIN:g} of the given box's mean IoU "
            f"(over all: {default:.3f} against {ours:.3f}): "
            + (f"{n - len(late)} of {n} clips" + (f" (not on {', '.join(late)})" if late else "")),
            n > 0 and not late,
        ),
    ]


def lead_on_best(clips: dict[str, Scores]) -> tuple[str, Any]:
    """The peer with the highest mean over the clips, and ours' mean IoU less its, paired by clip
    (``pipelines.metrics.paired_difference``: the mean, its 95 % bootstrap interval, clips won)."""
    from pipelines.metrics import paired_difference

    best = _best(mean_scores(list(clips.values())), 0)[0]
    names = [n for n, s in clips.items() if REAL_OURS in s and best in s]
    return best, paired_difference(
        [clips[n][best][0] for n in names], [clips[n][REAL_OURS][0] for n in names]
    )


def scores_of(clip: dict[str, Any]) -> Scores:
    """A saved clip's ``method -> (mean IoU, min IoU)``."""
    return {m: (float(v["iou_mean"]), float(v["iou_min"])) for m, v in clip["methods"].items()}


def _cell(v: tuple[float, float] | None) -> str:
    return "-" if v is None else f"{v[0]:.3f}/{v[1]:.3f}"


def _mark(ok: bool) -> str:
    return "pass" if ok else "FAIL"


def print_real(clips: list[dict[str, Any]]) -> None:
    """The per-clip table, the mean over the clips and the three targets' verdicts."""
    scored = {c["clip"]: scores_of(c) for c in clips}
    absent = sum(int(c.get("absent", 0)) for c in clips)
    configs = {
        ", ".join(f"{k}={v}" for k, v in sorted((c.get("config") or {}).items())) or "defaults" for c in clips
    }
    print(
        "\nReal sequences: mean/min IoU (min: the worst scored frame), every method from the same first labelled "
        "box, ours' default start from frame 0"
    )
    print(
        f"  scored from the frame after the first labelled box; frames the labels mark absent are skipped "
        f"({absent} in all); ours: TrackerConfig "
        f"{'defaults' if configs == {'defaults'} else 'defaults with ' + '; '.join(sorted(configs))}, Siamese in lockstep"
    )
    phase_sets = {tuple(c.get("phases", [0])) for c in clips}
    if phase_sets != {(0,)}:
        ranges = {
            c["clip"]: max(v) - min(v)
            for c in clips
            if (v := c["methods"].get("ours", {}).get("phase_iou_means"))
        }
        widest = max(ranges, key=ranges.__getitem__) if ranges else None
        print(
            f"  ours (both starts) at Siamese phases {' / '.join(','.join(map(str, p)) for p in sorted(phase_sets))}: "
            "each clip's figure is the mean over them"
            + (
                f"; the widest range of a clip's mean IoU over them {ranges[widest]:.3f} ({widest})"
                if widest
                else ""
            )
        )
    if any((c.get("config") or {}).get("siamese_quality", "default") == "default" for c in clips):
        print(
            "  ours' Siamese weighing (siamese_quality=default) was fitted on these clips' labels: with each "
            "clip held out it is `python -m app.eval.siamese_quality loco`"
        )
    if len({c.get("boxes", "in_image") for c in clips}) > 1:
        print("  (these clips' boxes are scored in two ways, in_image and raw: the table mixes them)")
    width = max([len("mean over 00 clips")] + [len(c["clip"]) for c in clips])
    cols = (REAL_OURS, *REAL_PEERS, REAL_DEFAULT_START)
    head = (
        f"  {'clip':<{width}} {'frames':>6} {'absent':>6}  {'ours':>11}  {'CSRT':>11}  {'KCF':>11}  "
        f"{'NanoTrack':>11}  {'default st.':>11}  {'best peer mean':>20}  {'best peer min':>20}  "
        f"{'vs peers':>8}  {'default start':>13}"
    )
    print(head)
    for c in clips:
        s = scored[c["clip"]]
        v = clip_verdict(s)
        cells = "  ".join(f"{_cell(s.get(m)):>11}" for m in cols)
        print(
            f"  {c['clip']:<{width}} {c['scored']:>6} {c.get('absent', 0):>6}  {cells}  "
            f"{f'{v.best_mean[1]:.3f} {v.best_mean[0]}':>20}  {f'{v.best_min[1]:.3f} {v.best_min[0]}':>20}  "
            f"{_mark(v.vs_peers):>8}  {_mark(v.default_start):>13}"
        )
    if clips:
        mean = mean_scores(list(scored.values()))
        best = _best(mean, 0)
        best_min = _best(mean, 1)
        cells = "  ".join(f"{_cell(mean.get(m)):>11}" for m in cols)
        label = f"mean over {len(clips)} clips"
        frames = sum(int(c["scored"]) for c in clips)
        print(
            f"  {label:<{width}} {frames:>6} {absent:>6}  {cells}  {f'{best[1]:.3f} {best[0]}':>20}  "
            f"{f'{best_min[1]:.3f} {best_min[0]}':>20}"
        )
    print("\nTargets (real sequences):")
    missing = [
        m for m in (REAL_OURS, *REAL_PEERS, REAL_DEFAULT_START) if not all(m in s for s in scored.values())
    ]
    if missing:
        print(
            f"  not judged: the targets need every method, and {', '.join(missing)} did not run (--methods)"
        )
        return
    for line, ok in overall_verdicts(scored):
        print(f"  {line}: {'met' if ok else 'MISSED'}")
    peer, lead = lead_on_best(scored)
    if lead.n > 1:
        print(
            f"  ours - {peer}, paired by clip: {lead.mean:+.3f} (95 % bootstrap interval over the {lead.n} "
            f"clips {lead.lo:+.3f} to {lead.hi:+.3f}; ours higher on {lead.wins} of {lead.n})"
        )
