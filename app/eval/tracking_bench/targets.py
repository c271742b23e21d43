"""The generated scenarios' targets: ours' latency against CSRT's, ours' mean and min IoU against the
peers', and each ablation step of Table 2 raising IoU."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.eval.tracking_bench.methods import PEERS
from app.eval.tracking_bench.stats import (
    STEPS,
    aggregate,
    format_difference,
    short,
    step_difference,
    verdict,
    worst_run,
)


def check_targets(runs: list[dict[str, Any]], scenarios: list[str], lat: dict[str, list[float]]) -> list[str]:
    """One line a target: what was measured against what, and ``met`` or ``MISSED``."""
    out = []
    ours = "THOR-fod (ours, full)"
    if ours in lat and lat[ours]:
        med = float(np.median(lat[ours]))
        out.append(
            f"fused latency median {med:.2f} ms: target <= 10 ms at 640x480: {'met' if med <= 10 else 'MISSED'}"
        )
        if lat.get("CSRT"):
            csrt_ms = float(np.median(lat["CSRT"]))
            out.append(
                f"CSRT update median {csrt_ms:.2f} ms; ours / CSRT = {med / csrt_ms:.2f}: target <= 0.33: "
                f"{'met' if med / csrt_ms <= 1 / 3 else 'MISSED'}"
            )
    for sc in scenarios:
        a = aggregate(runs, sc, ours)
        if a is None:
            continue
        c = aggregate(runs, sc, "CSRT")
        if c is not None:
            out.append(
                f"{sc}: mean IoU ours {a['IoU']:.1f} vs CSRT {c['IoU']:.1f}: {'met' if a['IoU'] >= c['IoU'] else 'MISSED'}"
            )
        peers = {m: aggregate(runs, sc, m) for m in PEERS}
        best = max(
            ((m, v["min IoU"]) for m, v in peers.items() if v is not None), key=lambda t: t[1], default=None
        )
        if best is not None:
            ok = a["min IoU"] > best[1]
            out.append(
                f"{sc}: min IoU ours {a['min IoU']:.1f} ({worst_run(runs, sc, ours)}) vs best peer {best[0]} "
                f"{best[1]:.1f} ({worst_run(runs, sc, best[0])}): {'met' if ok else 'MISSED'}"
            )
        chain = [aggregate(runs, sc, m) for m in ("THOR-f (siamese only)", "THOR-fo (+flow)", ours)]
        if all(v is not None for v in chain):
            ious = [v["IoU"] for v in chain if v is not None]
            ok = ious[0] <= ious[1] <= ious[2]
            kf = [aggregate(runs, sc, m) for m in ("simple KF", "compensated (no adaptation)", ours)]
            kious = [v["IoU"] for v in kf if v is not None]
            ok_kf = len(kious) == 3 and kious[0] <= kious[1] <= kious[2]
            why = [
                f"{short(sa)} -> {short(sb)} {format_difference(d)}"
                + ("" if d.resolved else f", {verdict(d)}")
                for sa, sb in STEPS
                if (d := step_difference(runs, sc, sa, sb)).n and d.mean < 0
            ]
            out.append(
                f"{sc}: ablation IoU siamese {ious[0]:.1f} <= +flow {ious[1]:.1f} <= +depth {ious[2]:.1f}: "
                f"{'met' if ok else 'MISSED'}; simple {kious[0] if kious else float('nan'):.1f} <= compensated "
                f"{kious[1] if len(kious) > 1 else float('nan'):.1f} <= adaptive: {'met' if ok_kf else 'MISSED'}"
                + (f" ({'; '.join(why)})" if why else "")
            )
    return out
