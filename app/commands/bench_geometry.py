"""``handover-studio bench-geometry``: timings of the camera models and the arm kinematics.

Prints median times of: the de-fisheye remap per frame, depth -> points, pixel unprojection; FK; IK
single (cold from the home pose, and warm-started near the answer, as along a trajectory) and batched,
with success rates (FK error < 1 mm), for every arm of the built-in robot profiles.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from functools import partial
from typing import Any

from app.commands._args import int_in, nonnegative_int


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-geometry",
        help="time camera remaps / unprojection and robot FK / IK",
        description="Median timings of the de-fisheye remap, depth to points, unprojection, and of FK and IK "
        "(single cold, single warm, batched) for each arm of the built-in robot profiles.",
    )
    p.add_argument(
        "--targets", type=int_in(1, 1_000_000), default=200, help="IK targets per arm (random reachable q)"
    )
    p.add_argument(
        "--singles", type=int_in(1, 1_000_000), default=20, help="single IK calls per arm and mode"
    )
    p.add_argument("--skip-camera", action="store_true", help="only the kinematics")
    p.add_argument("--skip-kinematics", action="store_true", help="only the camera models")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    import numpy as np

    fn()  # warm caches
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1000)


def bench_camera() -> dict[str, float]:
    import numpy as np

    from pipelines.common.camera import depth_to_points, fisheye_camera, unproject
    from pipelines.common.undistort import Undistorter

    out: dict[str, float] = {}
    for w, h in ((640, 480), (1280, 720)):
        cam = fisheye_camera(w, h, 160.0)
        t0 = time.perf_counter()
        und = Undistorter(cam, balance=0.5)
        out[f"undistorter_build_ms_{w}x{h}"] = (time.perf_counter() - t0) * 1000
        img = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
        out[f"defisheye_ms_{w}x{h}"] = _median_ms(partial(und, img), 30)
        depth = np.full((h, w), 1.5, np.float32)
        out[f"depth_to_points_ms_{w}x{h}_fisheye"] = _median_ms(partial(depth_to_points, depth, cam), 10)
        uv = np.random.default_rng(1).uniform(0, [w, h], (1000, 2))
        out["unproject_1000px_ms"] = _median_ms(partial(unproject, cam, uv, 1.0), 20)
    return out


def bench_kinematics(targets: int, singles: int, seed: int) -> dict[str, dict[str, float]]:
    import numpy as np

    from robots.kinematics import ArmKinematics

    out: dict[str, dict[str, float]] = {}
    for profile, arm in (
        ("dual_arm_humanoid", "left"),
        ("dual_arm_humanoid", "right"),
        ("legged_manipulator", "arm"),
    ):
        k = ArmKinematics(profile, arm, seed=seed)
        rng = np.random.default_rng(seed)
        Q = k.random_q(targets, rng, margin=0.05)
        T = k.fk_batch(Q)
        P = T[:, :3, 3]
        r: dict[str, float] = {}
        r["fk_single_ms"] = _median_ms(partial(k.fk, Q[0]), 50)
        cold, warm, ok_cold, ok_warm = [], [], 0, 0
        for i in range(singles):
            t0 = time.perf_counter()
            _, e = k.ik(P[i])
            cold.append(time.perf_counter() - t0)
            ok_cold += e < 1e-3
            q0 = Q[i] + rng.normal(0.0, 0.05, k.dof)
            t0 = time.perf_counter()
            _, e = k.ik(P[i], q0)
            warm.append(time.perf_counter() - t0)
            ok_warm += e < 1e-3
        r["ik_single_cold_median_ms"] = float(np.median(cold) * 1000)
        r["ik_single_cold_success"] = ok_cold / singles
        r["ik_single_warm_median_ms"] = float(np.median(warm) * 1000)
        r["ik_single_warm_success"] = ok_warm / singles
        t0 = time.perf_counter()
        _, err = k.ik_batch(P)
        r["ik_batch_ms_per_target"] = (time.perf_counter() - t0) * 1000 / targets
        r["ik_batch_success"] = float(np.mean(err < 1e-3))
        t0 = time.perf_counter()
        _, err = k.ik_batch(P, Q + rng.normal(0.0, 0.05, Q.shape))
        r["ik_batch_warm_ms_per_target"] = (time.perf_counter() - t0) * 1000 / targets
        r["ik_batch_warm_success"] = float(np.mean(err < 1e-3))
        out[f"{profile}/{arm}"] = {key: round(v, 3) for key, v in r.items()}
    return out


def run(args: argparse.Namespace) -> int:
    res: dict[str, Any] = {}
    if not args.skip_camera:
        res["camera"] = {k: round(v, 3) for k, v in bench_camera().items()}
    if not args.skip_kinematics:
        res["kinematics"] = bench_kinematics(args.targets, args.singles, args.seed)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    for section, values in res.items():
        print(f"[{section}]")
        for key, v in values.items():
            if isinstance(v, dict):
                print(f"  {key}")
                for k2, v2 in v.items():
                    print(f"    {k2:30s} {v2}")
            else:
                print(f"  {key:36s} {v}")
    return 0
