"""Import and export of ground-truth boxes: GOT-10k, MOT, COCO, CVAT for video 1.1, MCAP sidecar.

Every exporter writes every frame of the recording that has a label (interpolated frames included,
never only the keyframes). Every importer returns :class:`TrackLabels` whose keys :func:`resolve`
back to exactly the labels that were written: exporting, importing and exporting again gives the
same files. What a format cannot carry (keyframe flags in GOT-10k and MOT, the machine-made flag in
MOT) is recovered as well as the format allows and said in each module's docstring.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.labels.boxes import BoxKey, BoxXYWH, FrameLabel, LabelError, quantize_box, resolve

ROUNDED_PX = 0.03
"""How far a tool that rewrites a file may move a box by rounding: datumaro rounds both corners to 2
decimals, so x, y move by up to 0.005 px and w, h by up to 0.01, at the keyframes as between them."""

log = logging.getLogger(__name__)

# Limits every importer enforces (the label database stores track ids as SQLite integers).
MAX_TRACK_ID = 2**31 - 1
MAX_LABEL_CHARS = 200
MAX_FILE_BYTES = 256 << 20  # a label file of one recording is a few MB at most


@dataclass(frozen=True)
class RecordingInfo:
    """What the formats need to know about a recording: its name, frame count, image size, frame times."""

    name: str
    n_frames: int
    width: int
    height: int
    timeline_ns: np.ndarray | None = None  # int64 (n_frames,), log time of each colour frame
    attributes: dict[str, str] = field(default_factory=dict)  # the recording's scenario metadata, if any

    def fps(self) -> float | None:
        """Frames a second from the timeline's median step (``None`` without one)."""
        if self.timeline_ns is None or len(self.timeline_ns) < 2:
            return None
        step = float(np.median(np.diff(np.asarray(self.timeline_ns, dtype=np.float64))))
        return 1e9 / step if step > 0 else None

    def frame_time_ns(self, frame: int) -> int:
        if self.timeline_ns is not None and len(self.timeline_ns) > frame:
            return int(self.timeline_ns[frame])
        return int(round(frame * 1e9 / 30.0))  # no timeline: 30 fps from zero


@dataclass
class TrackLabels:
    """One labelled object: its id, its label name, its keys sorted by frame."""

    track_id: int
    label: str
    keys: list[BoxKey] = field(default_factory=list)

    def frames(self, n_frames: int) -> list[FrameLabel | None]:
        return resolve(self.keys, n_frames)


Exporter = Callable[[Sequence[TrackLabels], RecordingInfo, Path], list[Path]]
FrameJpeg = Callable[[int], bytes]  # frame index -> the frame as JPEG bytes (GOT-10k sequences hold them)
Importer = Callable[[Path, RecordingInfo], list[TrackLabels]]


def _exporters() -> dict[str, Exporter]:
    from app.labels.formats import coco, cvat, got10k, mcap_sidecar, mot

    return {
        "got10k": got10k.export_got10k,
        "mot": mot.export_mot,
        "coco": coco.export_coco,
        "cvat": cvat.export_cvat,
        "mcap": mcap_sidecar.export_mcap,
    }


def _importers() -> dict[str, Importer]:
    from app.labels.formats import coco, cvat, got10k, mcap_sidecar, mot

    return {
        "got10k": got10k.import_got10k,
        "mot": mot.import_mot,
        "coco": coco.import_coco,
        "cvat": cvat.import_cvat,
        "mcap": mcap_sidecar.import_mcap,
    }


EXPORT_FORMATS = ("got10k", "mot", "coco", "cvat", "mcap")
IMPORT_FORMATS = ("got10k", "mot", "coco", "cvat", "mcap")


def export_labels(
    fmt: str,
    tracks: Sequence[TrackLabels],
    info: RecordingInfo,
    out: str | Path,
    *,
    track_id: int | None = None,
    images: FrameJpeg | None = None,
) -> list[Path]:
    """Write ``tracks`` in format ``fmt`` to ``out`` (a folder for got10k/mot, a file otherwise); each file
    appears whole or not at all. ``track_id`` picks GOT-10k's one track (default: the first); ``images``
    gives GOT-10k the frames it writes beside the labels (``00000001.jpg``...: a complete sequence)."""
    table = _exporters()
    if fmt not in table:
        raise LabelError(f"unknown label format {fmt!r}; valid: {', '.join(EXPORT_FORMATS)}")
    if track_id is not None and fmt != "got10k":
        raise LabelError(f"--track picks the one track of a got10k export; {fmt} writes every track")
    if fmt == "got10k" and (track_id is not None or images is not None):
        from app.labels.formats.got10k import export_got10k

        table = {fmt: lambda t, i, o: export_got10k(t, i, o, track_id=track_id, images=images)}
    past = boxes_past_the_image(tracks, info)
    if past:
        log.warning(
            "%s: %d key%s of the labels extend past the %dx%d image (the first: %s); written as they are",
            info.name,
            len(past),
            "" if len(past) == 1 else "s",
            info.width,
            info.height,
            past[0],
        )
    try:
        return table[fmt](list(tracks), info, Path(out))
    except OSError as e:
        raise LabelError(f"{e.filename or out}: cannot write the {fmt} labels: {e.strerror or e}") from None


def import_labels(fmt: str, path: str | Path, info: RecordingInfo) -> list[TrackLabels]:
    """Read labels of format ``fmt`` from ``path`` for the recording described by ``info``."""
    table = _importers()
    if fmt not in table:
        raise LabelError(f"unknown label format {fmt!r}; valid: {', '.join(IMPORT_FORMATS)}")
    p = Path(path)
    if not p.exists():
        raise LabelError(f"{fmt} labels {p} not found")
    try:
        return table[fmt](p, info)
    except OSError as e:  # a folder where a file belongs, a file that vanished, no permission
        raise LabelError(f"{e.filename or p}: cannot read the {fmt} labels: {e.strerror or e}") from None


def check_frame(frame: int, info: RecordingInfo, where: str) -> None:
    if not 0 <= frame < info.n_frames:
        raise LabelError(
            f"{where}: frame {frame} is outside the recording {info.name} (0..{info.n_frames - 1})"
        )


# --------------------------------------------------------------------------------------------------
# Checked reading: every importer goes through these, so a bad value names its file, line or record.


def read_bytes(path: Path, what: str) -> bytes:
    """The bytes of ``path`` (at most :data:`MAX_FILE_BYTES`), or a :class:`LabelError` naming it."""
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise LabelError(f"{path}: {size} bytes is too big for a {what} (at most {MAX_FILE_BYTES})")
        return path.read_bytes()
    except OSError as e:
        raise LabelError(f"{path}: cannot read the {what}: {e.strerror or e}") from None


def read_text(path: Path, what: str) -> str:
    """``path`` decoded as UTF-8 (a BOM is dropped); a file that is not names the line and byte."""
    data = read_bytes(path, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise LabelError(
            f"{path}:{line}: the {what} is not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})"
        ) from None


def as_int(value: Any, where: str, name: str, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an integer (an int, an integral finite float, or their text); else a LabelError."""
    v: Any = value
    if isinstance(v, str):
        text = v.strip()
        try:
            v = int(text)
        except ValueError:
            try:
                v = float(text)
            except ValueError:
                raise LabelError(f"{where}: {name} must be an integer, got {value!r}") from None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise LabelError(f"{where}: {name} must be an integer, got {value!r}")
    if isinstance(v, float):
        if not math.isfinite(v) or v != int(v):
            raise LabelError(f"{where}: {name} must be an integer, got {value!r}")
        v = int(v)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        span = f"{lo if lo is not None else '-inf'}..{hi if hi is not None else 'inf'}"
        raise LabelError(f"{where}: {name} {v} is out of range ({span})")
    return int(v)


def as_number(value: Any, where: str, name: str) -> float:
    """``value`` as a finite float (a number or its text); NaN, infinity and non-numbers are refused."""
    v: Any = value
    if isinstance(v, str):
        try:
            v = float(v.strip())
        except ValueError:
            raise LabelError(f"{where}: {name} must be a number, got {value!r}") from None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise LabelError(f"{where}: {name} must be a number, got {value!r}")
    try:
        f = float(v)
    except OverflowError:  # an int too large for a float
        raise LabelError(f"{where}: {name} {value!r} is too large") from None
    if not math.isfinite(f):
        raise LabelError(f"{where}: {name} must be finite, got {value!r}")
    return f


def as_object(value: Any, where: str, name: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise LabelError(f"{where}: {name} must be an object, got {type(value).__name__} {_short(value)}")
    return value


def as_list(value: Any, where: str, name: str) -> list[Any]:
    if not isinstance(value, list):
        raise LabelError(f"{where}: {name} must be a list, got {type(value).__name__} {_short(value)}")
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def track_id_of(value: Any, where: str) -> int:
    return as_int(value, where, "track id", 0, MAX_TRACK_ID)


def cover_of(value: Any, where: str) -> int:
    return as_int(value, where, "cover (visible eighths)", 0, 8)


def label_of(value: Any, where: str) -> str:
    """A track's label name: text of 1..:data:`MAX_LABEL_CHARS` characters without control characters."""
    if not isinstance(value, str):
        raise LabelError(f"{where}: the label name must be text, got {type(value).__name__} {_short(value)}")
    text = value.strip()
    if not text or len(text) > MAX_LABEL_CHARS or not text.isprintable():
        raise LabelError(
            f"{where}: the label name {_short(value)} must be 1..{MAX_LABEL_CHARS} printable characters"
        )
    return text


def box_of(values: Sequence[Any], where: str) -> BoxXYWH:
    """A checked, quantized ``x, y, w, h`` box from four numbers."""
    if isinstance(values, str | bytes) or not isinstance(values, Sequence) or len(values) != 4:
        raise LabelError(f"{where}: a box needs 4 numbers x, y, w, h, got {_short(values)}")
    nums = [as_number(v, where, name) for v, name in zip(values, ("x", "y", "w", "h"), strict=True)]
    try:
        return quantize_box(nums)
    except LabelError as e:
        raise LabelError(f"{where}: {e}") from None


def outside_image(box: Sequence[float], info: RecordingInfo) -> str:
    """``""`` for a box inside the image, ``"partly"`` when it crosses an edge, ``"entirely"`` when it
    does not overlap the image at all (an image of unknown size, 0x0, takes any box)."""
    if info.width <= 0 or info.height <= 0:
        return ""
    x, y, w, h = (float(v) for v in box)
    if x >= info.width or y >= info.height or x + w <= 0 or y + h <= 0:
        return "entirely"
    if x < 0 or y < 0 or x + w > info.width or y + h > info.height:
        return "partly"
    return ""


class ImageBounds:
    """Checks the boxes of one file against the image: a box entirely outside it is refused (it cannot
    be an object in the picture); boxes crossing an edge are kept, counted and reported once by
    :meth:`report` (trackers' and MOT's boxes may extend past the edge)."""

    def __init__(self, path: Path, info: RecordingInfo) -> None:
        self.path, self.info = path, info
        self.partly = 0
        self.first = ""

    def check(self, box: Sequence[float], where: str) -> None:
        side = outside_image(box, self.info)
        if side == "entirely":
            raise LabelError(
                f"{where}: box {', '.join(f'{v:g}' for v in box)} lies outside the "
                f"{self.info.width}x{self.info.height} image of {self.info.name}"
            )
        if side == "partly":
            self.partly += 1
            self.first = self.first or where

    def report(self) -> None:
        if self.partly:
            log.warning(
                "%s: %d box%s extend%s past the %dx%d image of %s (the first at %s); kept as they are",
                self.path,
                self.partly,
                "" if self.partly == 1 else "es",
                "s" if self.partly == 1 else "",
                self.info.width,
                self.info.height,
                self.info.name,
                self.first,
            )


def snap_to_keyframes(
    labels: Sequence[FrameLabel | None], keyframes: set[int] | None, tol: float = ROUNDED_PX
) -> list[FrameLabel | None]:
    """``labels`` with each box between the file's ``keyframes`` that lies within ``tol`` px of the
    interpolation between them replaced by that interpolation (same presence, cover and machine flag).

    A file a tool rewrote with rounded coordinates then comes back with its own keyframes rather than a
    key wherever rounding broke the interpolation; a file of ours is unchanged (its boxes are the
    interpolation exactly)."""
    out = list(labels)
    if not keyframes:
        return out
    keys = [lab.as_key() for lab in labels if lab is not None and lab.frame in keyframes]
    interp = resolve(keys, len(labels))
    for f, lab in enumerate(labels):
        r = interp[f]
        if lab is None or r is None or f in keyframes or lab.box_xywh is None or r.box_xywh is None:
            continue
        same = (r.absent, r.cover, r.machine) == (lab.absent, lab.cover, lab.machine)
        if same and max(abs(a - b) for a, b in zip(r.box_xywh, lab.box_xywh, strict=True)) <= tol:
            out[f] = FrameLabel(f, r.box_xywh, False, lab.cover, False, lab.machine)
    return out


def check_keys(tracks: Sequence[TrackLabels], info: RecordingInfo, where: str) -> None:
    """Keys read from a file that stores keys directly: frames inside the recording, boxes on the image."""
    bounds = ImageBounds(Path(where), info)
    for t in tracks:
        for k in t.keys:
            at = f"{where}: track {t.track_id} frame {k.frame}"
            check_frame(k.frame, info, at)
            if k.box_xywh is not None:
                bounds.check(k.box_xywh, at)
    bounds.report()


def boxes_past_the_image(tracks: Sequence[TrackLabels], info: RecordingInfo) -> list[str]:
    """``"track T frame F"`` of every key whose box crosses or leaves the image (for exports' warnings)."""
    out = []
    for t in tracks:
        for k in t.keys:
            if k.box_xywh is not None and 0 <= k.frame < info.n_frames and outside_image(k.box_xywh, info):
                out.append(f"track {t.track_id} frame {k.frame}")
    return out
