"""A video file or an image folder (plus an optional calibration JSON) -> an MCAP with ROS 2
``CompressedImage`` + ``CameraInfo`` (and the camera pose on ``/tf`` when the calibration has extrinsics), so
both this tool and Foxglove open it.

Sources:

- a video file OpenCV reads (``.mp4``, ``.avi``, ...), timed by the container's frame rate;
- an OTB sequence: ``SEQ/img/0001.jpg``.. with ``SEQ/groundtruth_rect.txt`` (``x,y,w,h`` a line, OTB's 1-based
  pixels, separated by commas, tabs or spaces); the folder or its ``img/`` may be given;
- a GOT-10k sequence: ``SEQ/00000001.jpg``.. with ``groundtruth.txt`` (0-based ``x,y,w,h``) and the optional
  ``absence.label`` and ``cover.label``; a one-line ``groundtruth.txt`` (the test split's first box) labels
  frame 0 only;
- any other folder of numbered ``.jpg``/``.png`` images (no ground truth).

Image folders have no timestamps: frame ``i`` is logged at ``i / fps`` with ``fps`` given (30 by default), and
the recording's metadata says the rate was assumed. JPEG frames are stored as they are (no re-encoding) unless
resized.

Calibration JSON: the CORSMAL layout (``image_width``, ``image_height``, ``K_rgb`` 3x3, optional
``extrinsics_rgb`` with ``rvec`` as a 3x3 rotation matrix or a Rodrigues vector and ``tvec``, world -> camera)
or a generic one (``width``/``height``, ``K`` or ``camera_matrix``, ``D``/``dist_coeffs``, ``distortion_model``).
Without one, the camera is a *nominal* pinhole: a 60 degree horizontal field of view
(``fx = fy = (w / 2) / tan(30 deg)``, about ``0.866 w``), the principal point at the image centre and no
distortion. The importer warns, and the recording's ``handover_studio.calibration`` metadata record says
``nominal=true`` with the rule, so ``info`` and every reader can tell that K was not measured.

Ground truth that comes with a sequence is written the way the project's ground truth is found: as GOT-10k
files in ``NAME.gt/`` beside ``NAME.mcap`` (``groundtruth.txt`` 0-based ``x,y,w,h``, ``absence.label``,
``cover.label``) and as the ``gt_box`` topic inside the recording, so ``track NAME.mcap --init-box gt``,
``eval`` and the dashboard use it. ``labels import NAME.mcap NAME.gt --format got10k`` copies it into the label store.

Everything is written under temporary names and renamed once complete: a failed import leaves no output.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.atomic import temporary_path
from app.constants import SCHEMA_GT_BOX, TOPIC_COLOR, TOPIC_COLOR_INFO, TOPIC_GT_BOX, TOPIC_TF
from app.recording.decoders.images import DEFAULT_MAX_IMAGE_PIXELS
from app.recording.errors import RecordingError
from app.recording.writer import RecordingWriter
from pipelines.common.camera import make_camera, pinhole_camera
from pipelines.common.errors import HandoverStudioError
from pipelines.common.types import CameraModel, Transform

CAMERA_FRAME = "camera_color_optical_frame"
META_SOURCE = "handover_studio.source"
META_CALIBRATION = "handover_studio.calibration"
NOMINAL_HFOV_DEG = 60.0
DEFAULT_FPS = 30.0
MAX_FPS = 10_000.0
# a frame (read or written) over this is refused before allocating: the decoders' default limit
MAX_FRAME_PIXELS = DEFAULT_MAX_IMAGE_PIXELS
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png")
OTB_GROUNDTRUTH = "groundtruth_rect.txt"
GOT10K_GROUNDTRUTH = "groundtruth.txt"
GOT10K_ABSENCE = "absence.label"
GOT10K_COVER = "cover.label"


@dataclass(frozen=True)
class Calibration:
    camera: CameraModel
    T_world_camera: np.ndarray | None  # 4x4, or None without extrinsics
    nominal: bool = False  # True: no calibration was given; K is the nominal pinhole of NOMINAL_HFOV_DEG
    source: str = ""  # the calibration file's name, or the nominal rule


@dataclass(frozen=True)
class GroundTruthBoxes:
    """Boxes of one sequence in 0-based pixels (``x,y,w,h``); ``absent`` frames hold ``0,0,0,0``."""

    boxes: np.ndarray  # (N, 4) float
    absent: np.ndarray  # (N,) bool
    cover: np.ndarray  # (N,) int 0..8 (visible eighths)
    labelled: int  # frames 0..labelled-1 are labelled (N for a full file, 1 for a first-box-only file)
    source: str  # e.g. "groundtruth_rect.txt (OTB, 1-based)"


@dataclass(frozen=True)
class ImageSequence:
    """An image folder: its frames in order, its layout and where its ground truth is."""

    folder: Path
    images: tuple[Path, ...]
    layout: str  # "otb", "got10k" or "images"
    groundtruth: Path | None


@dataclass
class ImportResult:
    out: Path
    frames: int
    camera: CameraModel
    nominal_calibration: bool
    fps: float
    gt_dir: Path | None = None
    warnings: list[str] = field(default_factory=list)


# --- small checked readers ------------------------------------------------------------------------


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


def _pixels(n: int) -> str:
    return f"{n / 1e6:g} MP" if n >= 100_000 else f"{n} pixels"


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


def image_header_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` from a PNG's IHDR or a JPEG's frame header, without decoding; ``None`` if absent."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        if len(data) >= 24 and data[12:16] == b"IHDR":
            return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        return None
    if data[:2] != b"\xff\xd8":
        return None
    pos, n = 2, len(data)
    sof = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
    while pos + 4 <= n:
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            pos += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            return None
        length = int.from_bytes(data[pos + 2 : pos + 4], "big")
        if marker in sof:
            if pos + 9 > n:
                return None
            return int.from_bytes(data[pos + 7 : pos + 9], "big"), int.from_bytes(
                data[pos + 5 : pos + 7], "big"
            )
        pos += 2 + length
    return None


def read_image_file(
    path: Path, *, flags: int = cv2.IMREAD_COLOR, max_pixels: int = MAX_FRAME_PIXELS
) -> tuple[np.ndarray, bytes]:
    """Decode one image file after checking its declared size; returns ``(array, file bytes)``."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise RecordingError(path, f"cannot read: {e.strerror or e}") from None
    size = image_header_size(data)
    if size is None:
        raise RecordingError(path, "not a JPEG or PNG image (no image size in its header)")
    w, h = size
    if w <= 0 or h <= 0:
        raise RecordingError(path, f"image header declares an empty {w}x{h} image")
    if w * h > max_pixels:
        raise RecordingError(
            path,
            f"image header declares {w}x{h} = {_pixels(w * h)}, over the limit of {_pixels(max_pixels)}",
        )
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise RecordingError(
            path, f"cannot decode the {w}x{h} image ({len(data)} bytes; truncated or corrupt?)"
        )
    if img.shape[:2] != (h, w):
        raise RecordingError(path, f"decoded to {img.shape[1]}x{img.shape[0]}, its header says {w}x{h}")
    return img, data


# --- image folders --------------------------------------------------------------------------------

_NUMBER = re.compile(r"(\d+)$")


def numbered_images(folder: Path) -> list[Path]:
    """The ``.jpg``/``.png`` files of ``folder`` ordered by the number that ends their name (then by name)."""

    def key(p: Path) -> tuple[int, int, str]:
        m = _NUMBER.search(p.stem)
        return (0, int(m.group(1)), p.name) if m else (1, 0, p.name)

    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file()]
    return sorted(files, key=key)


def find_image_sequence(folder: str | Path) -> ImageSequence:
    """Recognise an OTB, a GOT-10k or a plain image folder (see the module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(folder, "no such image folder")
    if (folder / "img").is_dir() and numbered_images(folder / "img"):
        gt = folder / OTB_GROUNDTRUTH
        return ImageSequence(
            folder, tuple(numbered_images(folder / "img")), "otb", gt if gt.is_file() else None
        )
    images = numbered_images(folder)
    if not images:
        raise RecordingError(folder, f"no {'/'.join(IMAGE_EXTENSIONS)} images in this folder (nor in img/)")
    if folder.name == "img" and (folder.parent / OTB_GROUNDTRUTH).is_file():
        return ImageSequence(folder.parent, tuple(images), "otb", folder.parent / OTB_GROUNDTRUTH)
    if (folder / GOT10K_GROUNDTRUTH).is_file():
        return ImageSequence(folder, tuple(images), "got10k", folder / GOT10K_GROUNDTRUTH)
    if (folder / OTB_GROUNDTRUTH).is_file():
        return ImageSequence(folder, tuple(images), "otb", folder / OTB_GROUNDTRUTH)
    return ImageSequence(folder, tuple(images), "images", None)


def _text_lines(path: Path) -> list[str]:
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as e:
        raise RecordingError(path, f"cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise RecordingError(path, f"not UTF-8 text (byte {e.start})") from None
    return text.splitlines()


def _label_column(path: Path, n: int, lo: int, hi: int) -> np.ndarray | None:
    if not path.is_file():
        return None
    vals = []
    for i, line in enumerate(_text_lines(path)):
        s = line.strip()
        if not s:
            continue
        try:
            v = float(s)
        except ValueError:
            raise RecordingError(path, f"line {i + 1}: expected an integer, got {s[:40]!r}") from None
        if not (math.isfinite(v) and v == int(v) and lo <= v <= hi):
            raise RecordingError(path, f"line {i + 1}: expected an integer {lo}..{hi}, got {s[:40]!r}")
        vals.append(int(v))
    if len(vals) != n:
        raise RecordingError(path, f"has {len(vals)} lines but the ground truth has {n} boxes")
    return np.asarray(vals, np.int64)


def read_groundtruth(path: Path, layout: str, n_frames: int) -> GroundTruthBoxes:
    """Boxes of an OTB ``groundtruth_rect.txt`` (1-based: x and y lose 1) or a GOT-10k ``groundtruth.txt``
    (0-based, with ``absence.label`` / ``cover.label`` beside it when present), one per frame."""
    rows: list[tuple[float, float, float, float] | None] = []
    for i, line in enumerate(_text_lines(path)):
        s = line.strip()
        if not s:
            continue
        parts = [p for p in re.split(r"[,\s]+", s) if p]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise RecordingError(path, f"line {i + 1}: not numbers: {s[:60]!r}") from None
        if len(vals) != 4:
            raise RecordingError(path, f"line {i + 1}: expected x,y,w,h, got {len(vals)} values")
        ok = all(math.isfinite(v) for v in vals) and vals[2] > 0 and vals[3] > 0
        rows.append((vals[0], vals[1], vals[2], vals[3]) if ok else None)
    n = len(rows)
    if n == 0:
        raise RecordingError(path, "holds no boxes")
    first_only = layout == "got10k" and n == 1 and n_frames > 1
    if n != n_frames and not first_only:
        raise RecordingError(
            path, f"has {n} boxes but the sequence has {n_frames} images; expected one per image"
        )
    shift = 1.0 if layout == "otb" else 0.0
    absence = cover = None
    if layout == "got10k":
        absence = _label_column(path.parent / GOT10K_ABSENCE, n, 0, 1)
        cover = _label_column(path.parent / GOT10K_COVER, n, 0, 8)
    boxes = np.zeros((n_frames, 4))
    absent = np.ones(n_frames, bool)
    cov = np.zeros(n_frames, np.int64)
    for f, row in enumerate(rows):
        is_absent = row is None or (absence is not None and absence[f] == 1)
        if not is_absent:
            assert row is not None
            boxes[f] = (row[0] - shift, row[1] - shift, row[2], row[3])
            absent[f] = False
        cov[f] = cover[f] if cover is not None else (0 if is_absent else 8)
    what = "OTB, 1-based, x and y less 1" if layout == "otb" else "GOT-10k, 0-based"
    if first_only:
        what += ", first frame only"
    return GroundTruthBoxes(boxes, absent, cov, n, f"{path.name} ({what})")


# --- frame sources --------------------------------------------------------------------------------


@dataclass
class _Frames:
    """An opened source: ``frames()`` yields ``(bgr, jpeg bytes or None, name)`` in order."""

    kind: str
    name: str
    width: int
    height: int
    fps: float
    fps_assumed: bool
    sequence: ImageSequence | None = None
    cap: Any = None

    def frames(self, max_pixels: int) -> Iterator[tuple[np.ndarray, bytes | None, str]]:
        if self.cap is not None:
            i = 0
            while True:
                ok, bgr = self.cap.read()
                if not ok:
                    return
                yield bgr, None, f"frame {i}"
                i += 1
        assert self.sequence is not None
        for p in self.sequence.images:
            bgr, data = read_image_file(p, max_pixels=max_pixels)
            jpeg = data if data[:2] == b"\xff\xd8" and _is_colour_jpeg(data) else None
            yield bgr, jpeg, p.name

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()


def _is_colour_jpeg(data: bytes) -> bool:
    from app.recording.decoders.images import jpeg_components

    return jpeg_components(data) == 3


def _open_source(source: Path, fps: float | None, max_pixels: int) -> _Frames:
    if source.is_dir():
        seq = find_image_sequence(source)
        first, _ = read_image_file(seq.images[0], max_pixels=max_pixels)
        h, w = first.shape[:2]
        rate = fps if fps is not None else DEFAULT_FPS
        return _Frames(seq.layout, seq.folder.name, w, h, rate, fps is None, sequence=seq)
    if not source.is_file():
        raise RecordingError(source, "no such video file or image folder")
    cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        cap.release()
        raise RecordingError(source, "cannot open as a video (OpenCV could not read it)")
    w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH) or 0)
    h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
    if w * h > max_pixels:
        cap.release()
        raise RecordingError(
            source,
            f"video declares {w}x{h} frames = {_pixels(w * h)}, over the limit of {_pixels(max_pixels)}",
        )
    rate = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    assumed = not (math.isfinite(rate) and 0 < rate <= MAX_FPS)
    if fps is not None:
        rate, assumed = fps, False
    elif assumed:
        rate = DEFAULT_FPS
    return _Frames("video", source.name, w, h, rate, assumed, cap=cap)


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
            f"--resize {resize_width} makes {resize_width}x{rh} frames = {_pixels(resize_width * rh)}, "
            f"over the limit of {_pixels(max_pixels)}",
        )
    return int(resize_width), int(rh)


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(R).as_quat(), np.float64)


@contextlib.contextmanager
def pending_outputs() -> Iterator[dict[Path, Path]]:
    """``{final: temporary}``: the caller writes the temporaries and renames them; whatever is left in the
    mapping when the block ends (by an exception, or not renamed) is removed."""
    pending: dict[Path, Path] = {}
    try:
        yield pending
    finally:
        for tmp in pending.values():
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)


def commit_outputs(pending: dict[Path, Path], last: Path) -> None:
    """Rename every temporary to its final name, ``last`` (the recording) after the rest."""
    for final in sorted(pending, key=lambda p: p == last):
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(pending[final], final)
        del pending[final]


def gt_box_payload(box: np.ndarray, absent: bool, cover: int) -> dict[str, Any]:
    """The ``SCHEMA_GT_BOX`` payload of one imported ground-truth box."""
    if absent:
        return {"box_xywh": [0, 0, 0, 0], "absent": True, "cover": int(cover)}
    return {"box_xywh": [round(float(v), 4) for v in box], "absent": False, "cover": int(cover)}


def _check_boxes(gt: GroundTruthBoxes, width: int, height: int, warnings: list[str], where: str) -> None:
    """Boxes entirely outside the image become absent; those partly outside are kept. Both are counted."""
    outside, partly = [], []
    for f in range(gt.labelled):
        if gt.absent[f]:
            continue
        x, y, w, h = gt.boxes[f]
        if x >= width or y >= height or x + w <= 0 or y + h <= 0:
            outside.append(f)
            gt.absent[f] = True
            gt.boxes[f] = 0.0
            gt.cover[f] = 0
        elif x < 0 or y < 0 or x + w > width or y + h > height:
            partly.append(f)
    if outside:
        warnings.append(
            f"{where}: {len(outside)} boxes lie wholly outside the {width}x{height} image (first at frame "
            f"{outside[0]}); imported as absent"
        )
    if partly:
        warnings.append(
            f"{where}: {len(partly)} boxes reach past the {width}x{height} image's edge (first at frame "
            f"{partly[0]}); kept as given"
        )


def _gt_lines(gt: GroundTruthBoxes) -> tuple[str, str, str]:
    def num(v: float) -> str:
        return f"{v:.4f}".rstrip("0").rstrip(".")

    boxes, absence, cover = [], [], []
    for f in range(len(gt.boxes)):
        if gt.absent[f]:
            boxes.append("0,0,0,0")
        else:
            boxes.append(",".join(num(v) for v in gt.boxes[f]))
        absence.append("1" if gt.absent[f] else "0")
        cover.append(str(int(gt.cover[f])))
    return tuple("".join(s + "\n" for s in col) for col in (boxes, absence, cover))  # type: ignore[return-value]


# --- the import -----------------------------------------------------------------------------------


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
    if isinstance(max_pixels, bool) or not isinstance(max_pixels, int) or max_pixels <= 0:
        raise RecordingError(
            None, f"--max-image-pixels must be a positive number of pixels, got {max_pixels}"
        )
    if not source.exists():
        raise RecordingError(source, "no such video file or image folder")
    cal = load_calibration(calib) if calib is not None else None
    src = _open_source(source, fps, max_pixels)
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
    src: _Frames,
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
    with pending_outputs() as pending:
        pending[out] = temporary_path(out)
        with RecordingWriter(pending[out]) as w:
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
                    base = cal.camera
                    if (w_px, h) != (base.width, base.height):
                        # the calibration was made for another size: scale it to the frames'
                        base = scaled_camera(base, w_px, h)
                    ow, oh = output_size(w_px, h, resize_width, max_pixels)
                    camera = scaled_camera(base, ow, oh) if (ow, oh) != (w_px, h) else base
                    if gt is not None:
                        _check_boxes(gt, w_px, h, warnings, str(source))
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
                    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
                    if not ok:
                        raise RecordingError(source, f"{name} could not be JPEG-encoded")
                    jpeg = buf.tobytes()
                w.write_compressed_image(TOPIC_COLOR, t_ns, jpeg, frame_id=CAMERA_FRAME, format="jpeg")
                w.write_camera_info(TOPIC_COLOR_INFO, t_ns, camera)
                if n == 0 and cal is not None and cal.T_world_camera is not None:
                    T = cal.T_world_camera
                    w.write_tf(
                        TOPIC_TF,
                        t_ns,
                        [Transform("world", CAMERA_FRAME, T[:3, 3].copy(), _quat_xyzw(T[:3, :3]))],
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
            for fname, text in zip(
                (GOT10K_GROUNDTRUTH, GOT10K_ABSENCE, GOT10K_COVER), _gt_lines(gt), strict=True
            ):
                tmp = temporary_path(out.with_name(f"{gt_dir.name}.{fname}"))
                pending[gt_dir / fname] = tmp
                tmp.write_text(text)
        commit_outputs(pending, out)
    return ImportResult(out, n, camera, cal.nominal, src.fps, gt_dir if gt is not None else None, warnings)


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
