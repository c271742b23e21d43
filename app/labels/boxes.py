"""Keyframed ground-truth boxes: the pure core behind the label store, the formats and the panel.

A track is a sorted list of :class:`BoxKey` (frames an operator, an import or a propagation set
explicitly). Every other frame is *resolved* from its neighbours with CVAT's semantics:

- before the first key the frame is unlabelled (``None``);
- between two present keys the box is interpolated linearly, frame by frame;
- after an absent key ("outside") the object stays absent until the next key;
- after the last present key, or up to an absent key, the box is held.

``cover`` is GOT-10k's ``cover.label``: the visible eighths of the object, 0..8 (8 = fully visible,
below 8 = occluded). Interpolated frames take the cover of the key before them. ``machine`` marks a
box made by a tracker that no operator has accepted yet; an interpolated frame is machine-made when
either key it comes from is.

Coordinates are pixels, top-left origin, ``box_xywh``; every stored or interpolated value is rounded
to :data:`DECIMALS` decimals so that exports and re-imports reproduce exactly the same numbers.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, replace

from pipelines.common.errors import HandoverStudioError

DECIMALS = 4
_TOL = 2.5 * 10.0**-DECIMALS
FULLY_VISIBLE = 8

BoxXYWH = tuple[float, float, float, float]


class LabelError(HandoverStudioError):
    """A label that cannot be stored or exported as asked (bad box, bad frame, conflicting edit)."""


def quantize(v: float) -> float:
    """Round a coordinate to the stored precision (and turn -0.0 into 0.0)."""
    r = round(float(v), DECIMALS)
    return r + 0.0


def quantize_box(box: Sequence[float]) -> BoxXYWH:
    if len(box) != 4:
        raise LabelError(f"a box needs 4 numbers x, y, w, h; got {list(box)!r}")
    x, y, w, h = (quantize(v) for v in box)
    if not all(abs(v) < 1e9 for v in (x, y, w, h)) or w != w or h != h:
        raise LabelError(f"box {list(box)!r} is not finite")
    if w <= 0 or h <= 0:
        raise LabelError(f"box {list(box)!r} has zero or negative size")
    return (x, y, w, h)


def format_number(v: float) -> str:
    """Shortest text of a quantized coordinate: ``12``, ``12.5``, ``12.3457``."""
    s = f"{quantize(v):.{DECIMALS}f}".rstrip("0").rstrip(".")
    return "0" if s in ("", "-0") else s


@dataclass(frozen=True)
class BoxKey:
    """One explicitly set frame of a track. ``box_xywh`` is ``None`` exactly when ``absent``."""

    frame: int
    box_xywh: BoxXYWH | None
    absent: bool = False
    cover: int = FULLY_VISIBLE
    machine: bool = False

    def __post_init__(self) -> None:
        if self.frame < 0:
            raise LabelError(f"frame {self.frame} is negative")
        if not 0 <= int(self.cover) <= FULLY_VISIBLE:
            raise LabelError(f"cover {self.cover} must be 0..8 visible eighths")
        if self.absent:
            object.__setattr__(self, "box_xywh", None)
        elif self.box_xywh is None:
            raise LabelError(f"frame {self.frame}: a present key needs a box (or mark it absent)")
        else:
            object.__setattr__(self, "box_xywh", quantize_box(self.box_xywh))
        object.__setattr__(self, "cover", int(self.cover))


@dataclass(frozen=True)
class FrameLabel:
    """The resolved label of one frame: what exports write and what the panel draws."""

    frame: int
    box_xywh: BoxXYWH | None
    absent: bool
    cover: int
    keyframe: bool
    machine: bool

    @property
    def occluded(self) -> bool:
        return not self.absent and self.cover < FULLY_VISIBLE

    def as_key(self) -> BoxKey:
        return BoxKey(self.frame, self.box_xywh, self.absent, self.cover, self.machine)


def interpolate_box(a: Sequence[float], b: Sequence[float], t: float) -> BoxXYWH:
    """Linear interpolation ``a + (b - a) * t`` of two xywh boxes, quantized."""
    x, y, w, h = (quantize(float(p) + (float(q) - float(p)) * t) for p, q in zip(a, b, strict=True))
    return (x, y, w, h)


def _label_from(key: BoxKey) -> FrameLabel:
    return FrameLabel(key.frame, key.box_xywh, key.absent, key.cover, True, key.machine)


def resolve_frame(keys: Sequence[BoxKey], frame: int) -> FrameLabel | None:
    """The label of one frame given the track's keys sorted by frame (see the module docstring)."""
    frames = [k.frame for k in keys]
    i = bisect.bisect_right(frames, frame) - 1
    if i < 0:
        return None
    a = keys[i]
    if a.frame == frame:
        return _label_from(a)
    if a.absent:
        return FrameLabel(frame, None, True, a.cover, False, a.machine)
    b = keys[i + 1] if i + 1 < len(keys) else None
    if b is None or b.absent:
        return FrameLabel(frame, a.box_xywh, False, a.cover, False, a.machine)
    assert a.box_xywh is not None and b.box_xywh is not None
    t = (frame - a.frame) / (b.frame - a.frame)
    return FrameLabel(
        frame, interpolate_box(a.box_xywh, b.box_xywh, t), False, a.cover, False, a.machine or b.machine
    )


def resolve(keys: Sequence[BoxKey], n_frames: int) -> list[FrameLabel | None]:
    """Labels of frames ``0 .. n_frames-1`` from keys sorted by frame; ``None`` = unlabelled.

    Keys at or beyond ``n_frames`` are ignored. Runs in O(n_frames + len(keys)).
    """
    out: list[FrameLabel | None] = [None] * n_frames
    ks = sorted(keys, key=lambda k: k.frame)
    for j, a in enumerate(ks):
        if a.frame >= n_frames:
            break
        b = ks[j + 1] if j + 1 < len(ks) else None
        stop = min(b.frame if b is not None else n_frames, n_frames)
        out[a.frame] = _label_from(a)
        if a.absent:
            for f in range(a.frame + 1, stop):
                out[f] = FrameLabel(f, None, True, a.cover, False, a.machine)
        elif b is None or b.absent:
            for f in range(a.frame + 1, stop):
                out[f] = FrameLabel(f, a.box_xywh, False, a.cover, False, a.machine)
        else:
            assert a.box_xywh is not None and b.box_xywh is not None
            span = b.frame - a.frame
            machine = a.machine or b.machine
            for f in range(a.frame + 1, stop):
                box = interpolate_box(a.box_xywh, b.box_xywh, (f - a.frame) / span)
                out[f] = FrameLabel(f, box, False, a.cover, False, machine)
    return out


def _same(a: FrameLabel | None, b: FrameLabel | None) -> bool:
    if a is None or b is None:
        return a is b
    return (a.box_xywh, a.absent, a.cover, a.machine) == (b.box_xywh, b.absent, b.cover, b.machine)


def keys_from_labels(
    labels: Sequence[FrameLabel | None], *, keyframes: set[int] | None = None, max_span: int = 400
) -> list[BoxKey]:
    """The fewest keys (greedily) whose :func:`resolve` reproduces ``labels`` exactly.

    Used by imports: per-frame formats (GOT-10k, MOT) come back as a handful of keyframes rather than
    one per frame. ``keyframes`` (CVAT, COCO keep them) are kept as keys; more are added only where
    they do not reproduce the labels. An unlabelled frame after a labelled one becomes absent, the
    only way the key model can express it. ``max_span`` bounds the work on long linear runs.
    """
    n = len(labels)
    target: list[FrameLabel | None] = list(labels)
    seen = False
    for f, lab in enumerate(target):
        if lab is not None:
            seen = True
        elif seen:
            prev = target[f - 1]
            cover = prev.cover if prev is not None and prev.absent else 0
            target[f] = FrameLabel(f, None, True, cover, False, False)
    chosen: set[int] = set()
    if keyframes is not None:
        chosen = {f for f in keyframes if 0 <= f < n and target[f] is not None}
    # Run boundaries are always keys: the first labelled frame, and every change of presence.
    for f in range(n):
        cur = target[f]
        if cur is None:
            continue
        prev = target[f - 1] if f > 0 else None
        if (
            prev is None
            or prev.absent != cur.absent
            or cur.absent
            and (prev.cover != cur.cover or prev.machine != cur.machine)
        ):
            chosen.add(f)
    if keyframes is None:
        chosen |= _greedy_present_keys(target, max_span)

    def as_keys(frames: set[int]) -> list[BoxKey]:
        out = []
        for f in sorted(frames):
            lab = target[f]
            assert lab is not None
            out.append(lab.as_key())
        return out

    # Make sure of the result: add a key at the first mismatch until everything matches.
    for _ in range(n + 1):
        keys = as_keys(chosen)
        got = resolve(keys, n)
        bad = next((f for f in range(n) if not _same(got[f], target[f])), None)
        if bad is None:
            return keys
        chosen.add(bad)
    raise AssertionError("keys_from_labels did not converge")  # pragma: no cover


def _greedy_present_keys(target: Sequence[FrameLabel | None], max_span: int) -> set[int]:
    """Keys inside present runs: extend each segment while linear interpolation reproduces it."""
    n = len(target)
    keys: set[int] = set()
    f = 0
    while f < n:
        lab = target[f]
        if lab is None or lab.absent:
            f += 1
            continue
        keys.add(f)
        end = f
        # the run of present frames starting at f
        while end + 1 < n and (t := target[end + 1]) is not None and not t.absent:
            end += 1
        a = lab
        best = f
        e = f + 1
        while e <= end and e - f <= max_span:
            b = target[e]
            assert b is not None and a.box_xywh is not None and b.box_xywh is not None
            ok = True
            machine = a.machine or b.machine
            for g in range(f + 1, e):
                m = target[g]
                assert m is not None
                assert m.box_xywh is not None
                # rounding of the end key may move the line by a quantum; the final check is exact
                guess = interpolate_box(a.box_xywh, b.box_xywh, (g - f) / (e - f))
                if (
                    m.cover != a.cover
                    or m.machine != machine
                    or max(abs(p - q) for p, q in zip(m.box_xywh, guess, strict=True)) > _TOL
                ):
                    ok = False
                    break
            if not ok:
                break
            best = e
            e += 1
        if best == f:  # the run ends here, or the next frame cannot be reached: the next one is a key
            f = f + 1
            continue
        # a held tail to the end of the run needs no closing key when the run ends the track
        f = best
    return keys


def accepted(key: BoxKey) -> BoxKey:
    return replace(key, machine=False)
