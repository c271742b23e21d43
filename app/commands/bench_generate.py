"""``handover-studio bench-generate``: generator frames/s at 640x480 on one core, and the full grid's time."""

from __future__ import annotations

import argparse
import json
from typing import Any

from app.commands._args import int_in


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-generate",
        help="measure generator frames/s at 640x480 (one core) and project the 15-participant grid",
        description="Render, add sensor noise, JPEG-encode and write N frames of the grid (fisheye, with and "
        "without depth) and of an approach (RGB-D, moving camera) on one pinned core; print frames/s and the "
        "projected time of the full 15-participant grid (target: >= 20 frames/s, < 10 minutes).",
    )
    p.add_argument(
        "--frames", type=int_in(1, 10_000), default=120, help="frames per measurement (default 120)"
    )
    p.add_argument("--no-pin", action="store_true", help="do not pin the process to one CPU")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.generate.bench import bench_generate

    r = bench_generate(args.frames, pin=not args.no_pin)
    if args.json:
        print(json.dumps(r))
        return 0
    pin = f"pinned to cpu {r['cpu']}" if r["cpu"] is not None else "not pinned"
    print(f"{pin}; load average {r['load_average_1min']:.1f} (wall-clock figures suffer on a shared machine)")
    print("640x480, render + noise + JPEG + write     wall frames/s   frames per CPU-second")
    rows = (
        ("grid (fisheye RGB, the default)", "grid_fps", "grid_cpu_fps"),
        ("grid with depth", "grid_with_depth_fps", "grid_with_depth_cpu_fps"),
        ("approach (RGB-D, moving camera)", "approach_with_depth_fps", "approach_with_depth_cpu_fps"),
    )
    for label, wall, cpu in rows:
        print(f"{label:<42} {r[wall]:8.1f}        {r[cpu]:8.1f}")
    print(
        f"setup: {r['grid_setup_s']:.1f} s per grid participant (IK, background), {r['approach_setup_s']:.1f} s per approach"
    )
    print(
        f"15-participant grid, projected: {r['grid_15_projected_min']:.1f} min wall, "
        f"{r['grid_15_projected_cpu_min']:.1f} min of CPU (with depth {r['grid_15_with_depth_projected_min']:.1f} min wall); "
        "target < 10 min"
    )
    return 0
