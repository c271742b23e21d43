"""The fast handover tracker: all stages of the fast-perception paper wired per frame.

``FastTracker.step(frame)`` (thread-safe per instance) runs, in order: initialisation when needed
(detector, then the wrist box), the Siamese worker's late result (THOR memory), Lucas-Kanade flow,
depth segmentation, the adaptive delay-compensated Kalman filter, the cuboid particle filter and
grasp, and the approach state; it returns a frozen :class:`TrackResult`. Its settings, the ablations
among them, are :class:`~pipelines.fast_tracking.config.TrackerConfig`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipelines.common.boxes import clip_to_image, iou_pair, keep_on_image, xywh_to_cxcywh
from pipelines.common.errors import HandoverStudioError
from pipelines.common.types import CameraModel, Frame
from pipelines.fast_tracking.approach_state import ApproachStateMachine, end_effector_distance
from pipelines.fast_tracking.config import TrackerConfig
from pipelines.fast_tracking.depth_segmentation import (
    DepthSegment,
    DepthSegmenter,
    area_ratio,
    box_distance,
    box_point,
    depth_and_camera,
    image_size,
    metric_size,
    plausible_segment,
)
from pipelines.fast_tracking.flow import FlowTracker
from pipelines.fast_tracking.grasp import Cuboid, CuboidParticleFilter, Grasp, fit_cuboid, grasp_from_cuboid
from pipelines.fast_tracking.initialisation import Initialiser, InitResult
from pipelines.fast_tracking.kalman import (
    AdaptiveBoxKalman,
    FlowCheck,
    FlowMotionCheck,
    KalmanStepInfo,
    Measurement,
    box_R,
    depth_noise_scale,
    flow_noise_scale,
    laplacian_variance,
    motion_measurement,
    plausible_size_margin,
    siamese_noise_scale,
    size_measurement,
    verification_noise_scale,
)
from pipelines.fast_tracking.siamese import MATCHERS, SiameseResult, SiameseWorker
from pipelines.fast_tracking.siamese_quality import evidence
from pipelines.fast_tracking.siamese_quality import load as load_quality
from pipelines.fast_tracking.thor import ThorMemory

SOURCES: tuple[str, ...] = ("detector", "skeleton", "flow", "depth", "siamese")


@dataclass(frozen=True)
class TrackResult:
    """One frame's output. ``box_xywh`` is the Kalman box (None before initialisation)."""

    index: int
    t_ns: int
    box_xywh: np.ndarray | None
    box_cov: np.ndarray | None  # 4x4 covariance of [cx, cy, w, h]
    sources: dict[str, np.ndarray | None]  # each source's box this frame (None = none)
    latency_ms: dict[str, float]  # per stage; "fused" = everything but the Siamese worker
    cuboid: Cuboid | None = None
    grasp: Grasp | None = None
    approach_state: str = "wait"
    siamese_score: float | None = None
    siamese_delay_frames: int | None = None
    init_source: str = ""  # "detector" / "skeleton" / "given" when (re)initialised this frame
    fused: tuple[str, ...] = ()
    rejected: tuple[str, ...] = ()
    flow_measure: str = ""  # what the flow measured this frame: "box", "motion" ("" = nothing)
    flow_check: float = 1.0  # the factor the flow check put on the flow's R this frame (kalman.FlowCheck)
    object_points_m: np.ndarray | None = None  # depth segment's point cloud (camera frame)
    object_distance_m: float | None = None
    ee_distance_m: float | None = None
    """The end effector's distance to the object that drove ``approach_state`` (None: no object)."""
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass
class _FrameWork:
    """What one ``FastTracker.step`` builds up, stage by stage."""

    frame: Frame
    rgb: np.ndarray
    gray: np.ndarray
    H: int
    W: int
    dt: float
    k: int  # the filter's step of this frame
    t_start: float
    lat: dict[str, float] = field(default_factory=dict)
    sources: dict[str, np.ndarray | None] = field(default_factory=lambda: {s: None for s in SOURCES})
    init_source: str = ""
    worker_ms: float = 0.0
    prior: np.ndarray = field(default_factory=lambda: np.zeros(4))  # the filter's prediction (xywh)
    measurements: list[Measurement] = field(default_factory=list)
    siamese_score: float | None = None
    siamese_delay: int | None = None
    seg: DepthSegment | None = None  # the plausible depth segment
    near: bool = False  # depth close enough to tell the object from the hand (depth_max_distance_m)
    depth: np.ndarray | None = None  # depth at the colour image's size
    cam: CameraModel | None = None
    d_box: float | None = None  # the near depth in the predicted box's centre (box_distance)
    flow_measure: str = ""
    flow_check: float = 1.0
    siamese_evidence: dict[str, Any] | None = None  # the fused Siamese result's (siamese_quality.evidence)
    box: np.ndarray = field(default_factory=lambda: np.zeros(4))  # the filter's box after the update

    @property
    def side(self) -> float:
        """The predicted box's geometric-mean side (px)."""
        return float(np.sqrt(max(self.prior[2] * self.prior[3], 1.0)))

    @staticmethod
    def adapt(cfg: TrackerConfig) -> bool:
        return cfg.kalman_flags()[1]

    @staticmethod
    def check_flow(cfg: TrackerConfig) -> bool:
        return cfg.kalman_flags()[1] and cfg.flow_check_rate > 0


class FastTracker:
    """The fused tracker. ``reset(box)`` (or None: detector / skeleton), then ``step(frame)`` per frame."""

    def __init__(self, config: TrackerConfig = TrackerConfig(), *, models_dir: Path | None = None) -> None:
        config.check()
        self.config = config
        self.models_dir = models_dir
        self._lock = threading.Lock()
        matcher = MATCHERS.create(config.matcher, models_dir=models_dir, **dict(config.matcher_options))
        memory = ThorMemory(
            matcher,
            stm_size=config.stm_size,
            ltm_size=config.ltm_size,
            update_every=config.stm_update_every,
            iou_threshold=config.thor_iou_threshold,
            min_score=config.siamese_min_score,
            update_score=config.thor_update_score,
            verify=config.siamese_verify > 0 or bool(config.siamese_quality),
            verify_recent=config.siamese_verify_recent,
            verify_agree_iou=config.thor_iou_threshold,
        )
        self.worker = SiameseWorker(
            memory, mode=config.siamese_mode, period=config.siamese_period, phase=config.siamese_phase
        )
        self.quality = load_quality(config.siamese_quality) if config.siamese_quality else None
        self.initialiser = Initialiser(
            detector=config.detector, keypoints=config.keypoints, hands=config.hands, models_dir=models_dir
        )
        self._pending_box: np.ndarray | None = None
        self._reset_state()

    def _reset_state(self) -> None:
        self.kf: AdaptiveBoxKalman | None = None
        self.flow = FlowTracker(
            n_features=self.config.flow_features,
            min_good=self.config.flow_min_good,
            motion=self.config.flow_motion,
            window=self.config.flow_window,
            levels=self.config.flow_levels,
            max_fb_error_px=self.config.flow_fb_error_px,
            ransac_px=self.config.flow_ransac_px,
        )
        self.depth = DepthSegmenter(
            skip_roi_spanning=self.config.depth_skip_roi_spanning,
            merge_parts=self.config.depth_segment == "parts",
            merge_depth_m=self.config.depth_parts_depth_m,
        )
        self.pf = CuboidParticleFilter()
        self.state_machine = ApproachStateMachine()
        self._failures = 0
        self._disagree = 0
        self.flow_check = FlowCheck(
            self.config.flow_check_rate,
            min_score=self.config.flow_check_score,
            depth_iou=self.config.flow_check_depth_iou,
        )
        self.flow_motion_check = FlowMotionCheck(
            self.config.flow_check_rate, min_score=self.config.flow_check_score
        )
        self._flow_interior = 0.3  # running mean of FlowResult.interior (auto flow measure)
        self._siamese_sizes = False  # the last Siamese size was verified: the flow measures no size
        self._size_m: np.ndarray | None = None  # the object's width and height in metres (depth size)
        self._last_t_ns: int | None = None
        self._step = 0
        self._from_wrist = False  # the filter's box came from the wrist, not the object (redetect_every)

    def reset(self, init_box_xywh: tuple[float, float, float, float] | None = None) -> None:
        """Start over: from ``init_box_xywh`` on the next frame, or by detection when None."""
        with self._lock:
            self.worker.wait()
            self._reset_state()
            self.initialiser.forget()  # the hand's last measured size is the last sequence's
            self._pending_box = None if init_box_xywh is None else np.asarray(init_box_xywh, float)

    def close(self) -> None:
        with self._lock:
            self.worker.wait()
            self.initialiser.close()

    # --- one frame -------------------------------------------------------------------------------
    def _initialise(self, frame: Frame, rgb: np.ndarray, gray: np.ndarray) -> InitResult:
        if self._pending_box is not None:
            res = InitResult(self._pending_box.copy(), "given", 1.0)
            self._pending_box = None
        else:
            res = self.initialiser(frame)
        if res.box_xywh is None:
            return res
        self._from_wrist = res.source == "skeleton"
        cfg = self.config
        compensate, adapt = cfg.kalman_flags()
        self.kf = AdaptiveBoxKalman(
            res.box_xywh,
            accel_std_px_s2=cfg.accel_std_px_s2,
            size_std_px_s=cfg.size_std_px_s,
            alpha=cfg.alpha,
            beta=cfg.beta,
            compensate_delay=compensate,
            adapt_measurement_noise=adapt,
            adapt_process_noise=adapt,
            step0=self._step,
        )
        self.flow.reset(gray, res.box_xywh)
        self.depth.reset(res.box_xywh)
        self.pf = CuboidParticleFilter()
        self.worker.reset(rgb, res.box_xywh, self._step)
        self._failures = 0
        if (
            cfg.depth_size_std > 0
            and cfg.depth_size_distance == "box"
            and res.source in ("given", "detector")
            and frame.depth_m is not None
            and cfg.sources()[1]
        ):
            # a given or detected box is the object's size: with its distance, the size in metres
            H, W = gray.shape[:2]
            depth, cam = depth_and_camera(frame, frame.depth_m, H, W, cfg.default_hfov_deg)
            d = box_distance(depth, res.box_xywh)
            if d is not None:
                self._size_m = metric_size(res.box_xywh[2:], d, float(cam.K[0, 0]), float(cam.K[1, 1]))
        return res

    def _reanchor(self, kf: AdaptiveBoxKalman, gray: np.ndarray, box_xywh: np.ndarray, k: int) -> None:
        """Move the filter and the flow and depth stages onto ``box_xywh``: the filter starts again there,
        at rest with its initial covariance, so the flow's next motion is not gated against a velocity
        it is sure is zero."""
        kf.restart(box_xywh)
        self._siamese_sizes = False
        self.flow.reset(gray, box_xywh)
        self.depth.reset(box_xywh)

    def step(self, frame: Frame) -> TrackResult:
        with self._lock:
            return self._step_locked(frame)

    def _step_locked(self, frame: Frame) -> TrackResult:
        """One frame: each measurement source in turn, the filter, then what follows from its box."""
        if frame.color is None:
            raise HandoverStudioError(f"frame {frame.index} has no colour image; the tracker needs one")
        f = self._begin(frame)
        if self.kf is None:
            return self._first_frame(f)
        kf = self.kf
        f.prior = keep_on_image(kf.predicted_box_xywh(f.dt), f.W, f.H)
        self._measure_siamese(f, kf)
        self._measure_depth(f, kf)
        self._measure_flow(f, kf)
        info = self._fuse(f, kf)
        cuboid, grasp = self._grasp(f)
        dist, state = self._approach(f, cuboid)
        self._submit(f)
        self._reinit_if_lost(f, kf)
        self._redetect_from_wrist(f, kf)
        if self.config.box_in_image:
            f.box = clip_to_image(f.box, f.W, f.H)
        f.lat["fused"] = (time.perf_counter() - f.t_start) * 1e3 - f.worker_ms
        seg = f.seg
        return TrackResult(
            index=frame.index,
            t_ns=frame.t_ns,
            box_xywh=f.box,
            box_cov=kf.box_cov(),
            sources=f.sources,
            latency_ms=f.lat,
            cuboid=cuboid,
            grasp=grasp,
            approach_state=state,
            siamese_score=f.siamese_score,
            siamese_delay_frames=f.siamese_delay,
            init_source=f.init_source,
            fused=info.fused,
            rejected=info.rejected,
            flow_measure=f.flow_measure,
            flow_check=f.flow_check,
            object_points_m=None if seg is None else seg.points_m,
            object_distance_m=None if seg is None else seg.distance_m,
            ee_distance_m=dist,
            extras={} if f.siamese_evidence is None else {"siamese_evidence": f.siamese_evidence},
        )

    def _begin(self, frame: Frame) -> _FrameWork:
        """The frame's working state: its grey image, the interval since the last frame, the step."""
        rgb = frame.color
        assert rgb is not None
        H, W = rgb.shape[:2]
        dt = 1 / 30 if self._last_t_ns is None else max((frame.t_ns - self._last_t_ns) * 1e-9, 1e-3)
        self._last_t_ns = frame.t_ns
        t_start = time.perf_counter()
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        self._step += 1
        return _FrameWork(frame, rgb, gray, H, W, dt, self._step, t_start)

    def _first_frame(self, f: _FrameWork) -> TrackResult:
        """No filter yet: initialise (the given box, else the detector, else the wrist) and start the
        Siamese worker on the box; no box yet is a result without one."""
        t0 = time.perf_counter()
        res = self._initialise(f.frame, f.rgb, f.gray)
        f.lat["init"] = (time.perf_counter() - t0) * 1e3
        if self.kf is None:
            f.lat["fused"] = (time.perf_counter() - f.t_start) * 1e3
            return TrackResult(
                f.frame.index, f.frame.t_ns, None, None, f.sources, f.lat, approach_state="wait"
            )
        assert res.box_xywh is not None
        if res.source in ("detector", "skeleton"):
            f.sources[res.source] = res.box_xywh
        t0 = time.perf_counter()
        self.worker.submit(f.k, f.rgb, res.box_xywh)
        f.worker_ms += (time.perf_counter() - t0) * 1e3
        box = self.kf.box_xywh()
        if self.config.box_in_image:  # a skeleton's wrist box can reach past the image edge
            box = clip_to_image(box, f.W, f.H)
        f.lat["fused"] = (time.perf_counter() - f.t_start) * 1e3 - f.worker_ms
        return TrackResult(
            f.frame.index, f.frame.t_ns, box, self.kf.box_cov(), f.sources, f.lat, init_source=res.source
        )

    def _measure_siamese(self, f: _FrameWork, kf: AdaptiveBoxKalman) -> None:
        """The Siamese worker's late result (its own step s < k): a measurement of step s, or, after
        ``reanchor_after`` confident results away from the filter's box of their frame, a re-anchor."""
        cfg = self.config
        sres: SiameseResult | None = self.worker.poll(f.k)
        if sres is None:
            return
        f.siamese_score = sres.score
        f.siamese_delay = f.k - sres.step
        f.lat["siamese_worker"] = sres.compute_ms
        self._siamese_sizes = False  # until this result is fused with its size verified
        if (
            cfg.reanchor_after > 0
            and sres.box_xywh is not None
            and sres.hint_xywh is not None
            and sres.score >= cfg.reanchor_score
            and iou_pair(sres.box_xywh, sres.hint_xywh) < cfg.reanchor_iou
        ):
            self._disagree += 1
        else:
            self._disagree = 0
        if self._disagree >= cfg.reanchor_after > 0 and sres.box_xywh is not None:
            self._disagree = 0
            self._reanchor(kf, f.gray, sres.box_xywh, f.k)
            f.prior = keep_on_image(kf.predicted_box_xywh(f.dt), f.W, f.H)
            f.init_source = "siamese"
        elif sres.box_xywh is not None and sres.score >= cfg.siamese_min_score:
            if f.check_flow(cfg):
                self.flow_check.add_siamese(sres.step, sres.box_xywh, sres.score)
                self.flow_motion_check.add_siamese(
                    sres.step, sres.box_xywh, sres.score, cfg.siamese_std[0] * f.side
                )
            self._failures = 0
            f.sources["siamese"] = sres.box_xywh
            R = box_R(sres.box_xywh, *cfg.siamese_std)
            if f.adapt(cfg):
                R = R * siamese_noise_scale(kf.speed_px_s(), f.side, sres.score)
            factor = None
            if sres.verify is not None and sres.hint_xywh is not None:
                x = evidence(sres.box_xywh, sres.hint_xywh, sres.verify, sres.score, kf.speed_px_s())
                f.siamese_evidence = {"step": sres.step, "box": sres.box_xywh, "hint": sres.hint_xywh, "x": x}
            if self.quality is not None and f.siamese_evidence is not None:
                g_pos, g_size, self._siamese_sizes = self.quality.factors(f.siamese_evidence["x"])
                factor = np.array([g_pos, g_pos, g_size, g_size])
            elif cfg.siamese_verify > 0 and sres.verify is not None:
                # which box looks more like the object, the Siamese's or the filter's it searched from
                d_pos, d_size = sres.verify
                if sres.hint_xywh is not None:
                    d_size = plausible_size_margin(
                        d_size, sres.box_xywh, sres.hint_xywh, cfg.siamese_verify_max_aspect
                    )
                g_pos = verification_noise_scale(d_pos, cfg.siamese_verify, high=cfg.siamese_verify_high)
                g_size = verification_noise_scale(d_size, cfg.siamese_verify, high=cfg.siamese_verify_high)
                factor = np.array([g_pos, g_pos, g_size, g_size])
                self._siamese_sizes = d_size >= cfg.siamese_verify_size
            # not gated: when flow and depth drift (occlusion), the Siamese box is what pulls back
            f.measurements.append(
                Measurement("siamese", xywh_to_cxcywh(sres.box_xywh), R, step=sres.step, factor=factor)
            )
        else:
            self._failures += 1

    def _measure_depth(self, f: _FrameWork, kf: AdaptiveBoxKalman) -> None:
        """Depth segmentation (full tracker, a frame with depth): the segment's box, gated on the
        prediction's size and place, when near enough; the box's size from the object's distance."""
        cfg = self.config
        if not cfg.sources()[1] or f.frame.depth_m is None:
            return
        t0 = time.perf_counter()
        prior = f.prior
        f.depth, f.cam = depth_and_camera(f.frame, f.frame.depth_m, f.H, f.W, cfg.default_hfov_deg)
        seg = raw_seg = self.depth.step(f.depth, f.cam, prior, f.dt)
        if seg is not None and not plausible_segment(
            seg.box_xywh,
            prior,
            max_area_ratio=cfg.depth_max_area_change,
            min_iou=cfg.depth_min_iou,
            max_aspect_ratio=cfg.depth_max_aspect_change,
        ):
            seg = None  # a segment of another size or place is the hand, the arm or the body
            self.depth.box_xywh = prior.copy()
        if seg is not None:
            f.sources["depth"] = seg.box_xywh
        f.seg = seg
        f.near = seg is not None and seg.distance_m <= cfg.depth_max_distance_m
        if seg is not None and f.near:
            if f.check_flow(cfg):
                self.flow_check.add_segment(f.k, seg.box_xywh)
            R = box_R(seg.box_xywh, *cfg.depth_std)
            if f.adapt(cfg):
                ratio = area_ratio(seg.box_xywh, prior)
                R = R * depth_noise_scale(seg.distance_m, ratio, area_power=cfg.depth_area_power)
            f.measurements.append(Measurement("depth", xywh_to_cxcywh(seg.box_xywh), R, gate=True))
        if cfg.depth_size_std > 0:
            self._measure_depth_size(f, raw_seg)
        f.lat["depth"] = (time.perf_counter() - t0) * 1e3

    def _measure_depth_size(self, f: _FrameWork, raw_seg: DepthSegment | None) -> None:
        """The box's size from the object's distance (``depth_size_std``): the object's distance now,
        and (without a metric size yet) at a plausible near segment."""
        cfg = self.config
        assert f.depth is not None and f.cam is not None
        prior, seg = f.prior, f.seg
        if cfg.depth_size_distance == "box":
            d_now = d_first = f.d_box = box_distance(f.depth, prior)
        else:
            # a segment the gates reject (the object merged with the hand holding it) is still at
            # the object's distance
            d_now = None
            if (
                raw_seg is not None
                and raw_seg.distance_m <= cfg.depth_max_distance_m
                and iou_pair(raw_seg.box_xywh, prior) > 0
            ):
                d_now = raw_seg.distance_m
            d_first = seg.distance_m if seg is not None else None
        fx, fy = float(f.cam.K[0, 0]), float(f.cam.K[1, 1])
        if self._size_m is None and seg is not None and f.near and d_first is not None:
            # the object's size in metres from the filter's box: from then on its distance alone
            # tells the box's size
            self._size_m = metric_size(prior[2:], d_first, fx, fy)
        if self._size_m is not None and d_now is not None:
            wh = image_size(self._size_m, d_now, fx, fy)
            f.measurements.append(size_measurement("depth_size", wh, cfg.depth_size_std * f.side))

    def _measure_flow(self, f: _FrameWork, kf: AdaptiveBoxKalman) -> None:
        """Lucas-Kanade flow: its box (gated), or only the box's motion (``flow_measure``), with an R
        from the blur and from its disagreement with the Siamese (``FlowCheck``)."""
        cfg = self.config
        if not cfg.sources()[0]:
            return
        t0 = time.perf_counter()
        prior = f.prior
        flow_before = None if self.flow.box_xywh is None else self.flow.box_xywh.copy()
        fr = self.flow.step(
            f.gray,
            prior,
            depth_m=f.depth,
            object_distance_m=f.seg.distance_m if f.seg is not None and f.near else None,
        )
        if fr.box_xywh is not None:
            f.sources["flow"] = fr.box_xywh
            noise = 1.0
            if f.adapt(cfg):
                x0, y0 = max(int(prior[0]), 0), max(int(prior[1]), 0)
                patch = f.gray[y0 : y0 + max(int(prior[3]), 4), x0 : x0 + max(int(prior[2]), 4)]
                noise = flow_noise_scale(
                    laplacian_variance(patch) if patch.size >= 16 else 0.0, sharp_var=cfg.flow_sharp_var
                )
            R = box_R(fr.box_xywh, *cfg.flow_std) * noise
            if f.check_flow(cfg):
                self.flow_check.add_flow(f.k, fr.box_xywh)
                f.flow_check = self.flow_check.scale(cfg.siamese_std[0], cfg.flow_std[0])
                R = R * f.flow_check
            self._flow_interior = 0.8 * self._flow_interior + 0.2 * fr.interior
            measure = cfg.flow_measure
            if measure == "auto":
                measure = "box" if self._flow_interior >= cfg.flow_interior_min else "motion"
            if flow_before is not None and measure == "motion":
                f.flow_measure = "motion"
                shift_var = (cfg.flow_shift_std * f.side / f.dt) ** 2 * noise
                if f.check_flow(cfg):
                    self.flow_motion_check.add_shift(f.k, flow_before, fr.box_xywh)
                    shift_var = max(shift_var, self.flow_motion_check.var_px2 / f.dt**2)
                f.measurements.append(
                    motion_measurement(
                        "flow",
                        flow_before,
                        fr.box_xywh,
                        prior,
                        f.dt,
                        shift_var,
                        R[2:, 2:],
                        with_size=not self._siamese_sizes,
                    )
                )
            else:  # the box (also on the first flow frame, when there is no motion yet)
                f.flow_measure = "box"
                f.measurements.append(Measurement("flow", xywh_to_cxcywh(fr.box_xywh), R, gate=True))
        f.lat["flow"] = (time.perf_counter() - t0) * 1e3

    def _fuse(self, f: _FrameWork, kf: AdaptiveBoxKalman) -> KalmanStepInfo:
        """The filter's step over the frame's measurements; the flow's box moved onto the filter's."""
        cfg = self.config
        t0 = time.perf_counter()
        info = kf.step(f.measurements, f.dt)
        assert kf.k == f.k
        f.box = keep_on_image(kf.box_xywh(), f.W, f.H)
        f.lat["kalman"] = (time.perf_counter() - t0) * 1e3
        if (
            cfg.sources()[0]
            and self.flow.box_xywh is not None
            # measuring only motion, the flow's box just carries the features: kept on the filter's,
            # the features it keeps (those inside it) stay on the object, not on the background
            and (f.flow_measure == "motion" or iou_pair(self.flow.box_xywh, f.box) < cfg.flow_resync_iou)
        ):
            self.flow.resync(f.box)
        return info

    def _grasp(self, f: _FrameWork) -> tuple[Cuboid | None, Grasp | None]:
        """The grasp from the depth segment's point cloud: the cuboid particle filter (3.3)."""
        if not self.config.use_grasp or f.seg is None:
            return None, None
        t0 = time.perf_counter()
        pts = f.seg.points_m
        if len(pts) > 300:  # a cuboid needs no more points than this
            pts = pts[:: len(pts) // 300 + 1]
        self.pf.predict(f.dt)
        meas = fit_cuboid(pts)
        if meas is not None:
            self.pf.update(meas)
        cuboid = self.pf.estimate()
        grasp = grasp_from_cuboid(cuboid) if cuboid is not None else None
        f.lat["grasp"] = (time.perf_counter() - t0) * 1e3
        return cuboid, grasp

    def _approach(self, f: _FrameWork, cuboid: Cuboid | None) -> tuple[float | None, str]:
        """The end effector's distance to the object and the approach state (section 4)."""
        cfg = self.config
        obj = None
        if cuboid is not None:
            obj = cuboid.position_m
        elif f.seg is not None and len(f.seg.points_m):
            obj = np.median(f.seg.points_m, axis=0)
        elif f.depth is not None and f.cam is not None:
            # no segment (the object merged with the hand holding it, or no depth edge around it): the
            # box's centre at the near depth inside it, so the state does not fall back to wait while
            # the object is tracked (the size measure's distance, when it took one this frame)
            d_box = box_distance(f.depth, f.box) if f.d_box is None else f.d_box
            obj = None if d_box is None else box_point(f.box, f.cam.K, d_box)
        dist = None if obj is None else end_effector_distance(obj, np.asarray(cfg.ee_offset_cam_m))
        state = self.state_machine.step(dist if self._failures < cfg.reinit_after_failures else None)
        return dist, state

    def _submit(self, f: _FrameWork) -> None:
        """Hand the newest frame to the Siamese worker (if idle), centred on the filter's estimate."""
        t0 = time.perf_counter()
        self.worker.submit(f.k, f.rgb, f.box)
        f.worker_ms += (time.perf_counter() - t0) * 1e3 if self.config.siamese_mode == "lockstep" else 0.0

    def _redetect_from_wrist(self, f: _FrameWork, kf: AdaptiveBoxKalman) -> None:
        """Started from the wrist, the box is the hand's: every ``redetect_every`` frames the
        initialiser runs again, and the first detection near a hand (one the hand model or the skeleton
        sees this frame, else the box itself, which follows the hand, at the hand's last measured size)
        replaces the box, as it would have at the start."""
        cfg = self.config
        if not self._from_wrist or cfg.redetect_every <= 0 or not cfg.detector or f.init_source:
            return
        if (f.k - kf.k0) % cfg.redetect_every:
            return
        t0 = time.perf_counter()
        res = self.initialiser(f.frame, hand_xywh=f.box)  # the box follows the hand
        f.lat["init"] = (time.perf_counter() - t0) * 1e3
        if res.source == "detector" and res.box_xywh is not None:
            self._from_wrist = False
            self._failures = 0
            f.sources["detector"] = res.box_xywh
            f.init_source = "detector"
            self._reanchor(kf, f.gray, res.box_xywh, f.k)
            self.worker.reset(f.rgb, res.box_xywh, f.k)
            f.box = res.box_xywh.copy()

    def _reinit_if_lost(self, f: _FrameWork, kf: AdaptiveBoxKalman) -> None:
        """Lost (``reinit_after_failures`` Siamese failures): re-trigger the detector; its box is this
        frame's and the next frame starts from it."""
        cfg = self.config
        if self._failures < cfg.reinit_after_failures:
            return
        t0 = time.perf_counter()
        res = self.initialiser(f.frame) if cfg.detector or cfg.keypoints else InitResult(None, "none")
        f.lat["init"] = (time.perf_counter() - t0) * 1e3
        if res.box_xywh is not None:
            self._failures = 0
            self._from_wrist = res.source == "skeleton"
            f.sources[res.source] = res.box_xywh
            f.init_source = res.source
            self._reanchor(kf, f.gray, res.box_xywh, f.k)
            self.worker.reset(f.rgb, res.box_xywh, f.k)
            f.box = res.box_xywh.copy()
