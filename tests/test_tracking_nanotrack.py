"""NanoTrack v2 run directly (pipelines/fast_tracking/nanotrack.py): crops, decoding, the shared search."""

from __future__ import annotations

from pathlib import Path
from typing import cast

import cv2
import numpy as np
import pytest

from app.generate.tracking_sequences import make_sequence
from pipelines.common.errors import MissingDependencyError
from pipelines.common.types import Frame
from pipelines.fast_tracking import nanotrack as nt
from pipelines.fast_tracking.siamese import MATCHERS
from pipelines.fast_tracking.thor import ThorMemory
from pipelines.metrics import iou


def _color(frame: Frame) -> np.ndarray:
    assert frame.color is not None
    return frame.color


def test_mean_colour_is_numpys_mean_bit_for_bit() -> None:
    # the padding colour must not change the crops: the same float64 as numpy's mean, faster
    rng = np.random.default_rng(3)
    for shape in ((480, 640, 3), (720, 1280, 3), (7, 5, 3), (4, 4, 4)):
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        ref = img.reshape(-1, shape[2]).mean(axis=0)
        assert np.array_equal(nt.mean_colour(img), ref), shape
    full = np.full((480, 640, 3), 255, np.uint8)
    assert np.array_equal(nt.mean_colour(full), [255.0, 255.0, 255.0])
    f32 = rng.random((6, 6, 3), dtype=np.float32)  # not 8-bit: numpy's own
    assert np.array_equal(nt.mean_colour(f32), f32.reshape(-1, 3).mean(axis=0))


def test_context_side_and_subwindow_padding() -> None:
    # pysot's s_z: sqrt((w + p) (h + p)), p = (w + h) / 2
    assert nt.context_side(40, 20) == pytest.approx(np.sqrt(70 * 50))
    img = np.zeros((50, 60, 3), np.uint8)
    img[:, :30] = 200  # mean colour 100
    crop = nt.subwindow(img, (0.0, 0.0), 20, 20)  # centred on the corner: 3/4 padding
    assert crop.shape == (20, 20, 3)
    assert int(crop[2, 2, 0]) == 100 and int(crop[15, 15, 0]) == 200
    flat = nt.subwindow(img, (500.0, 500.0), 10, 8)  # wholly outside: the mean colour
    assert flat.shape == (8, 8, 3) and np.all(flat == 100)


def _peak_outputs(r: int, c: int, ltrb: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    S = nt.SCORE_SIZE
    cls = np.zeros((1, 2, S, S), np.float32)
    cls[0, 1] = -4.0
    cls[0, 1, r, c] = 6.0
    loc = np.zeros((1, 4, S, S), np.float32)
    loc[0, :, :, :] = np.array(ltrb, np.float32)[:, None, None]
    return cls, loc


def test_decode_finds_the_peak_and_its_box() -> None:
    # a confident peak 3 cells right and 2 up of the centre: offset 48, -32 px in the search crop
    cls, loc = _peak_outputs(nt.SCORE_SIZE // 2 - 2, nt.SCORE_SIZE // 2 + 3, (20, 10, 20, 10))
    d = nt.decode(cls, loc, (40.0, 20.0))
    assert d.dx == pytest.approx(48.0) and d.dy == pytest.approx(-32.0)
    assert (d.w, d.h) == (pytest.approx(40.0), pytest.approx(20.0))
    assert d.score == pytest.approx(1 / (1 + np.exp(-6.0)), rel=1e-4)
    assert d.lr == pytest.approx(d.score * nt.SIZE_LR, rel=1e-4)  # no scale/ratio change: no penalty
    # a box of another shape is penalised: its size learning rate falls
    d2 = nt.decode(*_peak_outputs(8, 8, (40, 5, 40, 5)), (40.0, 20.0))
    assert d2.lr < d.lr * 0.9


def test_decode_window_prefers_the_centre_between_equal_peaks() -> None:
    cls, loc = _peak_outputs(8, 8, (20, 20, 20, 20))
    cls[0, 1, 1, 1] = 6.0  # an equally confident peak at the border of the search
    d = nt.decode(cls, loc, (40.0, 40.0))
    assert abs(d.dx) < 1e-6 and abs(d.dy) < 1e-6
    d0 = nt.decode(cls, loc, (40.0, 40.0), window_influence=0.0)
    assert (d0.dx, d0.dy) in ((0.0, 0.0), (-112.0, -112.0))


def test_without_weights_says_how_to_supply_them(tmp_path: Path) -> None:
    with pytest.raises(MissingDependencyError, match="--models-dir"):
        MATCHERS.create("nanotrack-thor", models_dir=tmp_path)


def test_template_is_found_in_a_search_far_from_its_hint(models_dir: Path) -> None:
    s = make_sequence("simple", seed=3, n_frames=40)
    m = MATCHERS.create("nanotrack-thor", models_dir=models_dir)
    assert not m.stateful
    t = m.init(_color(s.frames[0]), s.gt_xywh[0])
    gt = s.gt_xywh[6]
    off = gt + np.array([0.3 * gt[2], -0.3 * gt[3], 0, 0])  # the filter's box is off by 30 %
    box, score = m.match(t, _color(s.frames[6]), off)
    assert box is not None and score > 0.5
    assert float(iou(box, gt)) > max(float(iou(off, gt)) + 0.1, 0.6)


def test_shared_search_is_computed_once_per_frame_and_hint(
    models_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    s = make_sequence("simple", seed=3, n_frames=10)
    m = cast(nt.SharedSearchNanoTrack, MATCHERS.create("nanotrack-thor", models_dir=models_dir))
    calls = []
    real = m.nets.search_features

    def counted(crop: np.ndarray) -> np.ndarray:  # count the real calls
        calls.append(1)
        return real(crop)

    monkeypatch.setattr(m.nets, "search_features", counted)
    a = m.init(_color(s.frames[0]), s.gt_xywh[0])
    b = m.init(_color(s.frames[1]), s.gt_xywh[1])
    img, hint = _color(s.frames[3]), s.gt_xywh[2]
    ra, rb = m.match(a, img, hint), m.match(b, img, hint)
    assert len(calls) == 1 and ra[0] is not None and rb[0] is not None
    m.match(a, img, hint + 1.0)
    assert len(calls) == 2


def test_thor_memory_over_the_shared_search(models_dir: Path) -> None:
    s = make_sequence("simple", seed=3, n_frames=40)
    matcher = MATCHERS.create("nanotrack-thor", models_dir=models_dir, size_lr=3.0)  # the tracker's setting
    mem = ThorMemory(matcher, stm_size=2, ltm_size=2)
    mem.reset(_color(s.frames[0]), s.gt_xywh[0], 0)
    assert mem.stm[0] is mem.ltm[0]  # a stateless template is shared by both memories
    ious = []
    for i in range(3, 40, 3):  # every 3rd frame, hint = the last box (no filter here)
        box, _, _ = mem.track(_color(s.frames[i]), None, i)
        ious.append(float(iou(box, s.gt_xywh[i])) if box is not None else 0.0)
    assert np.mean(ious) > 0.6, ious


def test_one_update_agrees_with_opencv_tracker_nano(models_dir: Path) -> None:
    # same networks and post-processing (except OpenCV's scale-penalty slip and its integer boxes):
    # from the same template and start box, one update lands on nearly the same box
    s = make_sequence("simple", seed=3, n_frames=12)
    p = cv2.TrackerNano_Params()  # type: ignore[attr-defined]
    p.backbone = str(models_dir / "nanotrack_v2_backbone.onnx")
    p.neckhead = str(models_dir / "nanotrack_v2_head.onnx")
    x, y, w, h = (int(round(v)) for v in s.gt_xywh[0])
    start = np.array([x, y, w, h], float)
    m = MATCHERS.create("nanotrack-thor", models_dir=models_dir, size_lr=nt.SIZE_LR)  # the reference's
    t = m.init(_color(s.frames[0]), start)
    for i in (1, 4, 8, 11):
        ref = cv2.TrackerNano_create(p)  # type: ignore[attr-defined]
        ref.init(np.ascontiguousarray(_color(s.frames[0])[..., ::-1]), (x, y, w, h))
        _, rbox = ref.update(np.ascontiguousarray(_color(s.frames[i])[..., ::-1]))
        box, _ = m.match(t, _color(s.frames[i]), start)
        assert box is not None
        r = np.asarray(rbox, float)
        centre = np.abs((box[:2] + box[2:] / 2) - (r[:2] + r[2:] / 2))
        assert centre.max() <= 3.0 and np.abs(box[2:] - r[2:]).max() <= 2.5, (i, box, r)
