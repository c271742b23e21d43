"""What ``import-video`` reads frames from, each opened as an :class:`ImportSource`:

- a video file OpenCV reads (``.mp4``, ``.avi``, ...), timed by the container's frame rate;
- an OTB sequence: ``SEQ/img/0001.jpg``.. with ``SEQ/groundtruth_rect.txt``; the folder or its ``img/`` may
  be given;
- a GOT-10k sequence: ``SEQ/00000001.jpg``.. with ``groundtruth.txt`` and the optional ``absence.label`` and
  ``cover.label``;
- any other folder of numbered ``.jpg``/``.png`` images (no ground truth).

The ground-truth files themselves are read by :mod:`app.recording.import_groundtruth`. Image folders have no
timestamps: their rate is the one given, else :data:`DEFAULT_FPS`, marked as assumed. Every image's declared
size is checked against the pixel limit before it is decoded.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.recording.decoders.images import DEFAULT_MAX_IMAGE_PIXELS, jpeg_components
from app.recording.errors import RecordingError
from app.recording.import_groundtruth import GOT10K_GROUNDTRUTH, OTB_GROUNDTRUTH

DEFAULT_FPS = 30.0
MAX_FPS = 10_000.0
# a frame (read or written) over this is refused before allocating: the decoders' default limit
MAX_FRAME_PIXELS = DEFAULT_MAX_IMAGE_PIXELS
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png")


@dataclass(frozen=True)
class ImageSequence:
    """An image folder: its frames in order, its layout and where its ground truth is."""

    folder: Path
    images: tuple[Path, ...]
    layout: str  # "otb", "got10k" or "images"
    groundtruth: Path | None


def pixels_text(n: int) -> str:
    """A pixel count for a message: ``12 MP`` or ``4800 pixels``."""
    return f"{n / 1e6:g} MP" if n >= 100_000 else f"{n} pixels"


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
            f"image header declares {w}x{h} = {pixels_text(w * h)}, "
            f"over the limit of {pixels_text(max_pixels)}",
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


# --- frame sources --------------------------------------------------------------------------------


@dataclass
class ImportSource:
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
    return jpeg_components(data) == 3


def open_import_source(source: Path, fps: float | None, max_pixels: int) -> ImportSource:
    if source.is_dir():
        seq = find_image_sequence(source)
        first, _ = read_image_file(seq.images[0], max_pixels=max_pixels)
        h, w = first.shape[:2]
        rate = fps if fps is not None else DEFAULT_FPS
        return ImportSource(seq.layout, seq.folder.name, w, h, rate, fps is None, sequence=seq)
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
            f"video declares {w}x{h} frames = {pixels_text(w * h)}, "
            f"over the limit of {pixels_text(max_pixels)}",
        )
    rate = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    assumed = not (math.isfinite(rate) and 0 < rate <= MAX_FPS)
    if fps is not None:
        rate, assumed = fps, False
    elif assumed:
        rate = DEFAULT_FPS
    return ImportSource("video", source.name, w, h, rate, assumed, cap=cap)
