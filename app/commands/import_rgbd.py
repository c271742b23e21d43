"""``handover-studio import-rgbd FOLDER --out OUT.mcap [--color rgb] [--depth depth] [--K cam_K.txt] [--fps F]``."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.commands._args import float_in, positive_int
from app.commands.import_video import DEFAULT_FPS, MAX_FRAME_PIXELS


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "import-rgbd",
        help="turn colour and depth image folders plus K into an MCAP recording",
        description="Write an MCAP with colour (CompressedImage JPEG), depth (16UC1 millimetres) and the "
        "CameraInfo of both from FOLDER/rgb/NAME.jpg, FOLDER/depth/NAME.png (16-bit, aligned to colour, "
        "0 = no measurement) and FOLDER/cam_K.txt (3x3 K). Colour and depth are paired by file name. "
        "Image folders carry no timestamps: frames are --fps apart (30 by default), stated in the metadata.",
    )
    p.add_argument("folder", help="the RGB-D folder (rgb/, depth/, cam_K.txt)")
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.add_argument("--color", default=None, metavar="DIR", help="colour folder (default: rgb/, color/, ...)")
    p.add_argument("--depth", default=None, metavar="DIR", help="depth folder (default: depth/)")
    p.add_argument(
        "--K",
        dest="k_file",
        default=None,
        metavar="FILE",
        help="K as 9 numbers (default: cam_K.txt), or a calibration JSON (K, width, height)",
    )
    p.add_argument(
        "--fps",
        type=float_in(0.0, 10_000.0, lo_open=True),
        default=None,
        help=f"frame rate to assume (default {DEFAULT_FPS:g})",
    )
    p.add_argument(
        "--depth-scale",
        type=float_in(0.0, 10.0, lo_open=True),
        default=0.001,
        metavar="M",
        help="metres per depth PNG unit (default 0.001: millimetres)",
    )
    p.add_argument(
        "--compressed-depth",
        action="store_true",
        help="store depth as ROS compressedDepth PNG (smaller file, slower to decode) instead of raw 16UC1",
    )
    p.add_argument(
        "--resize", type=positive_int, default=None, metavar="W", help="resize frames to width W (K scaled)"
    )
    p.add_argument(
        "--max-image-pixels",
        type=positive_int,
        default=MAX_FRAME_PIXELS,
        metavar="N",
        help=f"refuse images over N pixels (default {MAX_FRAME_PIXELS})",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.recording.import_rgbd import import_rgbd

    r = import_rgbd(
        args.folder,
        args.out,
        color=args.color,
        depth=args.depth,
        k_file=args.k_file,
        fps=args.fps,
        depth_scale=args.depth_scale,
        compressed_depth=args.compressed_depth,
        resize_width=args.resize,
        max_pixels=args.max_image_pixels,
    )
    for w in r.warnings:
        print(f"handover-studio import-rgbd: warning: {w}", file=sys.stderr)
    print(
        f"wrote {r.out}: {r.frames} colour + depth frames {r.camera.width}x{r.camera.height} at {r.fps:g} fps, "
        f"K fx {r.camera.fx:.1f} fy {r.camera.fy:.1f}, {100 * r.valid_depth_fraction:.1f}% of depth pixels valid"
    )
    return 0
