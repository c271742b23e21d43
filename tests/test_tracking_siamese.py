"""THOR memory, matchers and the late Siamese worker (pipelines/fast_tracking/siamese.py)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from app.generate.tracking_sequences import make_sequence
from pipelines.common.errors import MissingDependencyError
from pipelines.fast_tracking.siamese import MATCHERS, NCCMatcher, SiameseWorker
from pipelines.fast_tracking.thor import (
    ThorMemory,
    appearance_vector,
    centred_like,
    gram_diversity,
    verification_margins,
)
from pipelines.metrics import iou


def _seq():  # type: ignore[no-untyped-def]
    return make_sequence("simple", seed=3, n_frames=40)


def test_ncc_matcher_follows_the_object() -> None:
    s = _seq()
    m = NCCMatcher()
    h = m.init(s.frames[0].color, s.gt_xywh[0])
    hint = s.gt_xywh[0]
    for i in range(1, 40, 3):
        box, score = m.match(h, s.frames[i].color, hint)
        assert box is not None and score > 0.5
        assert float(iou(box, s.gt_xywh[i])) > 0.5, i
        hint = box


def test_stm_is_fifo_updated_every_kth_call_and_ltm_keeps_diverse_templates() -> None:
    rng = np.random.default_rng(0)
    img = (rng.random((100, 100, 3)) * 255).astype(np.uint8)
    mem = ThorMemory(
        NCCMatcher(), stm_size=2, ltm_size=3, update_every=2, stm_consistent_gamma=2.0, ltm_lower_bound=-1
    )
    mem.reset(img, np.array([10.0, 10, 20, 20]), 0)
    assert len(mem.stm) == 1 and len(mem.ltm) == 1
    mem.update(img, np.array([12.0, 10, 20, 20]), 1)  # 1st call: not a k-th one
    assert len(mem.stm) == 1
    mem.update(img, np.array([12.0, 10, 20, 20]), 2)
    assert len(mem.stm) == 2 and mem.stm[-1].step == 2
    for step in (4, 6):  # FIFO: the oldest goes out
        mem.update(img, np.array([12.0, 10, 20, 20]), step - 1)
        mem.update(img, np.array([40.0, 40, 20, 20]), step)
    assert [t.step for t in mem.stm] == [4, 6]
    # the LTM is full (base + 2); a near-copy of a member does not enter, a new view does
    assert len(mem.ltm) == 3
    before = [t.step for t in mem.ltm]
    near = mem._template(img, mem.ltm[1].box_xywh + np.array([0.5, 0, 0, 0]), 99)
    assert not mem.consider_for_ltm(near) and [t.step for t in mem.ltm] == before
    other = (rng.random((100, 100, 3)) * 255).astype(np.uint8)
    assert mem.consider_for_ltm(mem._template(other, np.array([60.0, 60, 20, 20]), 100))
    assert mem.ltm[0].step == 0  # the base template stays


def test_gram_diversity() -> None:
    rng = np.random.default_rng(0)
    img = (rng.random((64, 64, 3)) * 255).astype(np.uint8)
    a = appearance_vector(img, np.array([0.0, 0, 30, 30]))
    b = appearance_vector(img, np.array([30.0, 30, 30, 30]))
    assert gram_diversity([a, a]) == pytest.approx(0.0, abs=1e-5)
    assert gram_diversity([a, b]) > 0.5


def test_choice_uses_stm_when_it_agrees_and_ltm_otherwise() -> None:
    mem = ThorMemory(NCCMatcher(), iou_threshold=0.5)
    a = np.array([0.0, 0, 10, 10])
    assert mem.choose((a, 0.9), (a + [1, 0, 0, 0], 0.7))[2] == "stm"
    assert mem.choose((a, 0.9), (a + [30, 0, 0, 0], 0.7))[2] == "ltm"
    assert mem.choose((None, 0.0), (a, 0.7))[2] == "ltm"


def test_ltm_recovers_when_the_stm_drifted_and_resets_the_stm() -> None:
    s = _seq()
    mem = ThorMemory(NCCMatcher(), stm_size=2, ltm_size=2)
    mem.reset(s.frames[0].color, s.gt_xywh[0], 0)
    # poison the STM with a template of the background
    mem.stm.clear()
    mem.stm.append(mem._template(s.frames[0].color, np.array([20.0, 20, 26, 38]), 0))
    box, _score, which = mem.track(s.frames[2].color, s.gt_xywh[1], 2)
    assert which == "ltm" and box is not None and float(iou(box, s.gt_xywh[2])) > 0.5
    assert len(mem.stm) == 1


@pytest.mark.parametrize("mode", ["lockstep", "thread"])
def test_worker_delivers_late(mode: str) -> None:
    s = _seq()
    w = SiameseWorker(ThorMemory(NCCMatcher()), mode=mode, period=3)
    w.reset(s.frames[0].color, s.gt_xywh[0], 0)
    got = []
    for k in range(1, 20):
        r = w.poll(k)
        if r is not None:
            got.append((k, r))
        w.submit(k, s.frames[k].color, s.gt_xywh[k - 1])
        if mode == "thread":
            time.sleep(0.01)
    w.wait()
    assert got
    for k, r in got:
        assert r.step < k and r.box_xywh is not None
        assert float(iou(r.box_xywh, s.gt_xywh[r.step])) > 0.5
        if mode == "lockstep":
            assert k - r.step == 3
    steps = [r.step for _, r in got]
    assert steps == sorted(steps)


def test_nanotrack_without_weights_says_how_to_supply_them(tmp_path: Path) -> None:
    with pytest.raises(MissingDependencyError, match="--models-dir"):
        MATCHERS.create("nanotrack", models_dir=tmp_path)


def test_nanotrack_tracks_with_thor(models_dir: Path) -> None:
    s = _seq()
    mem = ThorMemory(MATCHERS.create("nanotrack", models_dir=models_dir), stm_size=1, ltm_size=2)
    mem.reset(s.frames[0].color, s.gt_xywh[0], 0)
    ious = []
    for i in range(3, 31, 3):  # NanoTrack's box lags the growth of an approaching object later on
        box, score, _ = mem.track(s.frames[i].color, None, i)
        ious.append(float(iou(box, s.gt_xywh[i])) if box is not None else 0.0)
    assert np.mean(ious) > 0.5, ious


def _object_scene(shift: int = 0) -> np.ndarray:
    """A plain grey image with a textured 30x40 object at (40 + shift, 30)."""
    rng = np.random.default_rng(5)
    img = np.full((120, 160, 3), 90, np.uint8)
    img[30:70, 40 + shift : 70 + shift] = (rng.random((40, 30, 3)) * 255).astype(np.uint8)
    return img


def test_verification_tells_which_box_is_on_the_object() -> None:
    mem = ThorMemory(NCCMatcher(), verify=True)
    on = np.array([40.0, 30, 30, 40])
    mem.reset(_object_scene(), on, 0)
    img = _object_scene(shift=12)  # the object moved 12 px to the right
    moved = on + [12, 0, 0, 0]
    margins = mem.verify(img, moved, on)  # the Siamese box followed it, the filter's stayed
    assert margins is not None
    d_pos, d_size = margins
    assert d_pos > 0.3 and abs(d_size) < 0.05
    d_pos, _ = mem.verify(img, on, moved) or (0.0, 0.0)  # the other way round
    assert d_pos < -0.3
    # on the object, the object's size looks more like it than a box half again as large
    big = np.array([moved[0] - 7.5, moved[1] - 10, 45, 60])
    _, d_size = mem.verify(img, moved, big) or (0.0, 0.0)
    assert d_size > 0.1
    _, d_size = mem.verify(img, big, moved) or (0.0, 0.0)
    assert d_size < -0.1
    assert ThorMemory(NCCMatcher()).verify(img, moved, on) is None  # not verifying: no margins


def _changing_scene(a: float, distractor: bool) -> np.ndarray:
    """The object's texture at (40, 30) moved from T0 towards another by ``a``; a distractor at (110, 60)
    that looks more like T0 than the object does at ``a`` = 0.6 (a hand under a clear cup taken)."""
    rng = np.random.default_rng(7)
    t0, t1, other = (rng.random((3, 40, 30, 3)) - 0.5) * 200
    img = np.full((120, 160, 3), 90.0)
    img[30:70, 40:70] = 128 + (1 - a) * t0 + a * t1
    if distractor:
        img[60:100, 110:140] = 128 + 0.55 * t0 + 0.45 * other
    return np.clip(img, 0, 255).astype(np.uint8)


def test_recent_appearances_follow_an_object_whose_look_changes() -> None:
    on, off = np.array([40.0, 30, 30, 40]), np.array([110.0, 60, 30, 40])
    margins = {}
    for recent in (0, 2):
        mem = ThorMemory(NCCMatcher(), verify=True, verify_recent=recent, verify_agree_iou=0.5)
        mem.reset(_changing_scene(0.0, False), on, 0)
        for a in (0.2, 0.4, 0.5):  # the Siamese box and the filter's agree on the object
            mem.verify(_changing_scene(a, False), on, on)
        assert len(mem.recent) == recent  # a FIFO of ``verify_recent``
        if recent:
            first = mem.recent[0]
            # a box that overlaps the filter's but looks less like the object is not kept
            d_pos, d_size = mem.verify(_changing_scene(0.5, False), on + [4, 3, 0, 0], on) or (0.0, 0.0)
            assert d_pos + d_size < 0 and mem.recent[0] is first
        # the Siamese box jumped to the distractor, the filter's box stayed on the object
        margins[recent] = mem.verify(_changing_scene(0.6, True), off, on)
        assert len(mem.recent) == recent  # a box away from the filter's is not kept
    assert margins[0] is not None and margins[2] is not None
    assert margins[0][0] > 0.05  # against the first template alone the distractor looks more like it
    assert margins[2][0] < -0.1  # against its recent look the object wins
    mem.reset(_changing_scene(0.0, False), on, 0)
    assert not mem.recent  # a reset forgets them


def test_the_tracker_passes_the_recent_appearances_to_its_memory() -> None:
    from pipelines.fast_tracking.config import TrackerConfig
    from pipelines.fast_tracking.runner import FastTracker

    cfg = TrackerConfig(
        matcher="ncc", siamese_verify=0.05, siamese_verify_recent=2, detector=None, keypoints=None
    )
    tracker = FastTracker(cfg)
    try:
        mem = tracker.worker.memory
        assert mem.recent.maxlen == 2 and mem.verify_agree_iou == cfg.thor_iou_threshold
    finally:
        tracker.close()


def test_verification_margins_split_the_whole_box_margin() -> None:
    d_pos, d_size = verification_margins(0.9, 0.7, 0.5)
    assert d_pos == pytest.approx(0.2) and d_size == pytest.approx(0.2)
    assert d_pos + d_size == pytest.approx(0.9 - 0.5)
    np.testing.assert_allclose(
        centred_like(np.array([10.0, 20, 4, 6]), np.array([0.0, 0, 8, 2])), [8, 22, 8, 2]
    )
