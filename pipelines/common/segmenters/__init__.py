"""Segmentation backends for the object-mask stage, chosen by name from :data:`SEGMENTERS`.

- ``default``: graph-based regions (+ depth) refined with GrabCut; no weights (:mod:`.graph`).
- ``fastsam``: FastSAM through ultralytics with a user-supplied weights path (:mod:`.fastsam`).
"""

from __future__ import annotations

from typing import Any

from pipelines.common.registry import Registry
from pipelines.common.segmenters.base import Segmenter, SegmentSet, empty_set

SEGMENTERS: Registry[Segmenter] = Registry("segmenter")


@SEGMENTERS.register("default", help="graph-based regions (+ depth) refined with GrabCut; no weights")
def _default(**kwargs: Any) -> Segmenter:
    from pipelines.common.segmenters.graph import GraphSegmenter

    return GraphSegmenter(**kwargs)


@SEGMENTERS.register("fastsam", help="FastSAM via ultralytics; needs weights=PATH")
def _fastsam(**kwargs: Any) -> Segmenter:
    from pipelines.common.segmenters.fastsam import FastSAMSegmenter

    return FastSAMSegmenter(**kwargs)


__all__ = ["SEGMENTERS", "Segmenter", "SegmentSet", "empty_set"]
