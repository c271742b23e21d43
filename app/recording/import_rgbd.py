"""A folder of colour images, a folder of depth PNGs aligned to them, and K -> an MCAP with colour
(``CompressedImage`` JPEG), depth (``Image`` 16UC1 millimetres, or ROS ``compressedDepth``) and the same
``CameraInfo`` for both, so the dashboard replays colour + depth and ``track`` uses the depth.

Layout (the FoundationPose / BundleSDF test-data one): ``FOLDER/rgb/NAME.jpg|png``, ``FOLDER/depth/NAME.png``
(16-bit, ``--depth-scale`` metres per unit, 0.001 = millimetres by default; 0 = no measurement) and
``FOLDER/cam_K.txt`` (the 3x3 K, 9 numbers). Colour and depth are paired by file name; every colour frame
needs its depth, of the same size (aligned to colour). ``--color``, ``--depth``, ``--K`` or a calibration JSON
(``--calib``, see :mod:`app.recording.calibration`) name other places.

Such folders have no timestamps: frame ``i`` is logged at ``i / fps`` (30 by default), and the recording's
metadata says the rate was assumed. Outputs are written under temporary names and renamed once complete.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from app.atomic import Outputs
from app.constants import TOPIC_COLOR, TOPIC_COLOR_INFO, TOPIC_DEPTH, TOPIC_DEPTH_INFO
from app.recording.calibration import (
    CAMERA_FRAME,
    META_CALIBRATION,
    Calibration,
    calibration_metadata,
    read_k,
)
from app.recording.errors import RecordingError
from app.recording.import_output import (
    META_SOURCE,
    check_fps,
    check_max_pixels,
    check_output,
    encode_jpeg,
    output_camera,
)
from app.recording.import_sources import DEFAULT_FPS, MAX_FRAME_PIXELS, numbered_images, read_image_file
from app.recording.writer import RecordingWriter
from pipelines.common.types import CameraModel

COLOR_DIRS = ("rgb", "color", "colour", "image", "images")
DEPTH_DIRS = ("depth", "depth_aligned", "aligned_depth")
K_FILES = ("cam_K.txt", "K.txt", "intrinsics.txt")


@dataclass(frozen=True)
class RgbdFolder:
    color_dir: Path
    depth_dir: Path
    pairs: tuple[tuple[Path, Path], ...]  # (colour, depth) in frame order
    k_source: Path  # a K text file or a calibration JSON


@dataclass
class RgbdResult:
    out: Path
    frames: int
    camera: CameraModel
    fps: float
    valid_depth_fraction: float
    warnings: list[str] = field(default_factory=list)


def _pick(folder: Path, given: str | Path | None, names: tuple[str, ...], what: str) -> Path:
    if given is not None:
        p = Path(given)
        p = p if p.is_absolute() or p.exists() else folder / p
        if not p.exists():
            raise RecordingError(p, f"no such {what}")
        return p
    for name in names:
        if (folder / name).exists():
            return folder / name
    raise RecordingError(
        folder, f"no {what} here (looked for {', '.join(names)}); name it with --{what.split()[0]}"
    )


def find_rgbd_folder(
    folder: str | Path,
    *,
    color: str | Path | None = None,
    depth: str | Path | None = None,
    k_file: str | Path | None = None,
) -> RgbdFolder:
    """The colour/depth pairs and the K file of an RGB-D folder (see the module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(folder, "no such RGB-D folder")
    color_dir = _pick(folder, color, COLOR_DIRS, "color folder")
    depth_dir = _pick(folder, depth, DEPTH_DIRS, "depth folder")
    k_source = _pick(folder, k_file, K_FILES, "K file")
    for d, what in ((color_dir, "colour"), (depth_dir, "depth")):
        if not d.is_dir():
            raise RecordingError(d, f"the {what} images must be a folder")
    colors = numbered_images(color_dir)
    if not colors:
        raise RecordingError(color_dir, "no .jpg/.png colour images in this folder")
    depths = {p.stem: p for p in numbered_images(depth_dir) if p.suffix.lower() == ".png"}
    if not depths:
        raise RecordingError(depth_dir, "no 16-bit .png depth images in this folder")
    missing = [c for c in colors if c.stem not in depths]
    if missing:
        raise RecordingError(
            depth_dir,
            f"no depth for {len(missing)} of {len(colors)} colour frames (first: {missing[0].name}, "
            f"expected {missing[0].stem}.png)",
        )
    return RgbdFolder(color_dir, depth_dir, tuple((c, depths[c.stem]) for c in colors), k_source)


def import_rgbd(
    folder: str | Path,
    out: str | Path,
    *,
    color: str | Path | None = None,
    depth: str | Path | None = None,
    k_file: str | Path | None = None,
    fps: float | None = None,
    depth_scale: float = 0.001,
    compressed_depth: bool = False,
    resize_width: int | None = None,
    start_ns: int = 0,
    max_pixels: int = MAX_FRAME_PIXELS,
) -> RgbdResult:
    """Write ``out`` from an RGB-D folder; returns what was written (see the module docstring).

    Colour JPEGs are stored as they are unless resized (colour with area averaging, depth with nearest
    neighbours, K scaled). Depth is converted to millimetres (exactly, for 16-bit millimetre PNGs).
    """
    folder, out = Path(folder), Path(out)
    check_output(out)
    rate = check_fps(fps)
    if not (isinstance(depth_scale, int | float) and math.isfinite(depth_scale) and 0 < depth_scale <= 10):
        raise RecordingError(
            None, f"--depth-scale must be metres per depth unit in (0, 10], got {depth_scale}"
        )
    check_max_pixels(max_pixels)
    rgbd = find_rgbd_folder(folder, color=color, depth=depth, k_file=k_file)
    fps_assumed = rate is None
    rate = DEFAULT_FPS if rate is None else rate
    warnings: list[str] = []
    n, valid, total, clipped = 0, 0, 0, 0
    camera: CameraModel | None = None
    cal: Calibration | None = None
    size: tuple[int, int] | None = None
    with Outputs() as outs:
        with RecordingWriter(outs.path(out)) as w:
            for cpath, dpath in rgbd.pairs:
                bgr, data = read_image_file(cpath, max_pixels=max_pixels)
                dimg, _ = read_image_file(dpath, flags=cv2.IMREAD_UNCHANGED, max_pixels=max_pixels)
                h, w_px = bgr.shape[:2]
                if size is None:
                    size = (w_px, h)
                    cal = read_k(rgbd.k_source, w_px, h)
                    camera = output_camera(cal.camera, w_px, h, resize_width, max_pixels)
                elif (w_px, h) != size:
                    raise RecordingError(
                        cpath, f"is {w_px}x{h} but the first colour frame is {size[0]}x{size[1]}"
                    )
                if dimg.ndim != 2 or dimg.dtype != np.uint16:
                    kind = f"{dimg.shape[2]}-channel " if dimg.ndim == 3 else ""
                    raise RecordingError(
                        dpath, f"depth is a {kind}{dimg.dtype} image; expected single-channel 16-bit"
                    )
                if dimg.shape != (h, w_px):
                    raise RecordingError(
                        dpath,
                        f"depth is {dimg.shape[1]}x{dimg.shape[0]} but its colour frame is {w_px}x{h}; "
                        "depth must be aligned to colour",
                    )
                assert camera is not None
                if (camera.width, camera.height) != size:
                    bgr = cv2.resize(bgr, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
                    dimg = cv2.resize(dimg, (camera.width, camera.height), interpolation=cv2.INTER_NEAREST)
                    data = b""
                if data[:2] != b"\xff\xd8":
                    data = encode_jpeg(bgr, 95, cpath)
                t_ns = start_ns + round(n * 1e9 / rate)
                w.write_compressed_image(TOPIC_COLOR, t_ns, data, frame_id=CAMERA_FRAME, format="jpeg")
                w.write_camera_info(TOPIC_COLOR_INFO, t_ns, camera)
                depth_m = dimg.astype(np.float64) * depth_scale
                w.write_depth_mm(
                    TOPIC_DEPTH, t_ns, depth_m, frame_id=CAMERA_FRAME, compressed=compressed_depth
                )
                w.write_camera_info(TOPIC_DEPTH_INFO, t_ns, camera)
                valid += int(np.count_nonzero(dimg))
                clipped += int(np.count_nonzero(depth_m > 65.535)) if depth_scale > 0.001 else 0
                total += dimg.size
                n += 1
            assert camera is not None and cal is not None
            if clipped:
                warnings.append(
                    f"{rgbd.depth_dir}: {clipped} depth pixels beyond 65.535 m are stored as 65.535 m (16-bit mm)"
                )
            if fps_assumed:
                warnings.append(
                    f"{folder}: no timestamps in an image folder: frames are {rate:g} fps apart (--fps)"
                )
            w.add_metadata(
                META_SOURCE,
                {
                    "kind": "rgbd",
                    "source": folder.name,
                    "color": rgbd.color_dir.name,
                    "depth": rgbd.depth_dir.name,
                    "depth_scale_m": f"{depth_scale:g}",
                    "frames": str(n),
                    "fps": f"{rate:g}",
                    "fps_assumed": "true" if fps_assumed else "false",
                    "calibration": cal.source,
                },
            )
            w.add_metadata(META_CALIBRATION, calibration_metadata(cal, camera, 0.0))
        outs.commit(last=out)
    return RgbdResult(out, n, camera, rate, valid / max(total, 1), warnings)
