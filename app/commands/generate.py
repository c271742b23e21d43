"""``handover-studio generate grid|approach``: render synthetic handover recordings with exact ground truth."""

from __future__ import annotations

import argparse
from typing import Any

from app.commands._args import float_in, int_in, nonnegative_int

# app.generate.objects' APPROACH_OBJECTS + PLAIN_OBJECTS, written out: importing it loads numba (0.3 s
# on every command's start); tests/test_generate_render.py keeps the two equal
OBJECT_CHOICES = ["bottle", "block", "joystick", "toy", "cup"]
WALK_AIM_CHOICES = ["fixed", "object"]  # app.generate.scenes.approach.WALK_AIMS, likewise


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "generate",
        help="render synthetic handover recordings (occlusion grid, legged approaches) with exact ground truth",
        description="Render synthetic handover recordings: 'grid' is the occlusion paper's participants x 4 poses "
        "x 5 objects x 2 heights x 2 depths (fisheye head camera, 14 TALOS arm joints as ground truth); "
        "'approach' is one of the tracking paper's legged-robot approaches (RGB-D 30 Hz, box/cover/3D pose).",
    )
    fam = p.add_subparsers(dest="family", metavar="FAMILY", required=True)

    g = fam.add_parser("grid", help="the occlusion paper's grid, one recording per participant")
    g.add_argument(
        "--participants",
        type=int_in(1, 1000),
        default=15,
        help="number of participants (default 15: 10 train + 5 test)",
    )
    g.add_argument(
        "--first-participant",
        type=int_in(0, 1000),
        default=0,
        help="index of the first participant (default 0)",
    )
    g.add_argument(
        "--seed", type=nonnegative_int, default=0, help="chooses the people, rooms and noise (default 0)"
    )
    g.add_argument("--frames", type=int_in(1, 1000), default=8, help="frames per variation (default 8)")
    g.add_argument("--out", required=True, help="output folder (participant_NN.mcap + .gt/ each)")
    g.add_argument(
        "--depth",
        action="store_true",
        help="add a depth stream (the paper's fisheye has none; ~5x bigger files)",
    )
    g.set_defaults(func=run_grid)

    a = fam.add_parser("approach", help="one legged-robot approach recording")
    a.add_argument("--scenario", default="simple", choices=["simple", "fast", "occlusion", "adversarial"])
    a.add_argument(
        "--seed",
        type=nonnegative_int,
        default=0,
        help="chooses person, object, distances and noise (default 0)",
    )
    a.add_argument(
        "--seconds",
        type=float_in(0.0, 600.0, lo_open=True),
        default=8.0,
        help="length in seconds (default 8)",
    )
    a.add_argument("--fps", type=float_in(1.0, 240.0), default=30.0, help="frame rate (default 30)")
    a.add_argument(
        "--object",
        default=None,
        choices=OBJECT_CHOICES,
        help="default: drawn by the seed from the first four; 'cup' (plain, untextured) only by name",
    )
    a.add_argument("--width", type=int_in(16, 4096), default=640)
    a.add_argument("--height", type=int_in(16, 4096), default=480)
    a.add_argument(
        "--walk-aim",
        default="fixed",
        choices=WALK_AIM_CHOICES,
        help="the camera on the walk: 'fixed' at one orientation in the base frame, as on the paper's robot "
        "(default), or 'object', aimed at the true object on every frame (generator version 2)",
    )
    a.add_argument(
        "--perception-lag",
        type=float_in(0.0, 5.0),
        default=0.1,
        metavar="S",
        help="the reach follows the object as seen S seconds before (default 0.1; 0 with --walk-aim object "
        "is generator version 2)",
    )
    a.add_argument("--out", required=True, help="output NAME.mcap (NAME.gt/ is written beside it)")
    a.set_defaults(func=run_approach)


def run_grid(args: argparse.Namespace) -> int:
    from app.generate.scenes.grid import GridConfig, generate_grid

    cfg = GridConfig(
        frames_per_variation=args.frames, depth=args.depth, first_participant=args.first_participant
    )
    paths = generate_grid(args.out, participants=args.participants, seed=args.seed, config=cfg)
    print(f"wrote {len(paths)} recordings to {args.out}")
    return 0


def run_approach(args: argparse.Namespace) -> int:
    from app.generate.scenes.approach import ApproachConfig, generate_approach

    cfg = ApproachConfig(
        fps=args.fps,
        width=args.width,
        height=args.height,
        walk_aim=args.walk_aim,
        perception_lag_s=args.perception_lag,
    )
    path = generate_approach(
        args.out,
        scenario=args.scenario,
        seed=args.seed,
        seconds=args.seconds,
        object_name=args.object,
        config=cfg,
    )
    print(f"wrote {path}")
    return 0
