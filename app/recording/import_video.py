"""A video file plus a calibration JSON -> an MCAP with ROS 2 ``CompressedImage`` + ``CameraInfo`` (and the
camera pose on ``/tf`` when the calibration has extrinsics), so both this tool and Foxglove open it.

Calibration JSON: the CORSMAL layout (``image_width``, ``image_height``, ``K_rgb`` 3x3, optional
``extrinsics_rgb`` with ``rvec`` as a 3x3 rotation matrix or a Rodrigues vector and ``tvec``, world -> camera)
or a generic one (``width``/``height``, ``K`` or ``camera_matrix``, ``D``/``dist_coeffs``, ``distortion_model``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.constants import TOPIC_COLOR, TOPIC_COLOR_INFO, TOPIC_TF
from app.recording.errors import RecordingError
from app.recording.writer import RecordingWriter
from pipelines.common.types import CameraModel, Transform

CAMERA_FRAME = "camera_color_optical_frame"
META_SOURCE = "handover_studio.source"


@dataclass(frozen=True)
class Calibration:
    camera: CameraModel
    T_world_camera: np.ndarray | None  # 4x4, or None without extrinsics


def _first(d: dict[str, Any], *keys: str) -> Any:
    for k in keys:
        if k in d:
            return d[k]
    return None


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration JSON (see the module docstring); raises RecordingError naming what is missing."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise RecordingError(path, "no such calibration file") from None
    except (OSError, ValueError) as e:
        raise RecordingError(path, f"calibration is not readable JSON: {e}") from None
    if not isinstance(d, dict):
        raise RecordingError(path, "calibration JSON must be an object")
    K = _first(d, "K_rgb", "K", "camera_matrix", "intrinsics")
    w = _first(d, "image_width", "width")
    h = _first(d, "image_height", "height")
    if K is None or w is None or h is None:
        raise RecordingError(path, "calibration needs K (K_rgb/K/camera_matrix), width and height")
    try:
        K_arr = np.asarray(K, np.float64).reshape(3, 3)
    except ValueError:
        raise RecordingError(path, f"K has {np.asarray(K).size} values; expected 3x3") from None
    D = np.asarray(_first(d, "D", "dist_coeffs", "distortion") or [], np.float64).ravel()
    model = str(d.get("distortion_model") or ("plumb_bob" if D.size else "none"))
    camera = CameraModel(int(w), int(h), K_arr, D, model, CAMERA_FRAME)
    T = None
    ext = _first(d, "extrinsics_rgb", "extrinsics")
    if isinstance(ext, dict) and "rvec" in ext and "tvec" in ext:
        r = np.asarray(ext["rvec"], np.float64)
        R = r.reshape(3, 3) if r.size == 9 else cv2.Rodrigues(r.reshape(3, 1))[0]
        t = np.asarray(ext["tvec"], np.float64).reshape(3)
        T = np.eye(4)  # x_cam = R x_world + t  ->  T_world_camera = [R^T | -R^T t]
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ t
    return Calibration(camera, T)


def scaled_camera(camera: CameraModel, width: int, height: int) -> CameraModel:
    """The camera model of the image resized to ``width`` x ``height`` (pixel-corner origin: K scales linearly)."""
    sx, sy = width / camera.width, height / camera.height
    K = camera.K.copy()
    K[0, :] *= sx
    K[1, :] *= sy
    return CameraModel(width, height, K, camera.D.copy(), camera.distortion_model, camera.frame_id)


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(R).as_quat(), np.float64)


def import_video(
    video: str | Path,
    calib: str | Path,
    out: str | Path,
    *,
    resize_width: int | None = None,
    quality: int = 95,
    start_ns: int = 0,
) -> int:
    """Write ``out`` from ``video`` + ``calib``; returns the number of frames written.

    Frame ``i`` is logged at ``start_ns + round(i * 1e9 / fps)``. ``resize_width`` scales frames (and K) to
    that width, keeping the aspect ratio.
    """
    video, out = Path(video), Path(out)
    if not video.is_file():
        raise RecordingError(video, "no such video file")
    cal = load_calibration(calib)
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise RecordingError(video, "cannot open as a video (OpenCV could not read it)")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    if not np.isfinite(fps) or fps <= 0:
        fps = 30.0
    n = 0
    tmp = out.with_name(out.name + ".partial")
    try:
        with RecordingWriter(tmp) as w:
            camera: CameraModel | None = None
            while True:
                ok, bgr = cap.read()
                if not ok:
                    break
                h, w_px = bgr.shape[:2]
                if camera is None:
                    if (w_px, h) != (cal.camera.width, cal.camera.height):
                        # the calibration was made for another size: scale it to the video's
                        base = scaled_camera(cal.camera, w_px, h)
                    else:
                        base = cal.camera
                    if resize_width:
                        rh = round(h * resize_width / w_px)
                        camera = scaled_camera(base, int(resize_width), int(rh))
                    else:
                        camera = base
                if (camera.width, camera.height) != (w_px, h):
                    bgr = cv2.resize(bgr, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
                t_ns = start_ns + round(n * 1e9 / fps)
                ok, jpg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
                if not ok:
                    raise RecordingError(video, f"frame {n} could not be JPEG-encoded")
                w.write_compressed_image(
                    TOPIC_COLOR, t_ns, jpg.tobytes(), frame_id=CAMERA_FRAME, format="jpeg"
                )
                w.write_camera_info(TOPIC_COLOR_INFO, t_ns, camera)
                if n == 0 and cal.T_world_camera is not None:
                    T = cal.T_world_camera
                    w.write_tf(
                        TOPIC_TF,
                        t_ns,
                        [Transform("world", CAMERA_FRAME, T[:3, 3].copy(), _quat_xyzw(T[:3, :3]))],
                    )
                n += 1
            if n == 0:
                raise RecordingError(video, "video has no readable frames")
            w.add_metadata(
                META_SOURCE,
                {"video": video.name, "calibration": Path(calib).name, "fps": f"{fps:g}", "frames": str(n)},
            )
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        cap.release()
    return n
