"""Propagation semantics on a synthetic scene where the true box is known."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.labels.boxes import BoxKey
from app.labels.propagation import PROPAGATORS, propagate
from app.labels.store import LabelStore
from pipelines.common.errors import MissingDependencyError
from pipelines.common.types import Frame

REC = "synthetic.mcap"
N = 40


def scene(n: int = N, w: int = 320, h: int = 240, seed: int = 0) -> tuple[list[Frame], np.ndarray]:
    """A textured 40x30 patch moving right 3 px and down 1 px a frame over a fixed noise background."""
    rng = np.random.default_rng(seed)
    bg = (rng.random((h, w, 3)) * 90).astype(np.uint8)
    # a bright, aperiodic texture (stripes would let a correlation tracker slip by a period)
    patch = (120 + rng.random((30, 40, 3)) * 135).astype(np.uint8)
    patch[:, :, 0] = 230
    frames, truth = [], []
    for i in range(n):
        img = bg.copy()
        x, y = 40 + 3 * i, 60 + i
        img[y : y + 30, x : x + 40] = patch
        frames.append(Frame(index=i, t_ns=i * 33_000_000, color=img))
        truth.append((x, y, 40, 30))
    return frames, np.asarray(truth, dtype=float)


pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _iou_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from pipelines.metrics import iou

    return iou(a, b)


@pytest.fixture()
def store(tmp_path: Path) -> LabelStore:
    return LabelStore(tmp_path, author="ana")


def test_forward_propagation_is_one_machine_made_edit(store: LabelStore) -> None:
    frames, truth = scene()
    store.set_box(REC, 1, 0, tuple(truth[0]))
    seen: list[tuple[int, int]] = []
    res = propagate(
        store, REC, 1, frames.__getitem__, 0, N - 1, backend="csrt", progress=lambda d, t: seen.append((d, t))
    )
    assert res.reason == "done" and res.reached == N - 1 and len(res.keys) == N - 1
    assert seen[-1] == (N - 1, N - 1) and len(seen) == N - 1
    labels = store.resolve(REC, 1, N)
    boxes = np.array([lab.box_xywh for lab in labels if lab is not None])
    assert _iou_rows(boxes, truth).min() > 0.7
    assert (
        all(lab is not None and lab.machine for lab in labels[1:])
        and labels[0] is not None
        and not labels[0].machine
    )
    assert [e.op for e in store.history(REC)][0] == "propagate csrt"
    store.undo(REC)  # the whole batch is one step
    assert [k.frame for k in store.keys(REC, 1)] == [0]


def test_backward_propagation_and_stop_at_manual_key(store: LabelStore) -> None:
    frames, truth = scene()
    store.set_box(REC, 1, 30, tuple(truth[30]))
    store.set_box(REC, 1, 10, tuple(truth[10]))
    res = propagate(store, REC, 1, frames.__getitem__, 30, 0, backend="csrt")
    assert res.reason == "manual key" and res.reached == 11
    assert [k.frame for k in res.keys] == list(range(29, 10, -1))
    keys = store.keys(REC, 1)
    assert keys[0] == BoxKey(10, tuple(truth[10]))  # the operator's key is untouched
    boxes = np.array([k.box_xywh for k in res.keys])
    assert _iou_rows(boxes, truth[29:10:-1]).min() > 0.7


def test_cancel_and_lost(store: LabelStore) -> None:
    frames, truth = scene()
    store.set_box(REC, 1, 0, tuple(truth[0]))
    res = propagate(store, REC, 1, frames.__getitem__, 0, 30, backend="csrt", progress=lambda d, t: d < 5)
    assert res.reason == "cancelled" and len(res.keys) == 5


def test_nanotrack_with_real_weights(store: LabelStore, models_dir: Path) -> None:
    frames, truth = scene()
    store.set_box(REC, 1, 0, tuple(truth[0]))
    res = propagate(
        store, REC, 1, frames.__getitem__, 0, N - 1, backend="nanotrack", models_dir_path=models_dir
    )
    assert res.reason == "done"
    boxes = np.array([k.box_xywh for k in res.keys])
    assert float(_iou_rows(boxes, truth[1:]).mean()) > 0.6


def test_missing_weights_and_unknown_backend(store: LabelStore, tmp_path: Path) -> None:
    with pytest.raises(MissingDependencyError, match="nanotrack_v2_backbone.onnx"):
        PROPAGATORS.create("nanotrack", models_dir_path=tmp_path)
    store.set_box(REC, 1, 0, (1, 1, 10, 10))
    with pytest.raises(KeyError, match="valid: csrt, fast, kcf, nanotrack"):
        propagate(store, REC, 1, lambda i: Frame(i, 0), 0, 3, backend="siamrpn")


def test_fast_tracker_backend(store: LabelStore, models_dir: Path) -> None:
    frames, truth = scene()
    store.set_box(REC, 1, 0, tuple(truth[0]))
    res = propagate(store, REC, 1, frames.__getitem__, 0, N - 1, backend="fast", models_dir_path=models_dir)
    assert res.reason == "done" and len(res.keys) == N - 1
    boxes = np.array([k.box_xywh for k in res.keys])
    assert float(_iou_rows(boxes, truth[1:]).mean()) > 0.7
