"""A video file or an image folder (plus an optional calibration JSON) -> an MCAP with ROS 2
``CompressedImage`` + ``CameraInfo`` (and the camera pose on ``/tf`` when the calibration has extrinsics), so
both this tool and Foxglove open it.

The pieces, one module each under ``app/recording/``:

- ``import_sources``: the sources (a video file, an OTB, a GOT-10k or any numbered image folder) and their
  frames;
- ``import_groundtruth``: the boxes that come with a sequence, read, and written as ``NAME.gt/`` + ``gt_box``;
- ``calibration``: the calibration JSON, or the stated nominal pinhole (60 degree horizontal field of view)
  without one; the importer warns, and the ``handover_studio.calibration`` metadata record says
  ``nominal=true`` with the rule, so ``info`` and every reader can tell that K was not measured;
- ``import_output``: the option checks, output size and camera, and JPEG frames shared with ``import-rgbd``;
- this module: the import itself.

Image folders have no timestamps: frame ``i`` is logged at ``i / fps`` with ``fps`` given (30 by default), and
the recording's metadata says the rate was assumed. JPEG frames are stored as they are (no re-encoding) unless
resized. ``labels import NAME.mcap NAME.gt --format got10k`` copies imported ground truth into the label store.

Everything is written under temporary names and renamed once complete: a failed import leaves no output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from app.atomic import Outputs
from app.constants import SCHEMA_GT_BOX, TOPIC_COLOR, TOPIC_COLOR_INFO, TOPIC_GT_BOX, TOPIC_TF
from app.recording.calibration import (
    CAMERA_FRAME,
    META_CALIBRATION,
    NOMINAL_HFOV_DEG,
    Calibration,
    calibration_metadata,
    load_calibration,
    nominal_calibration,
)
from app.recording.errors import RecordingError
from app.recording.import_groundtruth import (
    GOT10K_FILES,
    GOT10K_GROUNDTRUTH,
    GroundTruthBoxes,
    check_boxes,
    groundtruth_texts,
    gt_box_payload,
    read_groundtruth,
)
from app.recording.import_output import (
    META_SOURCE,
    check_fps,
    check_max_pixels,
    check_output,
    encode_jpeg,
    output_camera,
    output_size,
)
from app.recording.import_sources import MAX_FRAME_PIXELS, ImportSource, open_import_source
from app.recording.writer import RecordingWriter
from pipelines.common.rotations import quat_xyzw
from pipelines.common.types import CameraModel, Transform


@dataclass
class ImportResult:
    out: Path
    frames: int
    camera: CameraModel
    nominal_calibration: bool
    fps: float
    gt_dir: Path | None = None
    warnings: list[str] = field(default_factory=list)


def import_sequence(
    source: str | Path,
    out: str | Path,
    *,
    calib: str | Path | None = None,
    resize_width: int | None = None,
    quality: int = 95,
    fps: float | None = None,
    hfov_deg: float = NOMINAL_HFOV_DEG,
    groundtruth: str | Path | None = None,
    start_ns: int = 0,
    max_pixels: int = MAX_FRAME_PIXELS,
) -> ImportResult:
    """Write ``out`` (and ``NAME.gt/`` when the sequence has ground truth) from a video or an image folder.

    Frame ``i`` is logged at ``start_ns + round(i * 1e9 / fps)``; ``fps`` overrides the video's rate and is
    assumed to be 30 for image folders when not given. ``resize_width`` scales frames, K and boxes to that
    width, keeping the aspect ratio. ``groundtruth`` overrides the sequence's own file (its layout decides
    whether it is 1-based). Without ``calib`` the camera is :func:`nominal_calibration` and a warning says so.
    """
    source, out = Path(source), Path(out)
    check_output(out)
    fps = check_fps(fps)
    if isinstance(quality, bool) or not isinstance(quality, int) or not 1 <= quality <= 100:
        raise RecordingError(None, f"--quality must be a JPEG quality 1..100, got {quality}")
    if not (isinstance(hfov_deg, int | float) and math.isfinite(hfov_deg) and 1.0 <= hfov_deg <= 170.0):
        raise RecordingError(
            None, f"--hfov must be a horizontal field of view in [1, 170] degrees, got {hfov_deg}"
        )
    check_max_pixels(max_pixels)
    if not source.exists():
        raise RecordingError(source, "no such video file or image folder")
    cal = load_calibration(calib) if calib is not None else None
    src = open_import_source(source, fps, max_pixels)
    warnings: list[str] = []
    try:
        if src.width > 0 and src.height > 0:
            output_size(
                src.width, src.height, resize_width, max_pixels
            )  # refuse a bad --resize before reading
        gt: GroundTruthBoxes | None = None
        gt_file = (
            Path(groundtruth)
            if groundtruth is not None
            else (src.sequence.groundtruth if src.sequence else None)
        )
        if gt_file is not None:
            if not gt_file.is_file():
                raise RecordingError(gt_file, "no such ground-truth file")
            if src.sequence is None:
                raise RecordingError(
                    gt_file, "ground truth is read for image folders only; use labels import"
                )
            layout = "got10k" if gt_file.name == GOT10K_GROUNDTRUTH else src.sequence.layout
            gt = read_groundtruth(gt_file, "otb" if layout == "images" else layout, len(src.sequence.images))
        return _write(
            src, source, out, cal, gt, resize_width, quality, hfov_deg, start_ns, max_pixels, warnings
        )
    finally:
        src.close()


def _write(
    src: ImportSource,
    source: Path,
    out: Path,
    cal: Calibration | None,
    gt: GroundTruthBoxes | None,
    resize_width: int | None,
    quality: int,
    hfov_deg: float,
    start_ns: int,
    max_pixels: int,
    warnings: list[str],
) -> ImportResult:
    gt_dir = out.with_suffix(".gt")
    n = 0
    camera: CameraModel | None = None
    size: tuple[int, int] | None = None
    with Outputs() as outs:
        with RecordingWriter(outs.path(out)) as w:
            for bgr, jpeg, name in src.frames(max_pixels):
                h, w_px = bgr.shape[:2]
                if size is None:
                    size = (w_px, h)
                    if cal is None:
                        cal = nominal_calibration(w_px, h, hfov_deg)
                        warnings.append(
                            f"{source}: no calibration given: using a {cal.source}, fx = fy = "
                            f"{cal.camera.fx:.1f} px, the principal point at the centre, no distortion "
                            f"(recorded as nominal in the {META_CALIBRATION} metadata)"
                        )
                    camera = output_camera(cal.camera, w_px, h, resize_width, max_pixels)
                    ow, oh = camera.width, camera.height
                    if gt is not None:
                        check_boxes(gt, w_px, h, warnings, str(source))
                        if (ow, oh) != (w_px, h):
                            gt.boxes[:] *= np.array([ow / w_px, oh / h, ow / w_px, oh / h])
                elif (w_px, h) != size:
                    raise RecordingError(
                        source, f"{name} is {w_px}x{h} but the first frame is {size[0]}x{size[1]}"
                    )
                assert camera is not None
                t_ns = start_ns + round(n * 1e9 / src.fps)
                if (camera.width, camera.height) != (w_px, h):
                    bgr = cv2.resize(bgr, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
                    jpeg = None
                if jpeg is None:
                    jpeg = encode_jpeg(bgr, quality, source, name)
                w.write_compressed_image(TOPIC_COLOR, t_ns, jpeg, frame_id=CAMERA_FRAME, format="jpeg")
                w.write_camera_info(TOPIC_COLOR_INFO, t_ns, camera)
                if n == 0 and cal is not None and cal.T_world_camera is not None:
                    T = cal.T_world_camera
                    w.write_tf(
                        TOPIC_TF,
                        t_ns,
                        [Transform("world", CAMERA_FRAME, T[:3, 3].copy(), quat_xyzw(T[:3, :3]))],
                    )
                if gt is not None:  # every frame: the reader holds a message until the next one
                    w.write_json(
                        TOPIC_GT_BOX,
                        t_ns,
                        SCHEMA_GT_BOX,
                        gt_box_payload(gt.boxes[n], gt.absent[n], gt.cover[n]),
                    )
                n += 1
            if n == 0 or camera is None or cal is None:
                raise RecordingError(source, "has no readable frames")
            if src.fps_assumed:
                warnings.append(
                    f"{source}: no frame rate in the source: frames are {src.fps:g} fps apart (--fps)"
                )
            meta = {
                "kind": src.kind,
                "source": src.name,
                "frames": str(n),
                "fps": f"{src.fps:g}",
                "fps_assumed": "true" if src.fps_assumed else "false",
                "calibration": cal.source,
            }
            if gt is not None:
                meta["ground_truth"] = f"{gt_dir.name}/ from {gt.source}"
            w.add_metadata(META_SOURCE, meta)
            w.add_metadata(META_CALIBRATION, calibration_metadata(cal, camera, hfov_deg))
        if gt is not None:  # written beside the recording, moved into NAME.gt/ by the commit
            for fname, text in zip(GOT10K_FILES, groundtruth_texts(gt), strict=True):
                outs.path(gt_dir / fname, beside=out).write_text(text)
        outs.commit(last=out)
    return ImportResult(out, n, camera, cal.nominal, src.fps, gt_dir if gt is not None else None, warnings)


def import_video(
    video: str | Path,
    calib: str | Path | None,
    out: str | Path,
    *,
    resize_width: int | None = None,
    quality: int = 95,
    start_ns: int = 0,
) -> int:
    """Write ``out`` from ``video`` (+ ``calib``); returns the number of frames written (see :func:`import_sequence`)."""
    return import_sequence(
        video, out, calib=calib, resize_width=resize_width, quality=quality, start_ns=start_ns
    ).frames
