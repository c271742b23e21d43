"""End-to-end runs of the fast tracker (pipelines/fast_tracking/runner.py) and its initialisation."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.generate.tracking_sequences import make_sequence
from pipelines.common.boxes import clip_to_image
from pipelines.common.detectors import Detection
from pipelines.common.errors import HandoverStudioError
from pipelines.common.types import BLAZEPOSE_33, Frame, Keypoints
from pipelines.fast_tracking.config import ABLATIONS, TrackerConfig
from pipelines.fast_tracking.initialisation import Initialiser, InitResult, pick_detection, wrist_box
from pipelines.fast_tracking.runner import FastTracker, TrackResult
from pipelines.metrics import iou, tracking_metrics


def _cfg(**kw: object) -> TrackerConfig:
    base: dict[str, object] = dict(matcher="ncc", siamese_mode="lockstep", detector=None, keypoints=None)
    base.update(kw)
    return TrackerConfig(**base)  # type: ignore[arg-type]


def _box(r: TrackResult) -> np.ndarray:
    assert r.box_xywh is not None
    return r.box_xywh


def _run(tracker: FastTracker, seq, init: bool = True) -> list[TrackResult]:  # type: ignore[no-untyped-def]
    tracker.reset(tuple(seq.gt_xywh[0]) if init else None)
    return [tracker.step(f) for f in seq.frames]


def test_full_tracker_on_a_synthetic_approach() -> None:
    seq = make_sequence("simple", seed=2, n_frames=60)
    res = _run(FastTracker(_cfg()), seq)
    m = tracking_metrics([r.box_xywh for r in res], seq.gt_xywh, seq.absent)
    assert m["iou_mean"] > 0.75 and m["iou_min"] > 0.3, m
    late = [r for r in res if r.siamese_delay_frames is not None]
    assert late and all(r.siamese_delay_frames == 3 for r in late)  # lockstep: 3 frames late
    assert any(r.cuboid is not None for r in res) and any(r.grasp is not None for r in res)
    assert {"flow", "depth", "kalman", "fused"} <= set(res[-1].latency_ms)
    assert res[-1].approach_state in ("walk", "move_ee", "grasp")
    with pytest.raises(dataclasses.FrozenInstanceError):
        res[0].index = 5  # type: ignore[misc]


def test_a_late_siamese_box_is_the_object_where_it_was_at_its_own_step() -> None:
    """Delay compensation fuses a late box at the step it names: that step must be the frame the
    Siamese saw. Every 6th frame, 6 late, the box lies on the object of its own frame, not the current one."""
    seq = make_sequence("simple", seed=1, n_frames=60)
    res = _run(FastTracker(_cfg(siamese_period=6)), seq)

    def centre(b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=np.float64)
        return b[:2] + b[2:] / 2

    own, now = [], []
    for k, r in enumerate(res):
        box = r.sources.get("siamese")
        if box is None or r.siamese_delay_frames is None:
            continue
        assert r.siamese_delay_frames == 6
        own.append(np.linalg.norm(centre(box) - centre(seq.gt_xywh[k - 6])))
        now.append(np.linalg.norm(centre(box) - centre(seq.gt_xywh[k])))
    assert len(own) >= 6
    assert max(own) < 4.0, own
    assert np.median(now) > 10.0, now  # the object moved in between: the check can tell the steps apart


def test_without_depth_the_depth_stage_is_skipped() -> None:
    seq = make_sequence("simple", seed=2, n_frames=30, with_depth=False)
    res = _run(FastTracker(_cfg()), seq)
    assert all(r.sources["depth"] is None and "depth" not in r.latency_ms for r in res)
    m = tracking_metrics([r.box_xywh for r in res], seq.gt_xywh)
    assert m["iou_mean"] > 0.6


def test_depth_beyond_its_range_is_reported_but_not_fused() -> None:
    # the object comes from 1.6 m to 0.45 m: far away depth gives its distance, not a box to fuse
    seq = make_sequence("simple", seed=2, n_frames=60)
    res = _run(FastTracker(_cfg(depth_max_distance_m=1.0)), seq)
    far = [r for r in res if r.object_distance_m is not None and r.object_distance_m > 1.0]
    near = [r for r in res if r.object_distance_m is not None and r.object_distance_m < 1.0]
    assert far and near
    assert all(r.sources["depth"] is not None and "depth" not in r.fused for r in far)
    assert any("depth" in r.fused for r in near)
    assert far[0].approach_state != "wait" or far[-1].approach_state != "wait"  # the distance still counts
    unlimited = _run(FastTracker(_cfg(depth_max_distance_m=100.0)), seq)
    assert any("depth" in r.fused for r in unlimited if r.object_distance_m and r.object_distance_m > 1.0)


def test_approach_state_keeps_the_object_when_no_segment_is_plausible() -> None:
    # every depth segment rejected (an IoU with the prediction above 1 is impossible), as when the
    # object merges with the hand holding it: the state comes from the depth at the box's centre, not
    # "wait" for want of a segment, and its distance is the truth's within a few centimetres
    seq = make_sequence("simple", seed=2, n_frames=40)
    cfg = _cfg(depth_min_iou=1.01)
    res = _run(FastTracker(cfg), seq)
    assert all(r.sources["depth"] is None for r in res)
    late = res[5:]
    assert all(r.approach_state in ("walk", "move_ee") and r.ee_distance_m is not None for r in late)
    for r, gt in zip(late, seq.gt_xywh[5:], strict=True):
        cx, cy = gt[0] + gt[2] / 2, gt[1] + gt[3] / 2
        depth = seq.frames[r.index].depth_m
        assert depth is not None and r.ee_distance_m is not None
        z = float(np.median(depth[int(cy) - 2 : int(cy) + 3, int(cx) - 2 : int(cx) + 3]))
        assert (
            abs(r.ee_distance_m - np.linalg.norm(_centre_point(seq, cx, cy, z) - cfg.ee_offset_cam_m)) < 0.05
        )
    # without depth there is no distance: the state waits
    flat = make_sequence("simple", seed=2, n_frames=20, with_depth=False)
    assert all(r.approach_state == "wait" and r.ee_distance_m is None for r in _run(FastTracker(cfg), flat))


def _centre_point(seq, cx: float, cy: float, z: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    K = seq.frames[0].camera.K
    return np.array([(cx - K[0, 2]) * z / K[0, 0], (cy - K[1, 2]) * z / K[1, 1], z])


def test_segment_distance_measures_the_size_after_a_plausible_segment() -> None:
    # the object approaches from 1.6 m to 0.45 m: after the first plausible segment, the distance of
    # every segment near the prediction measures the box's size; off, or without depth, it never does
    seq = make_sequence("simple", seed=2, n_frames=60)
    on = _run(FastTracker(_cfg(depth_size_distance="segment")), seq)
    sized = [i for i, r in enumerate(on) if "depth_size" in r.fused]
    assert len(sized) > 20 and sized[0] > 0  # not before a segment has given the object's metric size
    off = _run(FastTracker(_cfg(depth_size_std=0.0)), seq)
    assert not any("depth_size" in r.fused or "depth_size" in r.rejected for r in off)
    flat = make_sequence("simple", seed=2, n_frames=20, with_depth=False)
    assert not any("depth_size" in r.fused for r in _run(FastTracker(_cfg()), flat))
    m = tracking_metrics([r.box_xywh for r in on], seq.gt_xywh, seq.absent)
    assert m["iou_mean"] > 0.75, m


def test_box_distance_sizes_the_box_from_the_given_box_on(monkeypatch: pytest.MonkeyPatch) -> None:
    # the object starts at 1.6 m: with depth's range set at 1.0 m no segment is plausible and near
    # until it is close, so the segment's distance sizes the box late; the depth in the box's centre
    # sizes it from the first frame after the given box, whatever the segments
    seq = make_sequence("simple", seed=2, n_frames=60)

    def sized(**kw: object) -> list[int]:
        res = _run(FastTracker(_cfg(depth_max_distance_m=1.0, **kw)), seq)
        return [i for i, r in enumerate(res) if "depth_size" in r.fused or "depth_size" in r.rejected]

    by_box, by_segment = sized(), sized(depth_size_distance="segment")
    assert by_box[0] == 1 and len(by_box) > 50
    assert by_segment and by_segment[0] > 10
    assert not sized(depth_size_std=0.0)
    # a skeleton's wrist box is not the object's size: the metric size waits for a plausible segment
    skel = FastTracker(_cfg(depth_max_distance_m=1.0))
    skel.reset(None)
    monkeypatch.setattr(
        skel, "initialiser", lambda frame: InitResult(np.asarray(seq.gt_xywh[0], float), "skeleton", 1.0)
    )
    res = [skel.step(f) for f in seq.frames]
    assert res[0].init_source == "skeleton"
    assert [i for i, r in enumerate(res) if "depth_size" in r.fused][0] > 10
    flat = make_sequence("simple", seed=2, n_frames=20, with_depth=False)
    res = _run(FastTracker(_cfg()), flat)
    assert not any("depth_size" in r.fused for r in res)
    with pytest.raises(HandoverStudioError, match="valid"):
        FastTracker(_cfg(depth_size_distance="nope"))


def test_the_depth_segment_choice_reaches_the_segmenter() -> None:
    """``parts`` (the default) merges the object's parts, ``best`` keeps the paper's single segment; an
    unknown name is refused by name."""
    assert FastTracker(_cfg()).depth.merge_parts
    assert not FastTracker(_cfg(depth_segment="best")).depth.merge_parts
    assert FastTracker(_cfg(depth_parts_depth_m=0.05)).depth.merge_depth_m == 0.05
    with pytest.raises(HandoverStudioError, match="parts, best"):
        FastTracker(_cfg(depth_segment="nope"))


def test_siamese_only_ablation_uses_no_flow_or_depth() -> None:
    seq = make_sequence("simple", seed=2, n_frames=20)
    res = _run(FastTracker(_cfg(ablation="siamese")), seq)
    assert all(r.sources["flow"] is None and r.sources["depth"] is None for r in res)
    assert any(r.sources["siamese"] is not None for r in res)
    with pytest.raises(HandoverStudioError, match="valid"):
        FastTracker(_cfg(ablation="nope"))
    assert "full" in ABLATIONS


def test_thread_mode_and_thread_safety() -> None:
    seq = make_sequence("simple", seed=4, n_frames=30)
    tr = FastTracker(_cfg(siamese_mode="thread"))
    tr.reset(tuple(seq.gt_xywh[0]))
    out: list[TrackResult] = []
    errors: list[BaseException] = []

    def work(frames: list[Frame]) -> None:
        try:
            for f in frames:
                out.append(tr.step(f))
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    work(seq.frames)  # the real worker thread: results arrive late, whenever it is done
    assert float(iou(_box(out[-1]), seq.gt_xywh[-1])) > 0.5
    assert any(r.siamese_delay_frames is not None for r in out)
    # two threads stepping one instance at once: step() serialises them, nothing breaks
    threads = [threading.Thread(target=work, args=(seq.frames[i::2],)) for i in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    tr.close()
    assert not errors and len(out) == 60


def test_skeleton_initialisation_from_recorded_keypoints() -> None:
    seq = make_sequence("simple", seed=1, n_frames=5)
    init = Initialiser(detector=None, keypoints=None)
    res = init(seq.frames[0])
    assert res.source == "skeleton" and res.box_xywh is not None
    c = res.box_xywh[:2] + res.box_xywh[2:] / 2
    g = seq.gt_xywh[0]
    assert np.hypot(*(c - (g[:2] + g[2:] / 2))) < 2 * max(g[2], g[3])
    tr = FastTracker(_cfg())
    r0 = _run(tr, seq, init=False)[0]
    assert r0.init_source == "skeleton" and r0.sources["skeleton"] is not None


def test_wrist_box_and_detection_choice() -> None:
    xy = np.full((33, 2), np.nan)
    conf = np.zeros(33)
    xy[BLAZEPOSE_33.index("right_wrist")] = (100, 100)
    xy[BLAZEPOSE_33.index("right_elbow")] = (100, 150)
    conf[[BLAZEPOSE_33.index("right_wrist"), BLAZEPOSE_33.index("right_elbow")]] = 0.9
    box, side = wrist_box(Keypoints(BLAZEPOSE_33, xy, conf), 640, 480)  # type: ignore[misc]
    assert side == "right"
    np.testing.assert_allclose(box, [100 - 22.5, 80 - 22.5, 45, 45])  # beyond the wrist, 0.9 forearm
    near = Detection(np.array([90.0, 70, 20, 20]), 0.4, 41, "cup")
    far = Detection(np.array([500.0, 400, 20, 20]), 0.6, 39, "bottle")
    person = Detection(np.array([0.0, 0, 300, 400]), 0.9, 0, "person")
    assert pick_detection([near, far, person], np.array([100.0, 80])) is near
    assert pick_detection([near, far, person]) is far
    assert pick_detection([person]) is None
    # with a wrist, a detection far from the hand is not the handed object
    assert pick_detection([far, person], np.array([100.0, 80]), max_wrist_distance_px=90) is None


@pytest.mark.slow
def test_end_to_end_on_a_generated_recording(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from app.commands.track import load_ground_truth, open_source
    from app.generate.scenes.approach import generate_approach

    path = generate_approach(tmp_path / "a.mcap", scenario="simple", seed=3, seconds=1.5)
    src = open_source(path)
    gt = load_ground_truth(path, src, None)
    assert gt is not None
    tr = FastTracker(_cfg())
    x, y, w, h = (float(v) for v in gt[0][0])
    tr.reset((x, y, w, h))
    boxes = [tr.step(src.frame(i)).box_xywh for i in range(len(src))]
    src.close()
    m = tracking_metrics(boxes, gt[0], gt[1])
    assert m["iou_mean"] > 0.6, m


def _jump_sequence(n: int = 30, jump_at: int = 12) -> tuple[list[Frame], np.ndarray]:
    """A textured square on a static textured background that jumps 45 px sideways at ``jump_at``
    (an object thrown across the view by a swing): flow and depth see only the background there."""
    rng = np.random.default_rng(5)
    bg = cv2.GaussianBlur((rng.random((240, 320, 3)) * 255).astype(np.uint8), (0, 0), 2)
    obj = (rng.random((36, 36, 3)) * 255).astype(np.uint8)
    obj[::6] = 255
    frames, gt = [], []
    for i in range(n):
        x, y = (100 + i, 100) if i < jump_at else (145 + i, 100)
        img = bg.copy()
        img[y : y + 36, x : x + 36] = obj
        frames.append(Frame(index=i, t_ns=i * 33_333_333, color=img))
        gt.append((x, y, 36, 36))
    return frames, np.array(gt, float)


def test_a_confident_disagreeing_siamese_result_reanchors_the_filter(models_dir: Path) -> None:
    frames, gt = _jump_sequence()
    ious = {}
    for after in (0, 1):
        # the flow's own box follows the background: only a re-anchoring gets the filter off it
        cfg = _cfg(
            matcher="nanotrack-thor", ablation="siamese_flow", reanchor_after=after, flow_measure="box"
        )
        tr = FastTracker(cfg, models_dir=models_dir)
        tr.reset(tuple(gt[0]))
        res = [tr.step(f) for f in frames]
        ious[after] = [float(iou(_box(r), g)) for r, g in zip(res, gt, strict=True)]
        if after:
            assert any(r.init_source == "siamese" for r in res[12:])
        tr.close()
    assert np.mean(ious[1][-8:]) > 0.7, ious[1]
    assert np.mean(ious[1][-8:]) > np.mean(ious[0][-8:]) + 0.3, ious


def test_the_reported_box_is_the_part_in_the_image_when_the_object_leaves_it() -> None:
    """An object rising out of the top of the image (held up close to the camera): the truth is its
    visible part; the filter keeps its whole box (the prediction carries it on upward), and the box it
    reports is that box's part inside the image."""
    rng = np.random.default_rng(3)
    W, H = 320, 240
    bg = cv2.GaussianBlur((rng.random((H, W, 3)) * 255).astype(np.uint8), (0, 0), 2)
    obj = (rng.random((60, 50, 3)) * 255).astype(np.uint8)
    obj[::7] = 255
    frames, gt = [], []
    for i in range(36):
        x, y = 130, 120 - 6 * i  # leaves through the top from frame 20 on
        img = bg.copy()
        y0, y1 = max(y, 0), max(y + 60, 0)
        if y1 > y0:
            img[y0:y1, x : x + 50] = obj[y0 - y : y1 - y]
        frames.append(Frame(index=i, t_ns=i * 33_333_333, color=img))
        gt.append((x, y0, 50, y1 - y0))
    truth = np.array(gt, float)
    absent = truth[:, 3] <= 0
    res = {}
    for in_image in (True, False):
        tr = FastTracker(_cfg(box_in_image=in_image))
        tr.reset(tuple(truth[0]))
        res[in_image] = np.array([tr.step(f).box_xywh for f in frames])
        tr.close()
    whole, part = res[False], res[True]
    assert (whole[:, 1] < -10).any()  # the whole box hangs off the top
    np.testing.assert_allclose(part, clip_to_image(whole, W, H))  # the same filter, its part in the image
    assert (
        (part[:, :2] >= 0).all()
        and (part[:, 0] + part[:, 2] <= W).all()
        and (part[:, 1] + part[:, 3] <= H).all()
    )
    leaving = (truth[:, 1] == 0) & ~absent
    m_part = tracking_metrics(part[leaving], truth[leaving])
    m_whole = tracking_metrics(whole[leaving], truth[leaving])
    assert m_part["iou_mean"] > m_whole["iou_mean"] + 0.05, (m_part, m_whole)


def test_depth_segments_of_another_shape_are_not_plausible() -> None:
    from pipelines.fast_tracking.depth_segmentation import plausible_segment as _plausible

    prior = np.array([100.0, 100, 40, 40])
    tall = np.array([100.0, 90, 34, 60])  # the object merged with the forearm above it
    assert _plausible(tall, prior)  # area and overlap alone let it through
    assert not _plausible(tall, prior, max_aspect_ratio=1.3)
    assert _plausible(np.array([102.0, 101, 42, 38]), prior, max_aspect_ratio=1.3)


@pytest.mark.slow
def test_flow_measures_only_motion_on_the_real_textureless_cup(shared_dir: Path, models_dir: Path) -> None:
    # the CORSMAL cup is one red colour: the flow's features sit on its outline and the table behind
    # it, and as the cup is lifted its box stays on the table (IoU 0.37 at the end as a box
    # measurement). `auto` sees the features on the outline and fuses only the flow's motion.
    from app.eval.tracking_bench.data import load_recording
    from app.eval.tracking_bench.real_registry import LABELS_ROOT

    seq = load_recording(
        shared_dir / "data/corsmal/handover_c1.mp4", None, None, str(LABELS_ROOT / "corsmal/handover_c1")
    )
    scores, used = {}, {}
    for measure in ("box", "auto"):
        # with THOR's template updates (0.95), the setting these figures were measured with
        cfg = _cfg(matcher="nanotrack-thor", flow_measure=measure, thor_update_score=0.95)
        tr = FastTracker(cfg, models_dir=models_dir)
        x, y, w, h = (float(v) for v in seq.gt[0])
        tr.reset((x, y, w, h))
        res = [tr.step(f) for f in seq.frames]
        tr.close()
        scores[measure] = tracking_metrics(np.array([r.box_xywh for r in res]), seq.gt, seq.absent)
        used[measure] = [r.flow_measure for r in res[1:]]
    assert set(used["box"]) == {"box"}
    assert used["auto"][:3] == ["box"] * 3 and used["auto"].count("motion") > 30, used["auto"]
    assert scores["box"]["iou_mean"] < 0.8 < 0.9 < scores["auto"]["iou_mean"], scores
    assert scores["auto"]["iou_min"] > scores["box"]["iou_min"] + 0.3, scores


def test_unknown_ablation_or_flow_measure_is_refused_by_name() -> None:
    with pytest.raises(HandoverStudioError, match="unknown ablation 'fancy'; valid: full, siamese"):
        FastTracker(_cfg(ablation="fancy"))
    with pytest.raises(HandoverStudioError, match="unknown flow_measure 'both'; valid: auto, box, motion"):
        FastTracker(_cfg(flow_measure="both"))
    with pytest.raises(HandoverStudioError, match="unknown flow_motion 'affine'; valid: similarity"):
        _cfg(
            flow_motion="affine"
        ).check()  # the choice checks need no tracker (a command line runs them first)
    with pytest.raises(HandoverStudioError, match="unknown siamese_mode 'async'"):
        FastTracker(_cfg(siamese_mode="async"))
    with pytest.raises(HandoverStudioError, match="flow_window 1 is below 3"):
        _cfg(flow_window=1).check()
    with pytest.raises(HandoverStudioError, match="flow_levels -1 is below 0"):
        _cfg(flow_levels=-1).check()
    with pytest.raises(HandoverStudioError, match="flow_min_good 3 is below 4"):
        _cfg(flow_min_good=3).check()
    with pytest.raises(HandoverStudioError, match="flow_check_rate 1.5 is not between 0 and 1"):
        _cfg(flow_check_rate=1.5).check()


@pytest.mark.slow
def test_a_start_from_the_wrist_gives_way_to_the_detector(shared_dir: Path, models_dir: Path) -> None:
    # the real CORSMAL cup hidden (inpainted) in the first 12 frames: the tracker starts from the
    # wrist, on the hand; with redetect_every the detector runs again while the box is the wrist's, and
    # its cup box replaces it once the cup shows. Without it the box stays the wrist's.
    from app.eval.tracking_bench.data import load_recording
    from app.eval.tracking_bench.real_registry import LABELS_ROOT

    seq = load_recording(
        shared_dir / "data/corsmal/handover_c2.mp4", None, 30, str(LABELS_ROOT / "corsmal/handover_c2")
    )
    frames = []
    for i, fr in enumerate(seq.frames):
        x, y, w, h = (int(v) for v in seq.gt[i])
        xy = np.full((len(BLAZEPOSE_33), 2), np.nan)
        conf = np.zeros(len(BLAZEPOSE_33))
        for name, p in (("right_wrist", (x + w * 0.3, y + h * 0.6)), ("right_elbow", (x - 1.5 * w, y + h))):
            xy[BLAZEPOSE_33.index(name)] = p
            conf[BLAZEPOSE_33.index(name)] = 0.9
        color = fr.color.copy()
        if i < 12:  # inpainted from around it: a flat patch in the hand is an object (a "book") up close
            mask = np.zeros(color.shape[:2], np.uint8)
            mask[y - 10 : y + h + 10, x - 10 : x + w + 10] = 255
            color = cv2.inpaint(color, mask, 5, cv2.INPAINT_TELEA)
        frames.append(dataclasses.replace(fr, color=color, keypoints=Keypoints(BLAZEPOSE_33, xy, conf)))
    runs = {}
    for every in (0, 5):
        tr = FastTracker(
            _cfg(matcher="nanotrack-thor", detector="yolox", redetect_every=every), models_dir=models_dir
        )
        tr.reset(None)
        runs[every] = [tr.step(f) for f in frames]
        tr.close()
    for every, res in runs.items():
        assert res[0].init_source == "skeleton", (every, res[0].init_source)
    assert not any(r.init_source == "detector" for r in runs[0])
    switched = [i for i, r in enumerate(runs[5]) if r.init_source == "detector"]
    assert switched and 12 <= switched[0] <= 17, switched
    last = [float(iou(_box(r), g)) for r, g in zip(runs[5][-5:], seq.gt[-5:], strict=True)]
    stayed = [float(iou(_box(r), g)) for r, g in zip(runs[0][-5:], seq.gt[-5:], strict=True)]
    assert min(last) > 0.8 and max(stayed) < 0.7, (last, stayed)
