"""The 2D view's drawing: a frame (raw or de-fisheyed) with the pipelines' results drawn onto it with OpenCV.

Pure functions of (frame, results, toggles) -> RGB image; :mod:`app.server.scene.image2d` shows the
result on the image plane. Overlays are listed in :data:`OVERLAYS`; other slices add theirs with
:func:`register_overlay` (a drawer gets the canvas and a :class:`DrawContext` that maps the frame's
pixel coordinates to the displayed image, so boxes stay right in the de-fisheyed view).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from app.server.text import inert_html
from pipelines.common.types import CameraModel, Frame, Keypoints
from pipelines.common.undistort import cached_undistorter

RGB = tuple[int, int, int]


@dataclass(frozen=True)
class OverlaySpec:
    """A toggleable layer of the 2D view; ``color`` (RGB) is its legend swatch."""

    key: str
    label: str
    color: RGB
    default: bool = True
    group: str = "Pose"
    help: str = ""


# Colours chosen to stay apart from each other on skin, table and cup tones.
C_BODY: RGB = (235, 235, 235)
C_RAW_ARM: RGB = (255, 150, 30)
C_CORRECTED_ARM: RGB = (40, 220, 110)
C_POLYGON: RGB = (80, 150, 255)
C_CHEST: RGB = (255, 60, 130)
C_MASK: RGB = (230, 60, 255)
C_KALMAN: RGB = (255, 255, 255)
C_GT: RGB = (215, 255, 0)
C_RECORDED: RGB = (150, 200, 255)
SOURCE_COLORS: dict[str, RGB] = {
    "detector": (240, 70, 70),
    "skeleton": (180, 120, 255),
    "flow": (40, 200, 255),
    "depth": (205, 165, 95),
    "siamese": (255, 110, 190),
}

OVERLAYS: list[OverlaySpec] = [
    OverlaySpec("skeleton", "Skeleton", C_BODY, True, "Pose", "head, torso and hips"),
    OverlaySpec("arms_raw", "Arms (raw keypoints)", C_RAW_ARM, True, "Pose", "the keypoint backend's arms"),
    OverlaySpec(
        "arms_corrected", "Arms (corrected)", C_CORRECTED_ARM, True, "Pose", "after occlusion correction"
    ),
    OverlaySpec("polygon", "Upper-body polygon", C_POLYGON, True, "Pose"),
    OverlaySpec("chest", "Lower-chest point", C_CHEST, True, "Pose"),
    OverlaySpec("mask", "Object mask", C_MASK, True, "Pose", "the refined object mask"),
    OverlaySpec(
        "recorded_keypoints", "Recorded keypoints", C_RECORDED, False, "Recording", "the keypoint topic"
    ),
    *[
        OverlaySpec(
            f"source_{name}",
            f"Tracker: {name}",
            color,
            True,
            "Tracker",
            "dashed: only its motion is fused (features on the outline)" if name == "flow" else "",
        )
        for name, color in SOURCE_COLORS.items()
    ],
    OverlaySpec("kalman", "Kalman box ± 2σ", C_KALMAN, True, "Tracker", "fused box and its uncertainty"),
    OverlaySpec("gt_box", "Ground-truth box", C_GT, True, "Recording", "from the recording's label topic"),
]


@dataclass
class DrawContext:
    """What a drawer needs: the frame, the pipelines' results and the frame-pixel -> display mapping."""

    frame: Frame
    results: dict[str, Any]
    to_display: Callable[[np.ndarray], np.ndarray]  # (N, 2) frame px -> (N, 2) display px
    warp_mask: Callable[[np.ndarray], np.ndarray]  # HxW bool in frame pixels -> display pixels
    scale: float = 1.0  # line widths scale with the image size
    enabled: dict[str, bool] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)  # per-tab data for extension drawers

    def on(self, key: str) -> bool:
        return bool(self.enabled.get(key, False))

    def box_corners(self, box_xywh: np.ndarray | tuple[float, ...]) -> np.ndarray:
        """Display-pixel polygon (32, 2) of a frame-pixel box, 8 points an edge (it bends once de-fisheyed)."""
        x, y, w, h = (float(v) for v in box_xywh)
        # Sample the edges so a de-fisheyed box bends as the image does.
        n = 8
        t = np.linspace(0.0, 1.0, n, endpoint=False)
        top = np.stack([x + t * w, np.full(n, y)], 1)
        right = np.stack([np.full(n, x + w), y + t * h], 1)
        bottom = np.stack([x + w - t * w, np.full(n, y + h)], 1)
        left = np.stack([np.full(n, x), y + h - t * h], 1)
        return self.to_display(np.concatenate([top, right, bottom, left]))


Drawer = Callable[[np.ndarray, DrawContext], None]
_EXTRA: list[tuple[OverlaySpec, Drawer]] = []
_EXTRA_LOCK = threading.Lock()


def register_overlay(spec: OverlaySpec, drawer: Drawer) -> None:
    """Add an overlay (a toggle in the overlays panel and a drawer run after the built-in ones).

    Used by other slices, e.g. the labels panel draws the operator's boxes with it. Registering the
    same key again replaces the drawer.
    """
    with _EXTRA_LOCK:
        for i, (s, _) in enumerate(_EXTRA):
            if s.key == spec.key:
                _EXTRA[i] = (spec, drawer)
                return
        _EXTRA.append((spec, drawer))


def all_overlays() -> list[OverlaySpec]:
    with _EXTRA_LOCK:
        return [*OVERLAYS, *(s for s, _ in _EXTRA)]


def default_toggles() -> dict[str, bool]:
    return {s.key: s.default for s in all_overlays()}


# --------------------------------------------------------------------------------------------------
# Drawing primitives
# --------------------------------------------------------------------------------------------------

LEFT_ARM = ("left_shoulder", "left_elbow", "left_wrist")
RIGHT_ARM = ("right_shoulder", "right_elbow", "right_wrist")
HAND_EDGES = (
    ("left_wrist", "left_index"),
    ("left_wrist", "left_pinky"),
    ("left_wrist", "left_thumb"),
    ("right_wrist", "right_index"),
    ("right_wrist", "right_pinky"),
    ("right_wrist", "right_thumb"),
)
BODY_EDGES = (
    ("left_shoulder", "right_shoulder"),
    ("left_shoulder", "left_hip"),
    ("right_shoulder", "right_hip"),
    ("left_hip", "right_hip"),
    ("left_ear", "left_eye"),
    ("right_ear", "right_eye"),
    ("left_eye", "nose"),
    ("right_eye", "nose"),
    ("mouth_left", "mouth_right"),
)
MIN_CONF = 0.3


def _pt(p: np.ndarray) -> tuple[int, int]:
    return (int(round(float(p[0]))), int(round(float(p[1]))))


def _kp_display(kp: Keypoints, ctx: DrawContext) -> dict[str, np.ndarray]:
    ok = (np.asarray(kp.confidence) >= MIN_CONF) & np.all(np.isfinite(kp.xy), axis=1)
    if not np.any(ok):
        return {}
    xy = ctx.to_display(np.asarray(kp.xy, dtype=np.float64)[ok])
    names = [n for n, k in zip(kp.names, ok, strict=True) if k]
    return {n: p for n, p in zip(names, xy, strict=True) if np.all(np.isfinite(p))}


def _draw_chain(
    canvas: np.ndarray, pts: dict[str, np.ndarray], names: tuple[str, ...], color: RGB, th: int
) -> None:
    for a, b in zip(names[:-1], names[1:], strict=True):
        if a in pts and b in pts:
            cv2.line(canvas, _pt(pts[a]), _pt(pts[b]), color, th, cv2.LINE_AA)
    for n in names:
        if n in pts:
            cv2.circle(canvas, _pt(pts[n]), th + 2, color, -1, cv2.LINE_AA)
            cv2.circle(canvas, _pt(pts[n]), th + 2, (20, 20, 20), 1, cv2.LINE_AA)


def _draw_edges(
    canvas: np.ndarray, pts: dict[str, np.ndarray], edges: tuple[tuple[str, str], ...], color: RGB, th: int
) -> None:
    for a, b in edges:
        if a in pts and b in pts:
            cv2.line(canvas, _pt(pts[a]), _pt(pts[b]), color, th, cv2.LINE_AA)


def _dashed_polyline(canvas: np.ndarray, pts: np.ndarray, color: RGB, th: int, dash: float = 10.0) -> None:
    """A closed polyline drawn in dashes of ``dash`` px with gaps as long (the round caps of a ``th`` px
    line included), by length along the whole line (``box_corners`` samples each edge in 8 pieces, often
    shorter than a dash)."""
    closed = np.concatenate([pts, pts[:1]]).astype(np.float64)
    if not np.all(np.isfinite(closed)):
        return
    seg_len = np.hypot(*(closed[1:] - closed[:-1]).T)
    start = np.concatenate([[0.0], np.cumsum(seg_len)])  # arc length at each vertex
    total = float(start[-1])
    if total < 1e-6:
        return
    for a_s in np.arange(0.0, total, 2 * dash):  # dash k covers [a_s, a_s + dash], less its round caps
        b_s = min(a_s + max(dash - th, 1.0), total)
        # the vertices inside the dash, and its two ends on their segments
        inner = [closed[i] for i in range(len(closed)) if a_s < start[i] < b_s]
        ends = []
        for s_at in (a_s, b_s):
            i = int(np.clip(np.searchsorted(start, s_at, side="right") - 1, 0, len(seg_len) - 1))
            f = 0.0 if seg_len[i] < 1e-9 else (s_at - start[i]) / seg_len[i]
            ends.append(closed[i] + (closed[i + 1] - closed[i]) * min(max(f, 0.0), 1.0))
        piece = np.array([ends[0], *inner, ends[1]])
        cv2.polylines(canvas, [np.round(piece).astype(np.int32)], False, color, th, cv2.LINE_AA)


def _poly(canvas: np.ndarray, pts: np.ndarray, color: RGB, th: int) -> None:
    if not np.all(np.isfinite(pts)):
        return
    cv2.polylines(canvas, [np.round(pts).astype(np.int32)], True, color, th, cv2.LINE_AA)


def _tag(canvas: np.ndarray, text: str, at: np.ndarray, color: RGB, scale: float) -> None:
    """A small filled label with dark text, anchored above ``at`` (top-left of a box)."""
    fs = 0.42 * scale
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)
    x, y = _pt(at)
    y0 = max(y - th - base - 3, 0)
    x = min(max(x, 0), max(canvas.shape[1] - tw - 6, 0))
    cv2.rectangle(canvas, (x, y0), (x + tw + 6, y0 + th + base + 3), color, -1)
    cv2.putText(
        canvas, text, (x + 3, y0 + th + 1), cv2.FONT_HERSHEY_SIMPLEX, fs, (15, 15, 15), 1, cv2.LINE_AA
    )


def _blend(canvas: np.ndarray, layer: np.ndarray, alpha: float) -> None:
    cv2.addWeighted(layer, alpha, canvas, 1.0 - alpha, 0.0, dst=canvas)


def _get(obj: Any, name: str) -> Any:
    if obj is None:
        return None
    if isinstance(obj, dict):
        return obj.get(name)
    return getattr(obj, name, None)


# --------------------------------------------------------------------------------------------------
# The built-in layers
# --------------------------------------------------------------------------------------------------


def _draw_pose(canvas: np.ndarray, ctx: DrawContext) -> None:
    pose = ctx.results.get("pose")
    th = max(int(round(2 * ctx.scale)), 1)
    if pose is None:
        return
    mask = _get(pose, "mask")
    pts: dict[str, np.ndarray]
    if ctx.on("mask") and mask is not None and np.any(mask):
        m = ctx.warp_mask(np.asarray(mask, dtype=bool))
        if m.shape == canvas.shape[:2]:
            layer = canvas.copy()
            layer[m] = C_MASK
            _blend(canvas, layer, 0.38)
            contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(canvas, contours, -1, C_MASK, th, cv2.LINE_AA)
    poly = _get(pose, "upper_body_polygon")
    if ctx.on("polygon") and poly is not None and len(poly) >= 3:
        ppoly = ctx.to_display(np.asarray(poly, dtype=np.float64))
        if np.all(np.isfinite(ppoly)):
            layer = canvas.copy()
            cv2.fillPoly(layer, [np.round(ppoly).astype(np.int32)], C_POLYGON, cv2.LINE_AA)
            _blend(canvas, layer, 0.18)
            _poly(canvas, ppoly, C_POLYGON, th)
    raw = _get(pose, "keypoints_raw")
    corrected = _get(pose, "keypoints_corrected")
    applied = _get(pose, "correction_applied") or {}
    base = corrected if corrected is not None else raw
    if base is not None and ctx.on("skeleton"):
        pts = _kp_display(base, ctx)
        _draw_edges(canvas, pts, BODY_EDGES, C_BODY, th)
        _draw_edges(canvas, pts, HAND_EDGES, C_BODY, max(th - 1, 1))
    if raw is not None and ctx.on("arms_raw"):
        pts = _kp_display(raw, ctx)
        for arm, chain in (("left", LEFT_ARM), ("right", RIGHT_ARM)):
            # Where the arm was corrected, the raw arm is the "before" picture: draw it thinner.
            _draw_chain(canvas, pts, chain, C_RAW_ARM, th if not applied.get(arm) else max(th - 1, 1))
    if corrected is not None and ctx.on("arms_corrected"):
        pts = _kp_display(corrected, ctx)
        for arm, chain in (("left", LEFT_ARM), ("right", RIGHT_ARM)):
            if applied.get(arm) or raw is None:
                _draw_chain(canvas, pts, chain, C_CORRECTED_ARM, th + 1)
    chest = _get(pose, "chest_point_xy")
    if ctx.on("chest") and chest is not None:
        p = ctx.to_display(np.asarray(chest, dtype=np.float64).reshape(1, 2))[0]
        if np.all(np.isfinite(p)):
            r = int(round(6 * ctx.scale))
            cv2.circle(canvas, _pt(p), r + 2, (255, 255, 255), -1, cv2.LINE_AA)
            cv2.circle(canvas, _pt(p), r, C_CHEST, -1, cv2.LINE_AA)


def _draw_recorded_keypoints(canvas: np.ndarray, ctx: DrawContext) -> None:
    kp = ctx.frame.keypoints
    if kp is None or not ctx.on("recorded_keypoints"):
        return
    th = max(int(round(1.5 * ctx.scale)), 1)
    pts = _kp_display(kp, ctx)
    _draw_edges(canvas, pts, BODY_EDGES + HAND_EDGES, C_RECORDED, th)
    _draw_edges(canvas, pts, (("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist")), C_RECORDED, th)
    _draw_edges(
        canvas, pts, (("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist")), C_RECORDED, th
    )
    for p in pts.values():
        cv2.circle(canvas, _pt(p), th + 1, C_RECORDED, -1, cv2.LINE_AA)


def _draw_tracker(canvas: np.ndarray, ctx: DrawContext) -> None:
    tr = ctx.results.get("tracker")
    if tr is None:
        return
    th = max(int(round(2 * ctx.scale)), 1)
    sources = _get(tr, "sources") or {}
    for name, box in dict(sources).items():
        color = SOURCE_COLORS.get(name, (200, 200, 200))
        if box is None or not ctx.on(f"source_{name}"):
            continue
        b = np.asarray(box, dtype=np.float64).reshape(-1)[:4]
        if not np.all(np.isfinite(b)) or b[2] <= 0 or b[3] <= 0:
            continue
        if name == "flow" and _get(tr, "flow_measure") == "motion":  # its box is not fused, its motion is
            _dashed_polyline(canvas, ctx.box_corners(b), color, max(th - 1, 2), 6.0 * ctx.scale)
        else:
            _poly(canvas, ctx.box_corners(b), color, max(th - 1, 1))
    box = _get(tr, "box_xywh")
    if box is not None and ctx.on("kalman"):
        b = np.asarray(box, dtype=np.float64).reshape(-1)[:4]
        if np.all(np.isfinite(b)) and b[2] > 0 and b[3] > 0:
            cov = _get(tr, "box_cov")
            if cov is not None:
                c = np.asarray(cov, dtype=np.float64)
                sig = np.sqrt(np.clip(np.diag(c)[:4], 0.0, None)) if c.ndim == 2 else np.sqrt(np.abs(c[:4]))
                if sig.size == 4 and np.all(np.isfinite(sig)):
                    # The ±2σ band of the box edges (position and size together).
                    gx = 2.0 * (sig[0] + 0.5 * sig[2])
                    gy = 2.0 * (sig[1] + 0.5 * sig[3])
                    outer = (b[0] - gx, b[1] - gy, b[2] + 2 * gx, b[3] + 2 * gy)
                    iw, ih = max(b[2] - 2 * gx, 1.0), max(b[3] - 2 * gy, 1.0)
                    inner = (b[0] + (b[2] - iw) / 2, b[1] + (b[3] - ih) / 2, iw, ih)
                    layer = canvas.copy()
                    cv2.fillPoly(
                        layer, [np.round(ctx.box_corners(outer)).astype(np.int32)], C_KALMAN, cv2.LINE_AA
                    )
                    _blend(canvas, layer, 0.16)
                    _dashed_polyline(canvas, ctx.box_corners(outer), C_KALMAN, 1, 6.0 * ctx.scale)
                    _dashed_polyline(canvas, ctx.box_corners(inner), C_KALMAN, 1, 6.0 * ctx.scale)
            corners = ctx.box_corners(b)
            _poly(canvas, corners, (20, 20, 20), th + 2)
            _poly(canvas, corners, C_KALMAN, th)
            state = _get(tr, "approach_state")
            tag = f"object{'  ' + str(state) if state else ''}"
            dist = _get(tr, "ee_distance_m")
            if state and state != "wait" and isinstance(dist, float):
                tag += f" {dist:.2f} m"
            if _get(tr, "flow_measure") == "motion":
                tag += "  flow: motion"  # its (dashed) box lies under this one
            _tag(canvas, tag, corners[0], C_KALMAN, ctx.scale)


def _draw_gt(canvas: np.ndarray, ctx: DrawContext) -> None:
    if not ctx.on("gt_box"):
        return
    gt = ctx.frame.extras.get("gt_box") if ctx.frame.extras else None
    if not isinstance(gt, dict) or gt.get("absent") or gt.get("box_xywh") is None:
        return
    b = np.asarray(gt["box_xywh"], dtype=np.float64).reshape(-1)[:4]
    if not np.all(np.isfinite(b)) or b[2] <= 0 or b[3] <= 0:
        return
    # 2 px at least: a 1 px dashed line does not survive the JPEG the browser gets (chroma subsampling)
    th = max(int(round(2 * ctx.scale)), 2)
    corners = ctx.box_corners(b)
    _dashed_polyline(canvas, corners, C_GT, th, 9.0 * ctx.scale)
    cover = gt.get("cover")
    label = "GT" if cover in (None, 8) else f"GT {cover}/8 visible"
    # below the box's bottom-left corner, clear of the tracker's tag above the box
    bottom_left = ctx.to_display(np.array([[b[0], b[1] + b[3]]], dtype=np.float64))[0]
    _tag(canvas, label, bottom_left + np.array([0.0, 20.0 * ctx.scale]), C_GT, ctx.scale)


BUILTIN_DRAWERS: tuple[Drawer, ...] = (_draw_pose, _draw_recorded_keypoints, _draw_tracker, _draw_gt)


# --------------------------------------------------------------------------------------------------
# Frame -> displayed image
# --------------------------------------------------------------------------------------------------


def identity_mapping(uv: np.ndarray) -> np.ndarray:
    """The mapping of an image shown as recorded: pixels stay where they are."""
    return np.asarray(uv, dtype=np.float64)


@dataclass
class DisplayImage:
    """A rendered 2D view: the image, the camera it is in, and the frame-pixel <-> display mapping."""

    image: np.ndarray
    camera: CameraModel | None
    to_display: Callable[[np.ndarray], np.ndarray]
    to_frame: Callable[[np.ndarray], np.ndarray]
    undistorted: bool


def display_geometry(frame: Frame, undistort: bool) -> DisplayImage | None:
    """The undistorted (or raw) colour image of ``frame`` and its pixel mappings; ``None`` without colour."""
    if frame.color is None:
        return None
    image = frame.color
    cam = frame.camera
    if undistort and cam is not None and cam.distortion_model not in ("none", ""):
        und = cached_undistorter(cam)
        if image.shape[:2] == (cam.height, cam.width):
            return DisplayImage(und(image), und.camera_out, und.undistort_points, und.distort_points, True)
    return DisplayImage(image, cam, identity_mapping, identity_mapping, False)


def render_2d(
    frame: Frame,
    results: dict[str, Any],
    enabled: dict[str, bool],
    *,
    undistort: bool = False,
    extras: dict[str, Any] | None = None,
) -> DisplayImage | None:
    """Draw every enabled overlay onto the (raw or de-fisheyed) colour image of ``frame``.

    ``results`` maps a pipeline name (``"pose"``, ``"tracker"``) to its result for this frame.
    Returns ``None`` when the frame has no colour image.
    """
    disp = display_geometry(frame, undistort)
    if disp is None:
        return None
    any_on = any(enabled.values())
    if not any_on:
        return disp
    canvas = np.ascontiguousarray(disp.image).copy()
    if disp.undistorted:
        und = cached_undistorter(frame.camera)  # type: ignore[arg-type]

        def warp_mask(m: np.ndarray) -> np.ndarray:
            return und(m) if m.shape == (und.camera.height, und.camera.width) else m
    else:

        def warp_mask(m: np.ndarray) -> np.ndarray:
            return m

    scale = max(canvas.shape[0] / 480.0, 0.6)
    ctx = DrawContext(frame, results, disp.to_display, warp_mask, scale, enabled, extras or {})
    for drawer in BUILTIN_DRAWERS:
        drawer(canvas, ctx)
    with _EXTRA_LOCK:
        extra = list(_EXTRA)
    for spec, drawer in extra:
        if ctx.on(spec.key):
            drawer(canvas, ctx)
    disp.image = canvas
    return disp


def legend_html(enabled: dict[str, bool], present: set[str] | None = None) -> str:
    """The legend of the enabled overlays as HTML swatches (dimmed where nothing is drawn this frame)."""
    rows = []
    for spec in all_overlays():
        if not enabled.get(spec.key):
            continue
        r, g, b = (int(c) for c in spec.color)
        dim = present is not None and spec.key not in present
        style = "opacity:0.45;" if dim else ""
        rows.append(
            f'<div style="display:flex;align-items:center;gap:6px;margin:1px 0;font-size:12px;{style}">'
            f'<span style="display:inline-block;width:14px;height:4px;border-radius:2px;'
            f'background:rgb({r},{g},{b});box-shadow:0 0 0 1px rgba(0,0,0,0.35)"></span>{inert_html(spec.label)}</div>'
        )
    if not rows:
        return '<div style="font-size:12px;opacity:0.6">No overlays enabled.</div>'
    return "".join(rows)


def present_overlays(frame: Frame, results: dict[str, Any]) -> set[str]:
    """Which overlay keys have something to draw on this frame (for the legend)."""
    out: set[str] = set()
    pose = results.get("pose")
    if pose is not None:
        if _get(pose, "keypoints_raw") is not None or _get(pose, "keypoints_corrected") is not None:
            out |= {"skeleton", "arms_raw"}
        if any((_get(pose, "correction_applied") or {}).values()):
            out.add("arms_corrected")
        if _get(pose, "upper_body_polygon") is not None:
            out.add("polygon")
        if _get(pose, "chest_point_xy") is not None:
            out.add("chest")
        m = _get(pose, "mask")
        if m is not None and np.any(m):
            out.add("mask")
    tr = results.get("tracker")
    if tr is not None:
        for name, box in dict(_get(tr, "sources") or {}).items():
            if box is not None:
                out.add(f"source_{name}")
        if _get(tr, "box_xywh") is not None:
            out.add("kalman")
    if frame.keypoints is not None:
        out.add("recorded_keypoints")
    gt = frame.extras.get("gt_box") if frame.extras else None
    if isinstance(gt, dict) and not gt.get("absent"):
        out.add("gt_box")
    with _EXTRA_LOCK:
        out |= {s.key for s, _ in _EXTRA}
    return out
