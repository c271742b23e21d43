"""Branch 2 of the occlusion paper (section III-B): the refined mask of the held object.

1. the upper-body polygon P and its binary mask M (pixels inside P are 1);
2. the lower-chest point L, eq. (11): midpoint of one shoulder and the opposite arm's elbow;
3. candidate segments from a segmenter; those overlapping the person significantly are discarded, and
   the nearest remaining segment to L is the object. FastSAM (the paper's segmenter) returns the person
   as one segment, which IoU with the polygon catches. A weights-free segmenter over-segments the
   person into pieces (shirt folds, hands), and a held object lies inside the polygon too, so a piece is
   also person-like when it lies mostly inside the person region (polygon, arm capsules, an optional
   person mask such as mediapipe's) *and* has the person's colour (clothing sampled just below the
   shoulders, skin around the nose). mediapipe's mask alone is not enough: it includes held objects;
4. the chosen mask is dilated by a border, cropped to its bounding box and resized.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipelines.common.segmenters.base import SegmentSet

#: Vertex order of the upper-body polygon P (its convex hull is filled).
UPPER_BODY_KEYPOINTS: tuple[str, ...] = (
    "left_shoulder",
    "left_elbow",
    "left_hip",
    "right_hip",
    "right_elbow",
    "right_shoulder",
)


def upper_body_polygon(points: dict[str, np.ndarray]) -> np.ndarray:
    """The polygon P: convex hull of shoulders, elbows and hips, ``(K, 2)`` float pixels (K <= 6)."""
    pts = np.array([points[n] for n in UPPER_BODY_KEYPOINTS if n in points], dtype=np.float32)
    hull = cv2.convexHull(pts.reshape(-1, 1, 2))
    return hull.reshape(-1, 2).astype(np.float64)


def polygon_mask(polygon_xy: np.ndarray, shape: tuple[int, int], scale: float = 1.0) -> np.ndarray:
    """M(x, y) = 1 inside P, else 0: ``shape`` bool, polygon given in image pixels times ``scale``."""
    m = np.zeros(shape, np.uint8)
    if polygon_xy is not None and len(polygon_xy) >= 3:
        cv2.fillPoly(m, [np.round(np.asarray(polygon_xy) * scale).astype(np.int32).reshape(-1, 1, 2)], (1,))
    return m.astype(bool)


def limbs_mask(
    points: dict[str, np.ndarray], shape: tuple[int, int], scale: float = 1.0, width_frac: float = 0.22
) -> np.ndarray:
    """Arm capsules (shoulder-elbow-wrist lines, thickness ``width_frac`` x shoulder width) as a bool mask."""
    m = np.zeros(shape, np.uint8)
    sw = float(np.linalg.norm(np.asarray(points["left_shoulder"]) - np.asarray(points["right_shoulder"])))
    thick = max(1, int(round(width_frac * sw * scale)))
    for side in ("left", "right"):
        chain = [points.get(f"{side}_{j}") for j in ("shoulder", "elbow", "wrist")]
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            if a is None or b is None:
                continue
            pa = (int(round(float(a[0]) * scale)), int(round(float(a[1]) * scale)))
            pb = (int(round(float(b[0]) * scale)), int(round(float(b[1]) * scale)))
            cv2.line(m, pa, pb, (1,), thick)
    return m.astype(bool)


def lower_chest_point(points: dict[str, np.ndarray], side: str = "mean") -> np.ndarray:
    """Eq. (11): ``L = ((x1 + x2) / 2, (y1 + y2) / 2)`` of a shoulder and the opposite elbow.

    ``side="left"``: left shoulder with right elbow; ``"right"``: right shoulder with left elbow;
    ``"mean"``: the mean of the two (symmetric, less sensitive to one noisy elbow).
    """

    def eq11(shoulder: str, elbow: str) -> np.ndarray:
        p1, p2 = np.asarray(points[shoulder], float), np.asarray(points[elbow], float)
        return np.array([(p1[0] + p2[0]) / 2.0, (p1[1] + p2[1]) / 2.0])

    if side == "left":
        return eq11("left_shoulder", "right_elbow")
    if side == "right":
        return eq11("right_shoulder", "left_elbow")
    if side == "mean":
        return (eq11("left_shoulder", "right_elbow") + eq11("right_shoulder", "left_elbow")) / 2.0
    raise ValueError(f"lower_chest_point side must be left, right or mean, got {side!r}")


def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """CIE Lab (L 0..100, a/b about -128..127) of a uint8 RGB image, float32."""
    return np.asarray(cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2LAB))


def person_colors(image_lab: np.ndarray, points: dict[str, np.ndarray], scale: float = 1.0) -> np.ndarray:
    """``(K, 3)`` Lab colours of the person: clothing just below the shoulders, skin around the nose.

    The clothing patch is the band from the shoulder line down 30% of the way to the hips, inset 20%
    from each shoulder (a held object rarely covers it); the skin patch is a disk of 8% of the shoulder
    width at the nose, when there is a nose keypoint. ``points`` are image pixels; ``image_lab`` is at
    ``scale``.
    """
    h, w = image_lab.shape[:2]
    ls, rs = np.asarray(points["left_shoulder"]) * scale, np.asarray(points["right_shoulder"]) * scale
    lh = np.asarray(points.get("left_hip", points["left_shoulder"])) * scale
    rh = np.asarray(points.get("right_hip", points["right_shoulder"])) * scale
    a, b = ls + 0.2 * (rs - ls), rs + 0.2 * (ls - rs)
    c, d = b + 0.3 * (rh - rs), a + 0.3 * (lh - ls)
    band = np.zeros((h, w), np.uint8)
    cv2.fillPoly(band, [np.round(np.array([a, b, c, d])).astype(np.int32).reshape(-1, 1, 2)], (1,))
    out = []
    if band.any():
        out.append(np.median(image_lab[band.astype(bool)], axis=0))
    nose = points.get("nose")
    if nose is not None:
        sw = float(np.linalg.norm(ls - rs))
        disk = np.zeros((h, w), np.uint8)
        n = np.asarray(nose) * scale
        cv2.circle(disk, (int(round(n[0])), int(round(n[1]))), max(1, int(round(0.08 * sw))), (1,), -1)
        if disk.any():
            out.append(np.median(image_lab[disk.astype(bool)], axis=0))
    return np.array(out, np.float32).reshape(-1, 3)


def head_mask(points: dict[str, np.ndarray], shape: tuple[int, int], scale: float = 1.0) -> np.ndarray:
    """A disk of 0.45 shoulder widths around the nose (when there is one): face and hair."""
    m = np.zeros(shape, np.uint8)
    nose = points.get("nose")
    if nose is not None:
        sw = float(np.linalg.norm(np.asarray(points["left_shoulder"]) - np.asarray(points["right_shoulder"])))
        c = (int(round(float(nose[0]) * scale)), int(round(float(nose[1]) * scale)))
        cv2.circle(m, c, max(1, int(round(0.45 * sw * scale))), (1,), -1)
    return m.astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = float(np.count_nonzero(a & b))
    union = float(np.count_nonzero(a | b))
    return inter / union if union > 0 else 0.0


@dataclass(frozen=True)
class Selection:
    """Which candidate became the object mask, and why the others were dropped."""

    index: int | None
    distance_px: float
    discarded_person: tuple[int, ...]
    n_candidates: int


def select_object_segment(
    segments: SegmentSet,
    *,
    chest_xy: np.ndarray,
    torso_mask: np.ndarray,
    limb_mask: np.ndarray | None = None,
    person_mask: np.ndarray | None = None,
    image_lab: np.ndarray | None = None,
    person_lab: np.ndarray | None = None,
    max_iou: float = 0.5,
    max_person_share: float = 0.6,
    max_color_distance: float = 14.0,
    head_mask: np.ndarray | None = None,
    min_area_px: float = 0.0,
    wrists_xy: np.ndarray | None = None,
    max_wrist_distance_px: float = float("inf"),
) -> Selection:
    """III-B.3: drop person-like segments, return the one nearest to the lower-chest point.

    ``torso_mask``, ``limb_mask``, ``person_mask`` and ``image_lab`` are at ``segments.shape``;
    ``chest_xy`` is in image pixels. A segment is person-like when its IoU with the torso polygon or the
    arm capsules exceeds ``max_iou``, or when more than ``max_person_share`` of it lies inside the person
    region (torso | limbs | person mask) and its mean Lab colour is within ``max_color_distance`` of one
    of ``person_lab``. Without colours, the share inside ``person_mask`` alone decides. Distance is from L to the segment's
    nearest pixel (0 when L is inside it); ties go to the nearer centroid. Segments mostly inside
    ``head_mask`` (face, hair) are person-like too, and segments smaller than ``min_area_px`` (image
    pixels) are not candidates: a held object is not a badge or a button. With ``wrists_xy`` (``(K, 2)``
    image pixels), segments within ``max_wrist_distance_px`` of a wrist (the object is held) are ranked
    first; the others only when no segment is that close.
    """
    l_xy = np.asarray(chest_xy, float) * segments.scale
    region = torso_mask.copy()
    if limb_mask is not None:
        region |= limb_mask
    if person_mask is not None:
        region |= person_mask
    use_color = image_lab is not None and person_lab is not None and len(person_lab) > 0
    discarded: list[int] = []
    best: tuple[float, float, float, int] | None = None
    min_area = min_area_px * segments.scale**2
    for i, seg in enumerate(segments.masks):
        area = np.count_nonzero(seg)
        if area == 0 or area < min_area:
            continue
        person_like = iou(seg, torso_mask) > max_iou
        if head_mask is not None and not person_like:
            person_like = np.count_nonzero(seg & head_mask) / area > max_person_share
        if limb_mask is not None and not person_like:
            person_like = iou(seg, limb_mask) > max_iou
        if not person_like and use_color and np.count_nonzero(seg & region) / area > max_person_share:
            assert image_lab is not None and person_lab is not None
            mean = image_lab[seg].mean(axis=0)
            person_like = float(np.linalg.norm(person_lab - mean, axis=1).min()) < max_color_distance
        elif not person_like and person_mask is not None:
            person_like = np.count_nonzero(seg & person_mask) / area > max_person_share
        if person_like:
            discarded.append(i)
            continue
        ys, xs = np.nonzero(seg)
        d2 = (xs - l_xy[0]) ** 2 + (ys - l_xy[1]) ** 2
        dmin = float(np.sqrt(d2.min()))
        dc = float(np.hypot(xs.mean() - l_xy[0], ys.mean() - l_xy[1]))
        far = 0.0
        if wrists_xy is not None and len(wrists_xy):
            w_xy = np.asarray(wrists_xy, float) * segments.scale
            dw = min(float(np.sqrt(((xs - wx) ** 2 + (ys - wy) ** 2).min())) for wx, wy in w_xy)
            far = 0.0 if dw <= max_wrist_distance_px * segments.scale else 1.0
        key = (far, dmin, dc, i)
        if best is None or key < best:
            best = key
    if best is None:
        return Selection(None, float("inf"), tuple(discarded), len(segments))
    return Selection(best[3], best[1] / segments.scale, tuple(discarded), len(segments))


def upsample_mask(mask: np.ndarray, image_shape: tuple[int, int]) -> np.ndarray:
    """A working-resolution bool mask at image resolution (linear, thresholded: smooth edges)."""
    h, w = image_shape
    if mask.shape == (h, w):
        return mask.astype(bool)
    return cv2.resize(mask.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) > 0.5


@dataclass(frozen=True)
class FinalMask:
    """III-B.4 output: the ``size x size`` float crop and its box in image pixels."""

    crop: np.ndarray
    box_xywh: np.ndarray
    mask: np.ndarray


def finalize_mask(mask: np.ndarray, *, border_px: int = 5, size: int = 48) -> FinalMask | None:
    """Dilate ``mask`` by ``border_px``, crop to the non-zero bounding box, resize to ``size x size``.

    Returns ``None`` for an empty mask. ``crop`` is float32 in 0..1.
    """
    m: np.ndarray = mask.astype(np.uint8)
    if border_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * border_px + 1, 2 * border_px + 1))
        m = cv2.dilate(m, k)
    x, y, w, h = cv2.boundingRect(m)
    if w == 0 or h == 0:
        return None
    crop = cv2.resize(m[y : y + h, x : x + w].astype(np.float32), (size, size), interpolation=cv2.INTER_AREA)
    return FinalMask(crop.astype(np.float32), np.array([x, y, w, h], np.float64), m.astype(bool))


# --------------------------------------------------------------------------------------------------
# The object from what a real scene offers: the holding hand, the person's silhouette, the tracker's
# box, depth. Each cue is optional; the hand or the box is needed to say where the object is.
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ObjectCues:
    """What is known about the held object in one image (all pixels of that image).

    ``hands``: ``(21, 2)`` landmark arrays of the hands found; ``person``: the silhouette (HxW float
    0..1); ``box_xywh``: the tracker's box; ``depth_m``: HxW metres (0 / NaN: unknown).
    """

    hands: tuple[np.ndarray, ...] = ()
    person: np.ndarray | None = None
    box_xywh: np.ndarray | None = None
    depth_m: np.ndarray | None = None


def _hull(xy: np.ndarray, shape: tuple[int, int], offset: np.ndarray, scale: float) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    pts = np.round((np.asarray(xy, float) - offset) * scale).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillConvexPoly(m, cv2.convexHull(pts), (1,))
    return m.astype(bool)


def _disk(shape: tuple[int, int], centre: np.ndarray, radius: float) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    cv2.circle(m, (int(round(centre[0])), int(round(centre[1]))), max(1, int(round(radius))), (1,), -1)
    return m.astype(bool)


def _dilate(m: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return m
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return cv2.dilate(m.astype(np.uint8), k).astype(bool)


def grasp_point(hand_xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Where a hand's object is, and the hand's length in pixels.

    The point lies beyond the middle of the fingers (mean of the four finger knuckles and the thumb and
    index tips), half a hand length from the wrist's side: a held cup sits in the curl of the fingers.
    """
    xy = np.asarray(hand_xy, float)
    length = float(max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1]), 1.0))
    fingers = xy[[4, 5, 8, 9, 13, 17]].mean(axis=0)
    d = fingers - xy[0]
    n = float(np.linalg.norm(d))
    u = d / n if n > 0 else np.array([0.0, 0.0])
    return fingers + 0.25 * length * u, length


def object_from_cues(
    rgb: np.ndarray,
    cues: ObjectCues,
    *,
    reach: float = 2.0,
    work_px: int = 160,
    depth_tolerance_m: float = 0.15,
    iterations: int = 4,
    min_box_share: float = 0.5,
) -> np.ndarray | None:
    """The held object's mask (HxW bool, pixels of ``rgb``), or ``None`` when the cues say nothing.

    With the tracker's box, the object is sought in the box; else next to the hand nearest the box, or
    next to each hand (the one whose object is largest is kept). Inside a window (the box grown by a
    quarter, or the hand grown by ``reach`` hand lengths), GrabCut separates the object by colour from
    seeds: the hand itself, the person's silhouette away from the hand and the window's border are
    background; the grasp point (:func:`grasp_point`) and the box's inside are probable object. With
    depth, pixels farther than ``depth_tolerance_m`` from the hand's (or the box's) depth are background.
    The connected part of the result that touches the grasp point or fills most of the box is the object;
    with a box, when that part is under half of the box (less the hand and the person), colour did not
    separate the object (a clear or translucent cup) and the box less the hand and the person is the mask.
    """
    h, w = rgb.shape[:2]
    best: tuple[float, np.ndarray] | None = None
    box = None if cues.box_xywh is None else np.asarray(cues.box_xywh, float)
    hands = list(cues.hands)
    if box is not None and hands:
        c = box[:2] + box[2:] / 2
        hands = [min(hands, key=lambda hx: float(np.linalg.norm(grasp_point(hx)[0] - c)))]
    tries: list[np.ndarray | None] = list(hands) if hands else ([None] if box is not None else [])
    for hand in tries:
        m = _object_near(rgb, hand, box, cues, reach, work_px, depth_tolerance_m, iterations, min_box_share)
        if m is None:
            continue
        area = float(np.count_nonzero(m))
        if best is None or area > best[0]:
            best = (area, m)
    if best is None:
        return None
    out = np.zeros((h, w), bool)
    out |= best[1]
    return out


def _unlike_border(rgb: np.ndarray, min_distance: float, k: int = 6) -> np.ndarray:
    """Pixels whose Lab colour is farther than ``min_distance`` from every one of ``k`` colours of the
    image's border (k-means over the border pixels)."""
    lab = rgb_to_lab(rgb)
    ring = np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]).astype(np.float32)
    k = int(min(k, len(ring)))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
    cv2.setRNGSeed(0)  # k-means draws from OpenCV's per-thread generator: seed it, the result is the image's
    _, _, centres = cv2.kmeans(ring, k, None, crit, 2, cv2.KMEANS_PP_CENTERS)  # type: ignore[call-overload]
    d = np.linalg.norm(lab[:, :, None, :] - np.asarray(centres)[None, None], axis=-1).min(axis=-1)
    return np.asarray(d > min_distance)


def _window_around(
    hand: np.ndarray | None, box: np.ndarray | None, reach: float, size: tuple[int, int]
) -> tuple[int, int, int, int] | None:
    """The window ``(x0, y0, x1, y1)`` the object is sought in: the box grown by a quarter (and the hand),
    else the hand and its grasp point grown by ``reach`` hand lengths; None when under 8 px."""
    h, w = size
    if box is not None:
        g = 0.25 * box[2:]
        lo, hi = box[:2] - g, box[:2] + box[2:] + g
        if hand is not None:
            lo, hi = np.minimum(lo, hand.min(axis=0)), np.maximum(hi, hand.max(axis=0))
    else:
        assert hand is not None
        gp, length = grasp_point(hand)
        lo = np.minimum(hand.min(axis=0), gp) - reach * length
        hi = np.maximum(hand.max(axis=0), gp) + reach * length
    x0, y0 = int(max(0, np.floor(lo[0]))), int(max(0, np.floor(lo[1])))
    x1, y1 = int(min(w, np.ceil(hi[0]))), int(min(h, np.ceil(hi[1])))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    return x0, y0, x1, y1


def _part_at(fg: np.ndarray, anchor: np.ndarray) -> np.ndarray | None:
    """The connected part of the (opened) foreground that touches ``anchor`` most; None when none does."""
    fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    n, lab, _stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    if n < 2:
        return None
    scores = [np.count_nonzero((lab == k) & _dilate(anchor, 2)) for k in range(1, n)]
    k = 1 + int(np.argmax(scores))
    return (lab == k).astype(np.float32) if scores[k - 1] > 0 else None


def _depth_gate(gc: np.ndarray, depth_m: np.ndarray, hand_m: np.ndarray | None, depth_tol: float) -> None:
    """Pixels whose depth is more than ``depth_tol`` from the hand's (else the probable object's) median
    depth are background in the GrabCut labels ``gc`` (``depth_m``: the window's depth, resized here)."""
    sh, sw = gc.shape
    d = cv2.resize(depth_m.astype(np.float32), (sw, sh), interpolation=cv2.INTER_NEAREST)
    valid = np.isfinite(d) & (d > 0)
    ref_region = hand_m if hand_m is not None and (hand_m & valid).any() else (gc == cv2.GC_PR_FGD)
    if (ref_region & valid).any():
        ref = float(np.median(d[ref_region & valid]))
        gc[valid & (np.abs(d - ref) > depth_tol)] = cv2.GC_BGD


def _object_near(
    rgb: np.ndarray,
    hand: np.ndarray | None,
    box: np.ndarray | None,
    cues: ObjectCues,
    reach: float,
    work_px: int,
    depth_tol: float,
    iterations: int,
    min_box_share: float = 0.5,
    min_color_distance: float = 18.0,
) -> np.ndarray | None:
    h, w = rgb.shape[:2]
    window = _window_around(hand, box, reach, (h, w))
    if window is None:
        return None
    x0, y0, x1, y1 = window
    scale = min(1.0, work_px / max(x1 - x0, y1 - y0))
    sw, sh = max(8, int(round((x1 - x0) * scale))), max(8, int(round((y1 - y0) * scale)))
    shape = (sh, sw)
    off = np.array([x0, y0], float)
    win = cv2.resize(np.ascontiguousarray(rgb[y0:y1, x0:x1]), (sw, sh), interpolation=cv2.INTER_AREA)
    gc = np.full(shape, cv2.GC_PR_BGD, np.uint8)
    person = None
    if cues.person is not None and cues.person.shape == (h, w):
        person = cv2.resize(cues.person[y0:y1, x0:x1], (sw, sh), interpolation=cv2.INTER_LINEAR) > 0.5
    hand_m = None
    seed = np.zeros(shape, bool)
    if hand is not None:
        gp, length = grasp_point(hand)
        hand_m = _hull(hand, shape, off, scale)
        near_hand = _dilate(hand_m, int(round(0.5 * length * scale)))
        seed = near_hand & ~hand_m
        if person is not None:
            seed &= ~person
            gc[person & ~near_hand] = cv2.GC_BGD
    elif person is not None:
        gc[person] = cv2.GC_BGD
    if box is not None:
        bx0, by0 = np.round((box[:2] - off) * scale).astype(int)
        bx1, by1 = np.round((box[:2] + box[2:] - off) * scale).astype(int)
        inside = np.zeros(shape, bool)
        inside[max(0, by0) : max(0, by1), max(0, bx0) : max(0, bx1)] = True
        gc[~inside] = cv2.GC_BGD
        gc[inside] = cv2.GC_PR_FGD
        # the silhouette inside the box is the hand or the arm, probably -- unless it covers most of the
        # box: an object held in front of the body is inside the person's silhouette
        if person is not None and np.count_nonzero(inside & person) < 0.5 * np.count_nonzero(inside):
            gc[inside & person] = cv2.GC_PR_BGD
        seed = seed & inside
    if box is None and seed.any():
        # next to the hand, the object is what does not look like the window's border (wall, table)
        seed &= _unlike_border(win, min_color_distance)
    gc[seed] = cv2.GC_PR_FGD
    if hand_m is not None:
        gc[hand_m] = cv2.GC_BGD
    gc[0, :] = gc[-1, :] = cv2.GC_BGD
    gc[:, 0] = gc[:, -1] = cv2.GC_BGD
    if cues.depth_m is not None and cues.depth_m.shape == (h, w):
        _depth_gate(gc, cues.depth_m[y0:y1, x0:x1], hand_m, depth_tol)
    fg_seeds = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    if not fg_seeds.any() or not ((gc == cv2.GC_BGD) | (gc == cv2.GC_PR_BGD)).any():
        return None
    # the box less the hand and the person: the object when colour cannot separate it, i.e. when GrabCut
    # keeps less than half of it (a clear cup; a translucent one, whose rim stands out above the fingers
    # while its body takes the colour of the wall behind it)
    in_box = fg_seeds.copy() if box is not None else None
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    try:
        cv2.setRNGSeed(0)  # GrabCut's colour models start from k-means: the same image, the same mask
        cv2.grabCut(win, gc, (0, 0, 0, 0), bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    except cv2.error:
        gc[:] = cv2.GC_BGD
    fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    if hand_m is not None:
        fg &= ~hand_m
    part = _part_at(fg, seed if seed.any() else fg_seeds)
    if in_box is not None and (part is None or part.sum() < min_box_share * np.count_nonzero(in_box)):
        part = in_box.astype(np.float32)
    if part is None:
        return None
    full = np.zeros((h, w), bool)
    full[y0:y1, x0:x1] = cv2.resize(part, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR) > 0.5
    return full
