"""Which camera a stream belongs to, so that colour, depth and their CameraInfo come from one camera.

A topic's *camera key* is its path with the words that name a stream rather than a camera taken out
(``camera``, ``image``, ``color``, ``depth``, ``compressed``, ``camera_info``, ...; a segment such as
``hand_color`` keeps ``hand``): ``/spot/camera/hand_color/image`` and ``/spot/camera/hand_mono/image`` are
camera ``spot/hand``, ``/spot/depth/frontleft/image`` and ``/spot/camera/frontleft/image`` are
``spot/frontleft``, and ``/camera/color/image_raw/compressed``, ``/camera/aligned_depth_to_color/image_raw``
and ``/camera/color/camera_info`` are all ``camera``. A camera's *name* is its key without the prefix
every camera of the recording shares (``hand``, ``frontleft``).

Two streams are one camera when their keys are equal, or when a depth stream's CameraInfo is registered
to the colour one: the same ``frame_id``, or the same image size and intrinsics ``K`` (a depth image
aligned to colour).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# words that say what a stream is, not which camera it comes from
STREAM_WORDS = frozenset(
    [
        "camera",
        "cameras",
        "cam",
        "image",
        "images",
        "img",
        "raw",
        "rect",
        "rectified",
        "compressed",
        "compresseddepth",
        "theora",
        "color",
        "colour",
        "rgb",
        "bgr",
        "mono",
        "gray",
        "grey",
        "depth",
        "aligned",
        "to",
        "registered",
        "disparity",
        "points",
        "info",
        "camera_info",
        "sw",
        "hw",
        "ir",
        "infra",
        "infra1",
        "infra2",
    ]
)


def camera_key(topic: str) -> str:
    """The camera part of a topic's name (see the module docstring); ``""`` when nothing is left."""
    parts = []
    for segment in topic.lower().strip("/").split("/"):
        if segment in STREAM_WORDS:
            continue
        words = [w for w in re.split(r"[_\-.]", segment) if w and w not in STREAM_WORDS]
        if words:
            parts.append("_".join(words))
    return "/".join(parts)


def camera_names(topics: Iterable[str]) -> dict[str, str]:
    """``{topic: camera name}``: each topic's key without the prefix of segments all keys share."""
    keys = {t: camera_key(t).split("/") if camera_key(t) else [] for t in topics}
    distinct = {tuple(k) for k in keys.values()}
    common = 0
    if len(distinct) > 1:
        first = list(next(iter(distinct)))
        while common < len(first) and all(len(k) > common and k[common] == first[common] for k in distinct):
            common += 1
    return {t: "/".join(k[common:]) or "/".join(k) or "camera" for t, k in keys.items()}


def registered(a: Any, b: Any) -> bool:
    """Two CameraInfo (``CameraModel``: ``width``, ``height``, ``K``, ``frame_id``) of one camera frame:
    the same non-empty ``frame_id``, or the same size and intrinsics."""
    if a is None or b is None:
        return False
    if a.frame_id and a.frame_id == b.frame_id:
        return True
    return bool(
        (a.width, a.height) == (b.width, b.height)
        and np.allclose(np.asarray(a.K), np.asarray(b.K), atol=1e-6)
    )


def same_camera(a: str, b: str, infos: Mapping[str, Any] | None = None) -> bool:
    """Topics ``a`` and ``b`` (images or CameraInfo) are one camera: equal keys, or CameraInfo of each's
    key in ``infos`` (``{camera_info topic: CameraModel}``) registered to one another."""
    if camera_key(a) == camera_key(b):
        return True
    if not infos:
        return False
    ka, kb = camera_key(a), camera_key(b)
    ia = [m for t, m in infos.items() if camera_key(t) == ka]
    ib = [m for t, m in infos.items() if camera_key(t) == kb]
    return any(registered(x, y) for x in ia for y in ib)


@dataclass
class Camera:
    """One camera of a recording: its name and its streams (``{"image": [...], "depth": [...],
    "camera_info": [...]}``, topics sorted)."""

    name: str
    key: str
    streams: dict[str, list[str]] = field(default_factory=dict)


def cameras(images: Mapping[str, bool], infos: Iterable[str]) -> list[Camera]:
    """The cameras of a recording from its image topics (``{topic: looks like depth}``) and its
    CameraInfo topics, one per camera key, sorted by name."""
    topics = list(images) + list(infos)
    names = camera_names(topics)
    out: dict[str, Camera] = {}
    for t in topics:
        cam = out.setdefault(camera_key(t), Camera(names[t], camera_key(t)))
        kind = "camera_info" if t not in images else ("depth" if images[t] else "image")
        cam.streams.setdefault(kind, []).append(t)
    for cam in out.values():
        for v in cam.streams.values():
            v.sort()
    return sorted(out.values(), key=lambda c: c.name)
