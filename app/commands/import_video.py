"""``handover-studio import-video VIDEO --calib CALIB.json --out OUT.mcap [--resize W]``."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "import-video",
        help="turn a video plus calibration JSON into an MCAP recording",
        description="Write an MCAP with ROS 2 CompressedImage + CameraInfo (and the camera pose on /tf when the "
        "calibration has extrinsics) from a video file and its calibration JSON.",
    )
    p.add_argument("video", help="a video file OpenCV can read (.mp4, .avi, ...)")
    p.add_argument(
        "--calib", required=True, help="calibration JSON (K_rgb/K, image_width/height, extrinsics)"
    )
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.add_argument(
        "--resize", type=int, default=None, metavar="W", help="resize frames to width W (K scaled)"
    )
    p.add_argument("--quality", type=int, default=95, help="JPEG quality of the stored frames (default 95)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.recording.import_video import import_video

    n = import_video(args.video, args.calib, args.out, resize_width=args.resize, quality=args.quality)
    print(f"wrote {args.out}: {n} frames")
    return 0
