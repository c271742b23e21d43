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
    box_distance,
    box_point,
    image_size,
    metric_size,
)
from pipelines.fast_tracking.flow import FlowTracker
from pipelines.fast_tracking.grasp import Cuboid, CuboidParticleFilter, Grasp, fit_cuboid, grasp_from_cuboid
from pipelines.fast_tracking.initialisation import Initialiser, InitResult
from pipelines.fast_tracking.kalman import (
    AdaptiveBoxKalman,
    FlowCheck,
    Measurement,
    box_R,
    depth_noise_scale,
    flow_noise_scale,
    laplacian_variance,
    motion_measurement,
    siamese_noise_scale,
    size_measurement,
)
from pipelines.fast_tracking.siamese import MATCHERS, SiameseResult, SiameseWorker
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


def _camera_for(frame: Frame, width: int, height: int, hfov_deg: float) -> CameraModel:
    cam = frame.camera
    if cam is not None and (cam.width, cam.height) == (width, height):
        return cam
    if cam is not None:  # scale a camera of another resolution
        K = cam.K.astype(float).copy()
        K[0] *= width / cam.width
        K[1] *= height / cam.height
        return CameraModel(width, height, K, cam.D, cam.distortion_model, cam.frame_id)
    f = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
    return CameraModel(width, height, np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]]))


def _depth_and_camera(
    frame: Frame, depth_m: np.ndarray, height: int, width: int, hfov_deg: float
) -> tuple[np.ndarray, CameraModel]:
    """The frame's depth at the colour image's size (nearest neighbour) and the camera of that size."""
    if depth_m.shape != (height, width):
        depth_m = cv2.resize(depth_m, (width, height), interpolation=cv2.INTER_NEAREST)
    return depth_m, _camera_for(frame, width, height, hfov_deg)


def _area_ratio(box: np.ndarray, prior: np.ndarray) -> float:
    """Area of ``box`` over the area of ``prior`` (both xywh)."""
    return float(box[2] * box[3]) / max(float(prior[2] * prior[3]), 1.0)


def _plausible(
    box: np.ndarray,
    prior: np.ndarray,
    *,
    max_area_ratio: float = 2.0,
    min_iou: float = 0.2,
    max_aspect_ratio: float = float("inf"),
) -> bool:
    """A measured box is the object only if its area is within ``max_area_ratio`` of the filter's
    prediction, its aspect (w/h) within ``max_aspect_ratio`` of the prediction's, and it overlaps it."""
    ratio = _area_ratio(box, prior)
    aspect = (float(box[2]) / max(float(box[3]), 1e-6)) / max(
        float(prior[2]) / max(float(prior[3]), 1e-6), 1e-6
    )
    return (
        1 / max_area_ratio <= ratio <= max_area_ratio
        and 1 / max_aspect_ratio <= aspect <= max_aspect_ratio
        and iou_pair(box, prior) >= min_iou
    )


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
        )
        self.worker = SiameseWorker(memory, mode=config.siamese_mode, period=config.siamese_period)
        self.initialiser = Initialiser(
            detector=config.detector, keypoints=config.keypoints, models_dir=models_dir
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
        self._flow_interior = 0.3  # running mean of FlowResult.interior (auto flow measure)
        self._size_m: np.ndarray | None = None  # the object's width and height in metres (depth size)
        self._last_t_ns: int | None = None
        self._step = 0

    def reset(self, init_box_xywh: tuple[float, float, float, float] | None = None) -> None:
        """Start over: from ``init_box_xywh`` on the next frame, or by detection when None."""
        with self._lock:
            self.worker.wait()
            self._reset_state()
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
            depth, cam = _depth_and_camera(frame, frame.depth_m, H, W, cfg.default_hfov_deg)
            d = box_distance(depth, res.box_xywh)
            if d is not None:
                self._size_m = metric_size(res.box_xywh[2:], d, float(cam.K[0, 0]), float(cam.K[1, 1]))
        return res

    def _reanchor(self, kf: AdaptiveBoxKalman, gray: np.ndarray, box_xywh: np.ndarray, k: int) -> None:
        """Move the filter (at rest) and the flow and depth stages onto ``box_xywh``."""
        kf.x[[0, 1, 4, 5]] = xywh_to_cxcywh(box_xywh)
        kf.x[2:4] = 0.0
        self.flow.reset(gray, box_xywh)
        self.depth.reset(box_xywh)

    def step(self, frame: Frame) -> TrackResult:
        with self._lock:
            return self._step_locked(frame)

    def _step_locked(self, frame: Frame) -> TrackResult:
        if frame.color is None:
            raise HandoverStudioError(f"frame {frame.index} has no colour image; the tracker needs one")
        cfg = self.config
        t_start = time.perf_counter()
        lat: dict[str, float] = {}
        rgb = frame.color
        H, W = rgb.shape[:2]
        dt = 1 / 30 if self._last_t_ns is None else max((frame.t_ns - self._last_t_ns) * 1e-9, 1e-3)
        self._last_t_ns = frame.t_ns
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        sources: dict[str, np.ndarray | None] = {s: None for s in SOURCES}
        init_source = ""
        worker_ms = 0.0
        self._step += 1
        k = self._step

        if self.kf is None:
            t0 = time.perf_counter()
            res = self._initialise(frame, rgb, gray)
            lat["init"] = (time.perf_counter() - t0) * 1e3
            if self.kf is None:
                lat["fused"] = (time.perf_counter() - t_start) * 1e3
                return TrackResult(frame.index, frame.t_ns, None, None, sources, lat, approach_state="wait")
            init_source = res.source
            if res.source in ("detector", "skeleton"):
                sources[res.source] = res.box_xywh
            t0 = time.perf_counter()
            self.worker.submit(k, rgb, res.box_xywh)
            worker_ms += (time.perf_counter() - t0) * 1e3
            box = self.kf.box_xywh()
            if cfg.box_in_image:  # a skeleton's wrist box can reach past the image edge
                box = clip_to_image(box, W, H)
            lat["fused"] = (time.perf_counter() - t_start) * 1e3 - worker_ms
            return TrackResult(
                frame.index, frame.t_ns, box, self.kf.box_cov(), sources, lat, init_source=init_source
            )

        kf = self.kf
        use_flow, use_depth = cfg.sources()
        _compensate, adapt = cfg.kalman_flags()
        check_flow = adapt and cfg.flow_check_rate > 0
        prior = keep_on_image(kf.predicted_box_xywh(dt), W, H)
        side = float(np.sqrt(max(prior[2] * prior[3], 1.0)))
        measurements: list[Measurement] = []

        # Siamese (late): its own step s < k
        sres: SiameseResult | None = self.worker.poll(k)
        siamese_score = None
        siamese_delay = None
        if sres is not None:
            siamese_score = sres.score
            siamese_delay = k - sres.step
            lat["siamese_worker"] = sres.compute_ms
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
                self._reanchor(kf, gray, sres.box_xywh, k)
                prior = keep_on_image(kf.predicted_box_xywh(dt), W, H)
                side = float(np.sqrt(max(prior[2] * prior[3], 1.0)))
                init_source = "siamese"
            elif sres.box_xywh is not None and sres.score >= cfg.siamese_min_score:
                if check_flow:
                    self.flow_check.add_siamese(sres.step, sres.box_xywh, sres.score)
                self._failures = 0
                sources["siamese"] = sres.box_xywh
                R = box_R(sres.box_xywh, *cfg.siamese_std)
                if adapt:
                    R = R * siamese_noise_scale(kf.speed_px_s(), side, sres.score)
                # not gated: when flow and depth drift (occlusion), the Siamese box is what pulls back
                measurements.append(Measurement("siamese", xywh_to_cxcywh(sres.box_xywh), R, step=sres.step))
            else:
                self._failures += 1

        # depth segmentation
        seg: DepthSegment | None = None
        near = False  # depth close enough to tell the object from the hand (depth_max_distance_m)
        depth: np.ndarray | None = None
        cam: CameraModel | None = None
        d_box: float | None = None  # the near depth in the predicted box's centre (box_distance)
        if use_depth and frame.depth_m is not None:
            t0 = time.perf_counter()
            depth, cam = _depth_and_camera(frame, frame.depth_m, H, W, cfg.default_hfov_deg)
            seg = self.depth.step(depth, cam, prior, dt)
            raw_seg = seg
            if seg is not None and not _plausible(
                seg.box_xywh,
                prior,
                max_area_ratio=cfg.depth_max_area_change,
                min_iou=cfg.depth_min_iou,
                max_aspect_ratio=cfg.depth_max_aspect_change,
            ):
                seg = None  # a segment of another size or place is the hand, the arm or the body
                self.depth.box_xywh = prior.copy()
            if seg is not None:
                sources["depth"] = seg.box_xywh
            near = seg is not None and seg.distance_m <= cfg.depth_max_distance_m
            if seg is not None and near:
                if check_flow:
                    self.flow_check.add_segment(k, seg.box_xywh)
                R = box_R(seg.box_xywh, *cfg.depth_std)
                if adapt:
                    ratio = _area_ratio(seg.box_xywh, prior)
                    R = R * depth_noise_scale(seg.distance_m, ratio, area_power=cfg.depth_area_power)
                measurements.append(Measurement("depth", xywh_to_cxcywh(seg.box_xywh), R, gate=True))
            if cfg.depth_size_std > 0:
                # the object's distance now, and (without a metric size yet) at a plausible near segment
                if cfg.depth_size_distance == "box":
                    d_now = d_first = d_box = box_distance(depth, prior)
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
                fx, fy = float(cam.K[0, 0]), float(cam.K[1, 1])
                if self._size_m is None and seg is not None and near and d_first is not None:
                    # the object's size in metres from the filter's box: from then on its distance alone
                    # tells the box's size
                    self._size_m = metric_size(prior[2:], d_first, fx, fy)
                if self._size_m is not None and d_now is not None:
                    wh = image_size(self._size_m, d_now, fx, fy)
                    measurements.append(size_measurement("depth_size", wh, cfg.depth_size_std * side))
            lat["depth"] = (time.perf_counter() - t0) * 1e3

        # optical flow
        flow_measure = ""
        flow_check = 1.0
        if use_flow:
            t0 = time.perf_counter()
            flow_before = None if self.flow.box_xywh is None else self.flow.box_xywh.copy()
            fr = self.flow.step(
                gray,
                prior,
                depth_m=depth,
                object_distance_m=seg.distance_m if seg is not None and near else None,
            )
            if fr.box_xywh is not None:
                sources["flow"] = fr.box_xywh
                noise = 1.0
                if adapt:
                    x0, y0 = max(int(prior[0]), 0), max(int(prior[1]), 0)
                    patch = gray[y0 : y0 + max(int(prior[3]), 4), x0 : x0 + max(int(prior[2]), 4)]
                    noise = flow_noise_scale(
                        laplacian_variance(patch) if patch.size >= 16 else 0.0, sharp_var=cfg.flow_sharp_var
                    )
                R = box_R(fr.box_xywh, *cfg.flow_std) * noise
                if check_flow:
                    self.flow_check.add_flow(k, fr.box_xywh)
                    flow_check = self.flow_check.scale(cfg.siamese_std[0], cfg.flow_std[0])
                    R = R * flow_check
                self._flow_interior = 0.8 * self._flow_interior + 0.2 * fr.interior
                measure = cfg.flow_measure
                if measure == "auto":
                    measure = "box" if self._flow_interior >= cfg.flow_interior_min else "motion"
                if flow_before is not None and measure == "motion":
                    flow_measure = "motion"
                    shift_var = (cfg.flow_shift_std * side / dt) ** 2 * noise
                    measurements.append(
                        motion_measurement("flow", flow_before, fr.box_xywh, prior, dt, shift_var, R[2:, 2:])
                    )
                else:  # the box (also on the first flow frame, when there is no motion yet)
                    flow_measure = "box"
                    measurements.append(Measurement("flow", xywh_to_cxcywh(fr.box_xywh), R, gate=True))
            lat["flow"] = (time.perf_counter() - t0) * 1e3

        # the filter
        t0 = time.perf_counter()
        info = kf.step(measurements, dt)
        assert kf.k == k
        box = keep_on_image(kf.box_xywh(), W, H)
        lat["kalman"] = (time.perf_counter() - t0) * 1e3
        if (
            use_flow
            and self.flow.box_xywh is not None
            # measuring only motion, the flow's box just carries the features: kept on the filter's,
            # the features it keeps (those inside it) stay on the object, not on the background
            and (flow_measure == "motion" or iou_pair(self.flow.box_xywh, box) < cfg.flow_resync_iou)
        ):
            self.flow.resync(box)

        # grasp from the object's point cloud
        cuboid = grasp = None
        if cfg.use_grasp and seg is not None:
            t0 = time.perf_counter()
            pts = seg.points_m
            if len(pts) > 300:  # a cuboid needs no more points than this
                pts = pts[:: len(pts) // 300 + 1]
            self.pf.predict(dt)
            meas = fit_cuboid(pts)
            if meas is not None:
                self.pf.update(meas)
            cuboid = self.pf.estimate()
            if cuboid is not None:
                grasp = grasp_from_cuboid(cuboid)
            lat["grasp"] = (time.perf_counter() - t0) * 1e3
        obj = None
        if cuboid is not None:
            obj = cuboid.position_m
        elif seg is not None and len(seg.points_m):
            obj = np.median(seg.points_m, axis=0)
        elif depth is not None and cam is not None:
            # no segment (the object merged with the hand holding it, or no depth edge around it): the
            # box's centre at the near depth inside it, so the state does not fall back to wait while
            # the object is tracked (the size measure's distance, when it took one this frame)
            d_box = box_distance(depth, box) if d_box is None else d_box
            obj = None if d_box is None else box_point(box, cam.K, d_box)
        dist = None if obj is None else end_effector_distance(obj, np.asarray(cfg.ee_offset_cam_m))
        state = self.state_machine.step(dist if self._failures < cfg.reinit_after_failures else None)

        # hand the newest frame to the Siamese worker (if idle), centred on the filter's estimate
        t0 = time.perf_counter()
        self.worker.submit(k, rgb, box)
        worker_ms += (time.perf_counter() - t0) * 1e3 if cfg.siamese_mode == "lockstep" else 0.0

        # lost: re-trigger the detector (the next frame starts from its box)
        if self._failures >= cfg.reinit_after_failures:
            t0 = time.perf_counter()
            res = self.initialiser(frame) if cfg.detector or cfg.keypoints else InitResult(None, "none")
            lat["init"] = (time.perf_counter() - t0) * 1e3
            if res.box_xywh is not None:
                self._failures = 0
                sources[res.source] = res.box_xywh
                init_source = res.source
                self._reanchor(kf, gray, res.box_xywh, k)
                self.worker.reset(rgb, res.box_xywh, k)
                box = res.box_xywh.copy()

        if cfg.box_in_image:
            box = clip_to_image(box, W, H)
        lat["fused"] = (time.perf_counter() - t_start) * 1e3 - worker_ms
        return TrackResult(
            index=frame.index,
            t_ns=frame.t_ns,
            box_xywh=box,
            box_cov=kf.box_cov(),
            sources=sources,
            latency_ms=lat,
            cuboid=cuboid,
            grasp=grasp,
            approach_state=state,
            siamese_score=siamese_score,
            siamese_delay_frames=siamese_delay,
            init_source=init_source,
            fused=info.fused,
            rejected=info.rejected,
            flow_measure=flow_measure,
            flow_check=flow_check,
            object_points_m=None if seg is None else seg.points_m,
            object_distance_m=None if seg is None else seg.distance_m,
            ee_distance_m=dist,
        )
