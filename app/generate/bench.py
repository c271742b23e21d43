"""Generator throughput on one core: frames per second at 640x480, and the full grid's projected time."""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from pathlib import Path
from typing import Any


def pin_one_core() -> int | None:
    """Pin this process to one CPU and single-threaded libraries; returns the CPU (None if not possible)."""
    import cv2

    cv2.setNumThreads(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    # every thread that exists already (library pools), and through inheritance every later one
    tids = [int(t) for t in os.listdir("/proc/self/task")] if os.path.isdir("/proc/self/task") else [0]
    for tid in tids:
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setaffinity(tid, {cpu})
    return cpu


def _time_grid(frames: int, depth: bool, tmp: Path) -> dict[str, float]:
    from app.generate.output import SequenceOutput
    from app.generate.scenes.grid import GridConfig, GridScene

    t0 = time.perf_counter()
    cfg = GridConfig(depth=depth)
    scene = GridScene(0, 0, cfg)
    setup = time.perf_counter() - t0
    scene.render(scene.variations[0], 0)  # warm caches
    t0, c0 = time.perf_counter(), time.process_time()
    n = 0
    with SequenceOutput(
        tmp / f"grid_{int(depth)}.mcap", scene.camera, gt_joint_names=tuple(scene.profile.predicted_joints)
    ) as seq:
        for v in scene.variations:
            for f in range(cfg.frames_per_variation):
                if n >= frames:
                    break
                fr = scene.render(v, f)
                seq.frame(
                    fr.t_ns,
                    jpeg=scene.sensor.jpeg(fr.rgb),
                    depth_m=fr.depth_m if depth else None,
                    gt_box=fr.gt_box,
                    gt_object=fr.gt_object,
                    transforms=fr.transforms,
                    keypoints=fr.keypoints,
                    gt_joints=fr.joints,
                )
                n += 1
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    return {"setup_s": setup, "frames": n, "fps": n / dt, "cpu_fps": n / dc}


def _time_approach(frames: int, tmp: Path) -> dict[str, float]:
    from app.generate.scenes.approach import ApproachConfig, ApproachScene, write_approach

    t0 = time.perf_counter()
    scene = ApproachScene("simple", 0, ApproachConfig(seconds=frames / 30.0))
    setup = time.perf_counter() - t0
    scene.render(0)
    t0, c0 = time.perf_counter(), time.process_time()
    write_approach(scene, tmp / "approach.mcap")  # the same code path as `generate approach`
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    return {"setup_s": setup, "frames": scene.n, "fps": scene.n / dt, "cpu_fps": scene.n / dc}


def bench_generate(frames: int = 120, *, pin: bool = True) -> dict[str, Any]:
    """Render, add noise, encode and write ``frames`` frames of each kind; returns the figures."""
    cpu = pin_one_core() if pin else None
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        grid_rgb = _time_grid(frames, False, tmp)
        grid_d = _time_grid(frames, True, tmp)
        appr = _time_approach(frames, tmp)
    per_participant = 80 * 8
    return {
        "cpu": cpu,
        "load_average_1min": os.getloadavg()[0],
        "grid_fps": grid_rgb["fps"],
        "grid_cpu_fps": grid_rgb["cpu_fps"],
        "grid_with_depth_cpu_fps": grid_d["cpu_fps"],
        "approach_with_depth_cpu_fps": appr["cpu_fps"],
        "grid_with_depth_fps": grid_d["fps"],
        "approach_with_depth_fps": appr["fps"],
        "grid_setup_s": grid_rgb["setup_s"],
        "approach_setup_s": appr["setup_s"],
        "grid_15_projected_min": 15 * (grid_rgb["setup_s"] + per_participant / grid_rgb["fps"]) / 60.0,
        "grid_15_with_depth_projected_min": 15 * (grid_d["setup_s"] + per_participant / grid_d["fps"]) / 60.0,
        "grid_15_projected_cpu_min": 15
        * (grid_rgb["setup_s"] + per_participant / grid_rgb["cpu_fps"])
        / 60.0,
    }
