"""The camera of an imported recording: a calibration JSON, a K text file, or the stated nominal pinhole.

Calibration JSON: the CORSMAL layout (``image_width``, ``image_height``, ``K_rgb`` 3x3, optional
``extrinsics_rgb`` with ``rvec`` as a 3x3 rotation matrix or a Rodrigues vector and ``tvec``, world -> camera)
or a generic one (``width``/``height``, ``K`` or ``camera_matrix``, ``D``/``dist_coeffs``, ``distortion_model``).
A K text file (``cam_K.txt`` of the FoundationPose / BundleSDF test data) holds the 9 numbers of a 3x3 K.

Without either, the camera is a *nominal* pinhole: a 60 degree horizontal field of view
(``fx = fy = (w / 2) / tan(30 deg)``, about ``0.866 w``), the principal point at the image centre and no
distortion. The importer warns, and the recording's ``handover_studio.calibration`` metadata record
(:func:`calibration_metadata`) says ``nominal=true`` with the rule, so ``info`` and every reader can tell
that K was not measured.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.recording.errors import RecordingError
from pipelines.common.camera import make_camera, pinhole_camera
from pipelines.common.errors import HandoverStudioError
from pipelines.common.types import CameraModel

CAMERA_FRAME = "camera_color_optical_frame"
META_CALIBRATION = "handover_studio.calibration"
NOMINAL_HFOV_DEG = 60.0


@dataclass(frozen=True)
class Calibration:
    camera: CameraModel
    T_world_camera: np.ndarray | None  # 4x4, or None without extrinsics
    nominal: bool = False  # True: no calibration was given; K is the nominal pinhole of NOMINAL_HFOV_DEG
    source: str = ""  # the calibration file's name, or the nominal rule


# --- checked JSON values -------------------------------------------------------------------------


def _first(d: dict[str, Any], *keys: str) -> Any:
    for k in keys:
        if k in d:
            return d[k]
    return None


def _positive_int(path: Path, name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RecordingError(path, f"calibration {name} must be a positive integer, got {value!r}")
    if value != int(value) or value <= 0:
        raise RecordingError(path, f"calibration {name} must be a positive integer, got {value!r}")
    if value > 1_000_000:
        raise RecordingError(path, f"calibration {name} {value!r} is not a plausible image size")
    return int(value)


def _float_array(path: Path, name: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        raise RecordingError(path, f"calibration {name} must be numbers, got {str(value)[:60]!r}") from None
    except OverflowError:  # an integer past float range (JSON integers have no bound)
        raise RecordingError(path, f"calibration {name} holds a number too large for a float") from None
    if not np.all(np.isfinite(arr)):
        raise RecordingError(path, f"calibration {name} holds NaN or infinity")
    return arr


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration JSON (see the module docstring); raises RecordingError naming what is wrong."""
    path = Path(path)
    try:
        d = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise RecordingError(path, "no such calibration file") from None
    except IsADirectoryError:
        raise RecordingError(path, "calibration is a folder, not a JSON file") from None
    except UnicodeDecodeError:
        raise RecordingError(path, "calibration is not UTF-8 text") from None
    except (OSError, ValueError, RecursionError) as e:
        raise RecordingError(path, f"calibration is not readable JSON: {e}") from None
    if not isinstance(d, dict):
        raise RecordingError(path, "calibration JSON must be an object")
    K = _first(d, "K_rgb", "K", "camera_matrix", "intrinsics")
    w = _first(d, "image_width", "width")
    h = _first(d, "image_height", "height")
    if K is None or w is None or h is None:
        raise RecordingError(path, "calibration needs K (K_rgb/K/camera_matrix), width and height")
    width, height = _positive_int(path, "width", w), _positive_int(path, "height", h)
    K_arr = _float_array(path, "K", K)
    if K_arr.size != 9:
        raise RecordingError(path, f"K has {K_arr.size} values; expected 3x3")
    D = _float_array(path, "D", _first(d, "D", "dist_coeffs", "distortion") or []).ravel()
    model = str(d.get("distortion_model") or ("plumb_bob" if D.size else "none"))
    try:
        camera = make_camera(width, height, K_arr.reshape(3, 3), D, model, CAMERA_FRAME)
    except HandoverStudioError as e:
        raise RecordingError(path, str(e)) from None
    T = None
    ext = _first(d, "extrinsics_rgb", "extrinsics")
    if isinstance(ext, dict) and "rvec" in ext and "tvec" in ext:
        r = _float_array(path, "extrinsics rvec", ext["rvec"])
        t = _float_array(path, "extrinsics tvec", ext["tvec"])
        if r.size not in (3, 9) or t.size != 3:
            raise RecordingError(
                path, f"extrinsics need rvec of 3 or 9 values and tvec of 3, got {r.size}, {t.size}"
            )
        R = r.reshape(3, 3) if r.size == 9 else cv2.Rodrigues(r.reshape(3, 1))[0]
        with np.errstate(all="ignore"):  # an entry like 1e308 overflows R @ R.T: not a rotation either
            rotation = bool(np.all(np.isfinite(R)) and np.allclose(R @ R.T, np.eye(3), atol=1e-3))
        if not rotation:
            raise RecordingError(path, "extrinsics rvec is not a rotation")
        T = np.eye(4)  # x_cam = R x_world + t  ->  T_world_camera = [R^T | -R^T t]
        T[:3, :3] = R.T
        with np.errstate(all="ignore"):
            T[:3, 3] = -R.T @ t.reshape(3)
        if not np.all(np.isfinite(T)):
            raise RecordingError(path, "extrinsics tvec is too large (the camera position is not finite)")
    return Calibration(camera, T, nominal=False, source=path.name)


def nominal_calibration(width: int, height: int, hfov_deg: float = NOMINAL_HFOV_DEG) -> Calibration:
    """The stated stand-in for a missing calibration: an ideal pinhole with ``hfov_deg`` horizontal field of
    view, square pixels, the principal point at the image centre, no distortion, no pose."""
    camera = pinhole_camera(width, height, hfov_deg, frame_id=CAMERA_FRAME)
    return Calibration(
        camera, None, nominal=True, source=f"nominal pinhole ({hfov_deg:g} deg horizontal field of view)"
    )


def scaled_camera(camera: CameraModel, width: int, height: int) -> CameraModel:
    """The camera model of the image resized to ``width`` x ``height`` (pixel-corner origin: K scales linearly)."""
    sx, sy = width / camera.width, height / camera.height
    K = camera.K.copy()
    K[0, :] *= sx
    K[1, :] *= sy
    return CameraModel(width, height, K, camera.D.copy(), camera.distortion_model, camera.frame_id)


def read_k(path: Path, width: int, height: int) -> Calibration:
    """A 3x3 K from a text file (9 numbers, any separators) or a calibration JSON, for ``width`` x ``height``."""
    if path.suffix.lower() == ".json":
        return load_calibration(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as e:
        raise RecordingError(path, f"cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise RecordingError(path, "K file is not UTF-8 text") from None
    parts = [p for p in re.split(r"[,\s;\[\]]+", text) if p]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise RecordingError(
            path, f"K file holds something that is not a number: {text.strip()[:60]!r}"
        ) from None
    if len(vals) != 9:
        raise RecordingError(path, f"K file holds {len(vals)} numbers; expected the 9 of a 3x3 matrix")
    K = np.asarray(vals, np.float64).reshape(3, 3)
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
        raise RecordingError(path, f"K's rows are not [fx s cx; 0 fy cy; 0 0 1]: {vals}")
    try:
        camera = make_camera(width, height, K, (), "none", CAMERA_FRAME)
    except HandoverStudioError as e:
        raise RecordingError(path, str(e)) from None
    return Calibration(camera, None, nominal=False, source=path.name)


def calibration_metadata(cal: Calibration, camera: CameraModel, hfov_deg: float) -> dict[str, str]:
    """The ``handover_studio.calibration`` record: whether K was measured, and the K written."""
    meta = {
        "nominal": "true" if cal.nominal else "false",
        "source": cal.source,
        "fx": f"{camera.fx:.6g}",
        "fy": f"{camera.fy:.6g}",
        "cx": f"{camera.cx:.6g}",
        "cy": f"{camera.cy:.6g}",
    }
    if cal.nominal:
        meta["hfov_deg"] = f"{hfov_deg:g}"
        meta["note"] = "no calibration was given; K is a stated nominal pinhole, not a measured one"
    return meta
