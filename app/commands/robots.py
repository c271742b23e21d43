"""``handover-studio robots [PROFILE]``: list robot profiles, or show one (joints, limits, camera, meshes)."""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "robots",
        help="list robot profiles, or show one: arms, joint limits, camera pose, mesh sizes",
        description="Without PROFILE, list the built-in robot profiles. With a profile name or a profile .toml "
        "path, show its URDF, arms (joints with limits, end effector), predicted joints, camera pose in the "
        "world, and with --meshes the visual vertex count of the full and the browser (decimated) meshes.",
    )
    p.add_argument("profile", nargs="?", help="a built-in profile name or a path to a profile .toml")
    p.add_argument(
        "--meshes",
        action="store_true",
        help="load the meshes and count vertices (builds the decimated copies on first use)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def describe(name: str, *, meshes: bool = False) -> dict[str, Any]:
    """A JSON-ready description of a profile."""
    import numpy as np

    from robots.profiles import get_profile, joint_limits
    from robots.urdf import T_world_camera, load_urdf, visual_vertex_count

    p = get_profile(name)
    lim = joint_limits(p)
    out: dict[str, Any] = {
        "name": p.name,
        "description": p.description,
        "urdf": str(p.urdf_path),
        "arms": {
            arm: {
                "end_effector": p.end_effectors[arm],
                "joints": {j: [round(lim[j][0], 4), round(lim[j][1], 4)] for j in joints},
            }
            for arm, joints in p.arms.items()
        },
        "predicted_joints": list(p.predicted_joints),
        "camera_link": p.camera_link,
        "T_world_camera_home": np.round(T_world_camera(p), 4).tolist(),
        "T_world_base": np.round(p.T_world_base, 4).tolist(),
    }
    if meshes:
        out["visual_vertices_full"] = visual_vertex_count(load_urdf(p))
        out["visual_vertices_browser"] = visual_vertex_count(load_urdf(p, browser_meshes=True))
    return out


def run(args: argparse.Namespace) -> int:
    from robots.profiles import PROFILES

    if not args.profile:
        if args.json:
            print(json.dumps(PROFILES.describe(), indent=2))
        else:
            for name, text in PROFILES.describe().items():
                print(f"{name:22s} {text}")
        return 0
    d = describe(args.profile, meshes=args.meshes)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    print(f"{d['name']}: {d['description']}\n  urdf: {d['urdf']}")
    for arm, a in d["arms"].items():
        print(f"  arm {arm!r} -> {a['end_effector']}")
        for j, (lo, hi) in a["joints"].items():
            print(f"    {j:28s} [{lo:+.3f}, {hi:+.3f}]")
    print(f"  predicted joints: {len(d['predicted_joints'])}")
    cam = d["T_world_camera_home"]
    print(
        f"  camera {d['camera_link']}: at {[c[3] for c in cam[:3]]} m, looking along {[c[2] for c in cam[:3]]}"
    )
    if args.meshes:
        print(f"  visual vertices: {d['visual_vertices_full']} full, {d['visual_vertices_browser']} browser")
    return 0
