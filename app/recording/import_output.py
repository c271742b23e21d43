"""What both importers (``import-video``, ``import-rgbd``) share in writing a recording: the option checks,
the written frame size and its camera, the JPEG frames and the source metadata record's name.

Outputs are written under temporary names through :class:`app.atomic.Outputs` and renamed once complete,
the recording last: a failed import leaves no output.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from app.recording.calibration import scaled_camera
from app.recording.errors import RecordingError
from app.recording.import_sources import MAX_FPS, pixels_text
from pipelines.common.types import CameraModel

META_SOURCE = "handover_studio.source"


def check_fps(fps: float | None, what: str = "--fps") -> float | None:
    if fps is None:
        return None
    if not (isinstance(fps, int | float) and math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise RecordingError(
            None, f"{what} must be a frame rate in (0, {MAX_FPS:g}] frames per second, got {fps}"
        )
    return float(fps)


def check_output(out: Path) -> None:
    if out.is_dir():
        raise RecordingError(out, "output is a folder; give the .mcap file to write")


def check_max_pixels(max_pixels: int) -> int:
    if isinstance(max_pixels, bool) or not isinstance(max_pixels, int) or max_pixels <= 0:
        raise RecordingError(
            None, f"--max-image-pixels must be a positive number of pixels, got {max_pixels}"
        )
    return max_pixels


def output_size(width: int, height: int, resize_width: int | None, max_pixels: int) -> tuple[int, int]:
    """The written frame size: ``resize_width`` keeps the aspect ratio; refused when empty or too large."""
    if resize_width is None:
        return width, height
    if isinstance(resize_width, bool) or not isinstance(resize_width, int) or resize_width <= 0:
        raise RecordingError(None, f"--resize must be a positive width in pixels, got {resize_width}")
    rh = round(height * resize_width / width)
    if rh < 1:
        raise RecordingError(
            None, f"--resize {resize_width} makes {width}x{height} frames less than 1 pixel high"
        )
    if resize_width * rh > max_pixels:
        raise RecordingError(
            None,
            f"--resize {resize_width} makes {resize_width}x{rh} frames = {pixels_text(resize_width * rh)}, "
            f"over the limit of {pixels_text(max_pixels)}",
        )
    return int(resize_width), int(rh)


def output_camera(
    calibrated: CameraModel, width: int, height: int, resize_width: int | None, max_pixels: int
) -> CameraModel:
    """The camera of the written frames: ``calibrated`` scaled to the source's ``width`` x ``height`` when it
    was made for another size, then to the :func:`output_size`."""
    base = calibrated
    if (width, height) != (base.width, base.height):
        # the calibration was made for another size: scale it to the frames'
        base = scaled_camera(base, width, height)
    ow, oh = output_size(width, height, resize_width, max_pixels)
    return scaled_camera(base, ow, oh) if (ow, oh) != (width, height) else base


def encode_jpeg(bgr: np.ndarray, quality: int, path: Path | None, name: str = "") -> bytes:
    """``bgr`` as JPEG bytes; a failure names ``path`` (and the frame's ``name``)."""
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RecordingError(
            path, f"{name} could not be JPEG-encoded" if name else "could not be JPEG-encoded"
        )
    return buf.tobytes()
