"""The ``labels`` overlay of the 2D view: the operator's boxes drawn into the frame.

Pure drawing: the boxes come in as :class:`LabelBox` values (the Labels panel's tab collects them from
the label store, :meth:`app.server.panels.label_tab.LabelTab.overlay_boxes`), and are drawn through the
:class:`~app.server.scene.drawers.DrawContext`, so they bend with the de-fisheyed image and stay in
screenshots.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from app.server.scene.drawers import RGB, DrawContext, OverlaySpec

C_KEY: RGB = (40, 230, 90)  # an operator's keyframe
C_INTERP: RGB = (250, 220, 40)  # interpolated between keys
C_MACHINE: RGB = (255, 140, 0)  # propagated, not yet accepted
C_OTHER: RGB = (150, 150, 150)  # other tracks
C_RUBBER: RGB = (255, 255, 255)

LABELS_OVERLAY = OverlaySpec(
    "labels",
    "Labels (operator boxes)",
    C_KEY,
    True,
    "Labels",
    "keyframes green, interpolated yellow, machine-made orange",
)


@dataclass(frozen=True)
class LabelBox:
    """One track's box on the frame being drawn (frame pixels, ``x, y, w, h``)."""

    box_xywh: tuple[float, float, float, float]
    track_id: int
    current: bool  # the tab's selected track (drawn thicker, in its state's colour)
    keyframe: bool
    machine: bool
    cover: int  # visible eighths


def label_color(box: LabelBox) -> RGB:
    """Machine-made orange, keyframe green, interpolated yellow; other tracks grey."""
    if not box.current:
        return C_OTHER
    return C_MACHINE if box.machine else (C_KEY if box.keyframe else C_INTERP)


def label_tag(box: LabelBox) -> str:
    tag = f"#{box.track_id}{' key' if box.keyframe else ''}{' machine' if box.machine else ''}"
    return tag + (f" {box.cover}/8" if box.cover < 8 else "")


def draw_label_boxes(
    canvas: np.ndarray,
    ctx: DrawContext,
    boxes: Sequence[LabelBox],
    rubber_xywh: tuple[float, float, float, float] | None = None,
) -> None:
    """Every box with a dark outline and its caption, then the rubber band of a box being drawn."""
    scale = float(ctx.scale)
    th = max(int(round(2 * scale)), 1)
    for box in boxes:
        color = label_color(box)
        pts = np.round(ctx.box_corners(np.asarray(box.box_xywh, dtype=np.float64))).astype(np.int32)
        width = th + 1 if box.current else th
        cv2.polylines(canvas, [pts], True, (20, 20, 20), width + 2, cv2.LINE_AA)
        cv2.polylines(canvas, [pts], True, color, width, cv2.LINE_AA)
        # under the box's bottom-left corner: the pipelines caption their boxes above the top edge,
        # and a tracker's box on a labelled object sits where this one does
        bottom_left = pts[3 * len(pts) // 4]
        cv2.putText(
            canvas,
            label_tag(box),
            (int(bottom_left[0]) + 3, min(int(bottom_left[1]) + int(14 * scale), canvas.shape[0] - 3)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45 * scale,
            color,
            1,
            cv2.LINE_AA,
        )
    if rubber_xywh is not None:
        pts = np.round(ctx.box_corners(np.asarray(rubber_xywh, dtype=np.float64))).astype(np.int32)
        cv2.polylines(canvas, [pts], True, C_RUBBER, th, cv2.LINE_AA)
