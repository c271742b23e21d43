"""``handover-studio import-video VIDEO|FOLDER --out OUT.mcap [--calib CALIB.json] [--resize W] [--fps F]``."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.commands._args import float_in, int_in, positive_int

# the importer's defaults, spelled here so --help does not import OpenCV (a test checks they agree)
DEFAULT_FPS = 30.0
NOMINAL_HFOV_DEG = 60.0
MAX_FRAME_PIXELS = 40_000_000


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "import-video",
        help="turn a video or an image folder (OTB, GOT-10k) into an MCAP recording",
        description="Write an MCAP with ROS 2 CompressedImage + CameraInfo (and the camera pose on /tf when the "
        "calibration has extrinsics) from a video file or a folder of numbered images. An OTB folder "
        "(img/ + groundtruth_rect.txt, 1-based) or a GOT-10k folder (groundtruth.txt, absence.label, "
        "cover.label) brings its boxes: they are written to NAME.gt/ beside the recording and to its gt_box "
        f"topic. Without --calib the camera is a nominal pinhole ({NOMINAL_HFOV_DEG:g} degree horizontal field "
        "of view, centred principal point), stated in a warning and in the recording's metadata.",
    )
    p.add_argument(
        "video",
        help="a video file OpenCV can read (.mp4, .avi, ...) or a folder of numbered .jpg/.png images",
    )
    p.add_argument(
        "--calib",
        default=None,
        help="calibration JSON (K_rgb/K, image_width/height, extrinsics); default: a nominal pinhole",
    )
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.add_argument(
        "--resize",
        type=positive_int,
        default=None,
        metavar="W",
        help="resize frames to width W (K and boxes scaled)",
    )
    p.add_argument(
        "--quality", type=int_in(1, 100), default=95, help="JPEG quality of re-encoded frames (default 95)"
    )
    p.add_argument(
        "--fps",
        type=float_in(0.0, 10_000.0, lo_open=True),
        default=None,
        help=f"frame rate: image folders have none (default {DEFAULT_FPS:g}); overrides a video's",
    )
    p.add_argument(
        "--hfov",
        type=float_in(1.0, 170.0),
        default=NOMINAL_HFOV_DEG,
        metavar="DEG",
        help=f"horizontal field of view of the nominal pinhole used without --calib (default {NOMINAL_HFOV_DEG:g})",
    )
    p.add_argument(
        "--gt",
        default=None,
        metavar="FILE",
        help="ground-truth boxes of an image folder, instead of its own: a file named groundtruth.txt is read "
        "as GOT-10k (0-based), any other as OTB (1-based)",
    )
    p.add_argument(
        "--max-image-pixels",
        type=positive_int,
        default=MAX_FRAME_PIXELS,
        metavar="N",
        help=f"refuse frames (read or written) over N pixels (default {MAX_FRAME_PIXELS})",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.recording.import_video import import_sequence

    r = import_sequence(
        args.video,
        args.out,
        calib=args.calib,
        resize_width=args.resize,
        quality=args.quality,
        fps=args.fps,
        hfov_deg=args.hfov,
        groundtruth=args.gt,
        max_pixels=args.max_image_pixels,
    )
    for w in r.warnings:
        print(f"handover-studio import-video: warning: {w}", file=sys.stderr)
    gt = f", ground truth in {r.gt_dir}/" if r.gt_dir is not None else ""
    k = "nominal" if r.nominal_calibration else "calibrated"
    print(
        f"wrote {r.out}: {r.frames} frames {r.camera.width}x{r.camera.height} at {r.fps:g} fps, "
        f"{k} K (fx {r.camera.fx:.1f}){gt}"
    )
    return 0
