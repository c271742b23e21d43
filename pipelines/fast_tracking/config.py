"""The fast tracker's settings, :class:`TrackerConfig`, and the named choices of its fields.

Every field has a one-line description; docs/tracker.md ("Where this departs from the paper") explains
the fields whose defaults depart from the paper, and docs/experiments/tracker-choices.md has the runs
that chose them.

Ablations (``TrackerConfig.ablation``), as in the paper's Table 2: ``siamese`` (THOR-f: Siamese only),
``siamese_flow`` (THOR-fo), ``full`` (THOR-fod, ours; alias ``siamese_flow_depth``), ``compensated`` (all
sources, delay compensation without noise adaptation) and ``simple`` (all sources, no compensation, no
adaptation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pipelines.common.errors import HandoverStudioError
from pipelines.fast_tracking.flow import MIN_GOOD_FLOOR, MOTIONS
from pipelines.fast_tracking.siamese import WORKER_MODES

ABLATIONS: tuple[str, ...] = (
    "full",
    "siamese",
    "siamese_flow",
    "siamese_flow_depth",
    "compensated",
    "simple",
)
FLOW_MEASURES: tuple[str, ...] = ("auto", "box", "motion")
SIZE_DISTANCES: tuple[str, ...] = ("box", "segment")
DEPTH_SEGMENTS: tuple[str, ...] = ("parts", "best")


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of the fast tracker (defaults: the full method, NanoTrack, a real worker thread)."""

    matcher: str = "nanotrack-thor"
    """Siamese matcher (``MATCHERS``): ``nanotrack-thor`` (one shared search), ``nanotrack`` or ``ncc``."""
    matcher_options: tuple[tuple[str, Any], ...] = ()
    """The matcher's keyword arguments as (name, value) pairs, e.g. ``(("size_lr", 1.0),)``."""
    ablation: str = "full"
    """Which sources and filter parts run (``ABLATIONS``, the module docstring)."""
    box_in_image: bool = True
    """Report the filter box's part inside the image (the filter keeps the whole box); False: all of it."""
    alpha: float = 0.7
    """Fading factor of the measurement-noise adaptation (eq. 7)."""
    beta: float = 0.8
    """Forgetting factor of the process-noise adaptation (eqs. 8-10)."""
    siamese_mode: str = "thread"
    """``thread`` (asynchronous worker, as on the robot) or ``lockstep`` (deterministic replay)."""
    siamese_period: int = 3
    """Lockstep: one Siamese frame every ``siamese_period`` frames, delivered that many frames late."""
    siamese_phase: int = 0
    """Lockstep: the Siamese's first frame after a start comes this many frames later than the period
    says (which frames it sees; a real worker's timing shifts them). ``bench-tracking --real --phases``
    averages over them."""
    stm_size: int = 2
    """THOR's short-term memory: templates kept (FIFO)."""
    ltm_size: int = 2
    """THOR's long-term memory: templates kept (the first and the most diverse)."""
    stm_update_every: int = 2
    """A confident Siamese box enters the short-term memory on every this-many-th update."""
    thor_iou_threshold: float = 0.5
    """The short-term memory's box is used when it overlaps the long-term one's by more than this IoU."""
    thor_update_score: float = 2.0
    """A Siamese box becomes a template only above this score. NanoTrack's scores are at most 1, so the
    default 2.0 admits none: the first template is kept (template updates drifted onto the hand on real
    clips, docs/experiments/real-clips.md); 0.95 is THOR's updating."""
    siamese_min_score: float = 0.3
    """A Siamese result below this score is a failure (not fused, counted for ``reinit_after_failures``)."""
    siamese_verify: float = 0.0
    """Verify each Siamese box against the long-term templates (``ThorMemory.verify``): its centre's and
    its size's R grow or shrink by ``exp(-margin / siamese_verify)`` (``kalman.verification_noise_scale``,
    after eq. 7's fading: it is this result's own evidence), and the flow's motion leaves the size to the
    Siamese while its size margin is at least ``siamese_verify_size``; 0: off (NanoTrack's score alone)."""
    siamese_verify_size: float = 0.02
    """``siamese_verify``: the size margin from which the Siamese's size, not the flow's, is measured."""
    siamese_verify_max_aspect: float = float("inf")
    """``siamese_verify``: a Siamese box whose aspect differs from the filter's by more than this factor
    gets no trust for its size (``kalman.plausible_size_margin``)."""
    siamese_verify_recent: int = 0
    """``siamese_verify``: also verify against the last this-many verified Siamese boxes, those the
    filter's box agreed with (IoU above ``thor_iou_threshold``) that looked at least as much like the
    object as the filter's (``ThorMemory.verify``): the object's later look; 0: the long-term templates
    alone."""
    siamese_verify_high: float = 4.0
    """``siamese_verify``: the largest factor on the Siamese's R (1: a box that looks less like the object
    than the filter's is not discounted beyond NanoTrack's own score; the smallest is 1/4)."""
    siamese_quality: str = "default"
    """A learned weighing of each Siamese result (``siamese_quality.py``: "default", the model fitted on
    the labelled real clips, or a model's path): its centre's and its size's R scale by
    ``exp(-log-odds)`` that the Siamese box is nearer the truth than the filter's, and the flow leaves the
    size to a result whose size is likely the better; "": off (NanoTrack's score alone). Replaces
    ``siamese_verify``'s hand-set rule when both are set."""
    detector: str | None = "yolox"
    """Object detector that starts the tracker and restarts it when lost (None: none)."""
    keypoints: str | None = "mediapipe"
    """Skeleton backend whose wrist box starts the tracker when no object is detected (None: none)."""
    hands: str | None = "mediapipe"
    """Hand model ("mediapipe": its palm detector and hand landmarks) that measures the hands a detection
    must be near at the start and at each re-detection (None: the skeleton's wrists alone)."""
    reanchor_after: int = 1
    """Confident Siamese results disagreeing with the filter in a row before it moves there (0: never)."""
    reanchor_score: float = 0.9
    """``reanchor_after``: the Siamese score from which a result counts."""
    reanchor_iou: float = 0.2
    """``reanchor_after``: a result disagrees below this IoU with the filter's box of its own frame."""
    depth_max_aspect_change: float = 1.3
    """A depth segment whose aspect differs from the predicted box's by more than this factor is not used."""
    depth_max_area_change: float = 2.0
    """A depth segment whose area differs from the predicted box's by more than this factor is not used."""
    depth_min_iou: float = 0.2
    """A depth segment overlapping the predicted box by less than this IoU is not used."""
    reinit_after_failures: int = 4
    """Consecutive failed Siamese results before the detector is re-triggered."""
    redetect_every: int = 10
    """Started from the wrist, the detector runs every this many frames until it finds the object (0: never)."""
    flow_features: int = 40
    """Features the flow seeds in the box."""
    flow_min_good: int = 8
    """Good features the flow needs, or half of those it tracked when fewer (``flow.needed_features``)."""
    flow_resync_iou: float = 0.6
    """The flow's box moves onto the filter's when their IoU falls below this (1.0: every frame)."""
    flow_motion: str = "similarity"
    """How the features move the box (``flow.MOTIONS``): ``similarity``, ``homography`` or ``median``."""

    accel_std_px_s2: float = 1500.0
    """Process noise: standard deviation of the centre's acceleration (px/s^2)."""
    size_std_px_s: float = 60.0
    """Process noise: standard deviation of the size's random walk (px/s)."""
    siamese_std: tuple[float, float] = (0.05, 0.08)
    """Siamese R* standard deviations (centre, size) as fractions of the box side."""
    flow_std: tuple[float, float] = (0.04, 0.12)
    """Flow R* standard deviations (centre, size) as fractions of the box side."""
    flow_measure: str = "motion"
    """What the flow measures (``FLOW_MEASURES``): its ``box`` (the paper's), the box's ``motion`` (the
    default: a flow box resynced to the filter's hands the filter's own drift back to it), or ``auto``."""
    flow_interior_min: float = 0.1
    """``auto``: the flow measures its box while this share of its features lies in the box's inner half."""
    flow_shift_std: float = 0.01
    """``motion``: standard deviation of the flow's per-frame box displacement, a fraction of the side."""
    flow_window: int = 15
    """Lucas-Kanade's window (px, odd)."""
    flow_levels: int = 3
    """Lucas-Kanade's pyramid levels above the image."""
    flow_fb_error_px: float = 1.0
    """A feature is good when LK tracks it back to within this many pixels of where it started."""
    flow_ransac_px: float = 2.0
    """The RANSAC fit's inlier threshold (px) of the box motion."""
    flow_check_rate: float = 0.3
    """Rate of the flow's disagreement with the Siamese that grows its R (``kalman.FlowCheck``; 0: off)."""
    flow_check_score: float = 0.9
    """``flow_check_rate``: the Siamese score from which its box judges the flow's."""
    flow_check_depth_iou: float = 0.6
    """``flow_check_rate``: a disagreement counts when a depth segment overlaps the Siamese box this much."""
    flow_sharp_var: float = 100.0
    """Eq. 7's blur term: the flow's R grows by ``1 + flow_sharp_var / v``, v the Laplacian's variance."""
    depth_std: tuple[float, float] = (0.05, 0.06)
    """Depth R* standard deviations (centre, size) as fractions of the box side."""
    depth_area_power: float = 4.0
    """Depth's R* grows with ``max(r, 1/r) ** depth_area_power``, r its area over the prediction's; 0: off."""
    depth_max_distance_m: float = 2.0
    """Depth's box is fused, and the flow keeps features at the object's depth, up to this distance."""
    depth_skip_roi_spanning: bool = True
    """A depth segment that spans its ROI (two opposite sides inside the image) is not the object."""
    depth_segment: str = "parts"
    """Which depth segments are the object (``DEPTH_SEGMENTS``): the ``best`` one, or its ``parts`` too."""
    depth_parts_depth_m: float = 0.1
    """``parts``: a segment is a part only within this distance of the best segment's median depth."""
    depth_size_std: float = 0.1
    """Depth measures the box's size from the object's distance, with this std (of the side); 0: off."""
    depth_size_distance: str = "box"
    """Where that distance is taken (``SIZE_DISTANCES``): the predicted ``box``'s centre, or ``segment``."""
    use_grasp: bool = True
    """Fit the cuboid particle filter and the grasp to the depth segment's points."""
    ee_offset_cam_m: tuple[float, float, float] = (0.0, 0.08, 0.12)
    """End effector in the camera frame when the recording has no transform for it (camera on the arm)."""
    default_hfov_deg: float = 60.0
    """Horizontal field of view assumed when a frame has no camera model."""

    def sources(self) -> tuple[bool, bool]:
        """(use flow, use depth) for the ablation."""
        return {"siamese": (False, False), "siamese_flow": (True, False)}.get(self.ablation, (True, True))

    def kalman_flags(self) -> tuple[bool, bool]:
        """(compensate delay, adapt noise) for the ablation."""
        return {"simple": (False, False), "compensated": (True, False)}.get(self.ablation, (True, True))

    def check(self) -> None:
        """Raise :class:`HandoverStudioError` naming the field when a named choice is not one of its own
        (the tracker checks on construction; a command line checks before it loads anything)."""
        choices = {
            "ablation": ABLATIONS,
            "flow_measure": FLOW_MEASURES,
            "depth_segment": DEPTH_SEGMENTS,
            "depth_size_distance": SIZE_DISTANCES,
            "flow_motion": tuple(MOTIONS),
            "siamese_mode": tuple(WORKER_MODES),
        }
        for name, valid in choices.items():
            value = getattr(self, name)
            if value not in valid:
                raise HandoverStudioError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
        # Lucas-Kanade's window and pyramid (OpenCV fails deep inside the flow stage otherwise), and the
        # flow's fewest features
        lowest_values = (
            ("flow_window", 3),
            ("flow_levels", 0),
            ("flow_min_good", MIN_GOOD_FLOOR),
            ("siamese_phase", 0),
        )
        for name, lowest in lowest_values:
            if getattr(self, name) < lowest:
                raise HandoverStudioError(f"{name} {getattr(self, name)!r} is below {lowest}")
        if not 0.0 <= self.flow_check_rate <= 1.0:  # a running mean's rate
            raise HandoverStudioError(f"flow_check_rate {self.flow_check_rate!r} is not between 0 and 1")
