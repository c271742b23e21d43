"""The bench's printed report on generated (and ``--extra``) recordings: the paper's Tables 1 and 2 as
published beside the same tables measured here, the per-frame latency, the ablation steps as paired
differences, the delay sweep, the change against a baseline, the figures by object and the approach state."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.eval.tracking_bench.methods import OURS, PEERS
from app.eval.tracking_bench.paper import PAPER_LATENCY_S, PAPER_TABLE1, PAPER_TABLE2
from app.eval.tracking_bench.runs import config_of, period_of, scorings
from app.eval.tracking_bench.stats import STEPS, aggregate, format_difference, short, step_difference, verdict


def _row(label: str, vals: tuple[float, ...] | None, width: int = 30) -> str:
    if vals is None:
        return f"  {label:<{width}} {'-':>7} {'-':>7} {'-':>7} {'-':>6}"
    iou_, mn, p, ncle = vals[:4]
    return f"  {label:<{width}} {iou_:7.2f} {mn:7.2f} {p:7.2f} {ncle:6.2f}"


def print_tables(runs: list[dict[str, Any]], scenarios: list[str], methods: list[str]) -> None:
    head = f"  {'method':<30} {'IoU':>7} {'minIoU':>7} {'P':>7} {'nCLE':>6}"
    t1 = [m for m in methods if m == "THOR-fod (ours, full)" or m in PEERS]
    t2 = [m for m in methods if m in OURS]
    for title, paper, ours in (
        ("Table 1: comparison (paper: Yolov7-f, THOR, STARK; here: OpenCV trackers)", PAPER_TABLE1, t1),
        ("Table 2: ablation of measurement sources (M) and the Kalman filter (KF)", PAPER_TABLE2, t2),
    ):
        print(f"\n{title}")
        for sc in scenarios:
            print(f"{sc}: paper (as published){' ' * 14}| measured here")
            left = [_row(k, v, 22) for k, v in paper.get(sc, {}).items()]
            right = []
            for m in ours:
                a = aggregate(runs, sc, m)
                right.append(_row(m, None if a is None else (a["IoU"], a["min IoU"], a["P"], a["nCLE"])))
            print(f"  {'':<22} {'IoU':>7} {'minIoU':>7} {'P':>7} {'nCLE':>6} |{head[1:]}")
            for i in range(max(len(left), len(right))):
                lt = left[i] if i < len(left) else " " * 54
                rt = right[i][1:] if i < len(right) else ""
                print(f"{lt} |{rt}")


def print_latency(lat: dict[str, list[float]], methods: list[str]) -> None:
    """Each method's median per-frame latency over the 640x480 frames, beside the paper's."""
    print(
        "\nPer-frame latency at 640x480, median over all frames (ms; ours = fused, without the async Siamese worker):"
    )
    for m in methods:
        if lat[m]:
            print(f"  {m:<30} {np.median(lat[m]):7.2f}")
    if not any(lat.values()):
        print("  (no 640x480 recording in this run)")
    print(
        f"  paper (Jetson Xavier): ours {PAPER_LATENCY_S['ours'] * 1e3:.1f} ms, THOR {PAPER_LATENCY_S['THOR'] * 1e3:.1f} ms"
    )


def print_steps(runs: list[dict[str, Any]], scenarios: list[str], methods: list[str]) -> None:
    """Each ablation step as a paired difference with its bootstrap interval: whether the runs resolve it."""
    print(
        "\nAblation steps, paired over recordings (b - a in mean IoU points, 95 % bootstrap CI, runs b won):"
    )
    for sc in scenarios:
        for a, b in STEPS:
            if a in methods and b in methods:
                d = step_difference(runs, sc, a, b)
                print(f"  {sc:<12} {short(a):>10} -> {short(b):<12} {format_difference(d)}  ({verdict(d)})")


def print_delay_sweep(
    runs: list[dict[str, Any]], scenarios: list[str], methods: list[str], periods: list[int]
) -> None:
    """Ours' rows at each Siamese period: mean IoU over the recordings run at every period, and delay
    compensation's step (simple KF -> compensated) paired per scenario at each period."""
    ours = [
        m for m in methods if m in OURS and any(period_of(r) is not None and r["method"] == m for r in runs)
    ]
    keys = {(r["recording"], r["method"], period_of(r)) for r in runs}
    recs = sorted(
        {r["recording"] for r in runs if all((r["recording"], m, p) in keys for m in ours for p in periods)}
    )
    print(
        "\nSiamese delay sweep (ours' rows; the Siamese takes every Nth frame and delivers it N frames late): "
        f"mean IoU (%) over the {len(recs)} recordings run at every period"
    )
    if not recs:
        print("  (no recording was run at every period with every one of these methods)")
        return
    comp = ("simple KF", "compensated (no adaptation)")
    with_step = all(m in ours for m in comp)
    print(f"  {'period':>6}  " + "  ".join(f"{short(m):>12}" for m in ours)
          + ("   simple -> compensated, by scenario" if with_step else ""))  # fmt: skip
    for p in periods:
        at = [r for r in runs if period_of(r) == p and r["recording"] in recs]
        means = [np.mean([100 * r["metrics"]["iou_mean"] for r in at if r["method"] == m]) for m in ours]
        line = f"  {p:>6}  " + "  ".join(f"{v:12.1f}" for v in means)
        if with_step:
            steps = []
            for sc in scenarios:
                d = step_difference(at, sc, *comp)
                steps.append(f"{sc} {d.mean:+.1f} [{d.lo:+.1f}, {d.hi:+.1f}]{'*' if d.resolved else ''}")
            line += "   " + ", ".join(steps)
        print(line)
    if with_step:
        print("  (* resolved: the 95 % bootstrap interval excludes 0)")


def print_against_baseline(
    runs: list[dict[str, Any]], baseline: list[dict[str, Any]], methods: list[str]
) -> None:
    """Each method's change against ``baseline`` (saved runs of the same recordings, before a change):
    this run's mean IoU minus the baseline's, paired over the recordings both ran, over all of them, by
    scenario and by object, with the bootstrap interval and whether the runs resolve it."""
    from pipelines.metrics import paired_difference

    print(
        "\nAgainst the baseline (this run - the baseline, mean IoU points, paired over the recordings both ran, "
        "95 % bootstrap CI, runs won):"
    )
    cfgs = {config_of(r) for r in runs} - {"-"}, {config_of(r) for r in baseline} - {"-"}
    if cfgs[0] != cfgs[1]:
        print(
            f"  (ours ran with {'; '.join(sorted(cfgs[0]))}; the baseline with {'; '.join(sorted(cfgs[1]))})"
        )
    scored = scorings(runs), scorings(baseline)
    if scored[0] != scored[1]:
        print(
            f"  (the boxes are scored differently: this run {'/'.join(sorted(scored[0]))}, the baseline "
            f"{'/'.join(sorted(scored[1]))}; --raw-boxes scores as the runs saved before dc8e7f3)"
        )
    any_pair = False
    for m in methods:
        a = {r["recording"]: r for r in baseline if r["method"] == m}
        b = {r["recording"]: r for r in runs if r["method"] == m}
        common = [k for k in b if k in a]
        if not common:
            continue
        any_pair = True
        if all(a[k]["metrics"]["iou_mean"] == b[k]["metrics"]["iou_mean"] for k in common):
            print(f"  {m:<30} {'all':<12} unchanged on all {len(common)} runs")
            continue
        groups: list[tuple[str, list[str]]] = [("all", common)]
        groups += [
            (sc, [k for k in common if b[k]["scenario"] == sc])
            for sc in dict.fromkeys(b[k]["scenario"] for k in common)
        ]
        objects = sorted({b[k]["object"] for k in common if b[k].get("object")})
        groups += [(o, [k for k in common if b[k].get("object") == o]) for o in objects]
        for name, keys in groups:
            d = paired_difference(
                [100 * a[k]["metrics"]["iou_mean"] for k in keys],
                [100 * b[k]["metrics"]["iou_mean"] for k in keys],
            )
            print(f"  {m:<30} {name:<12} {format_difference(d)}  ({verdict(d)})")
    if not any_pair:
        print(
            f"  (no recording and method in both: this run has e.g. {runs[0]['recording'] if runs else '-'}, "
            f"the baseline {baseline[0]['recording'] if baseline else '-'})"
        )


def print_by_object(runs: list[dict[str, Any]], methods: list[str]) -> None:
    """Mean IoU (%) of each method per object, over every scenario, and the objects of ours' worst runs.

    Runs saved before the object was recorded (no ``object`` key) are left out."""
    objects = sorted({r["object"] for r in runs if r.get("object")})
    if not objects:
        return
    print("\nMean IoU (%) by object, all scenarios (runs):")
    print(f"  {'method':<30}" + "".join(f" {o:>16}" for o in objects))
    for m in methods:
        cells = []
        for o in objects:
            v = [r["metrics"]["iou_mean"] for r in runs if r["method"] == m and r.get("object") == o]
            v = [x for x in v if not math.isnan(x)]
            cells.append(f" {f'{100 * float(np.mean(v)):.1f} ({len(v)})':>16}" if v else f" {'-':>16}")
        if any(c.strip() != "-" for c in cells):
            print(f"  {m:<30}" + "".join(cells))
    ours = "THOR-fod (ours, full)"
    worst = []
    for sc in dict.fromkeys(r["scenario"] for r in runs):
        rs = [r for r in runs if r["scenario"] == sc and r["method"] == ours and r.get("object")]
        rs = [r for r in rs if not math.isnan(r["metrics"]["iou_mean"])]
        if rs:
            w = min(rs, key=lambda r: r["metrics"]["iou_mean"])
            worst.append(f"{sc} {w['object']} ({100 * w['metrics']['iou_mean']:.1f})")
    if worst:
        print(f"  ours' worst run per scenario: {', '.join(worst)}")


def print_approach(runs: list[dict[str, Any]], methods: list[str]) -> None:
    """The approach state (section 4) of each of ours against the true object's, over all its frames."""
    rows = [(m, [r for r in runs if r["method"] == m and "approach_agreement" in r]) for m in methods]
    rows = [(m, rs) for m, rs in rows if rs]
    if not rows:
        return
    print("\nApproach state (walk / move_ee / grasp / wait) against the state of the true object position:")
    for m, rs in rows:
        n = sum(r["approach_frames"] for r in rs)
        agree = sum(r["approach_agreement"] * r["approach_frames"] for r in rs) / n
        wait = sum(r["approach_wait_frames"] for r in rs)
        true_wait = sum(r["approach_true_wait_frames"] for r in rs)
        print(
            f"  {m:<30} {100 * agree:5.1f} % of {int(n)} frames; 'wait' on {int(wait)} (the truth's: {int(true_wait)})"
        )
