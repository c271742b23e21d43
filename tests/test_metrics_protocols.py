"""The ``got10k`` and ``otb`` metric blocks equal the official toolkits' reports on the same boxes: got10k
0.1.3's ``ExperimentGOT10k.report`` on a GOT-10k root of our exports, and its ``ExperimentOTB.report``
(the OTB toolkit's definition) on OTB-100's real Coke sequence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.labels.boxes import BoxKey
from app.labels.formats import RecordingInfo, TrackLabels, export_labels
from pipelines.metrics import (
    GOT10K_THRESHOLDS,
    got10k_ious,
    got10k_pooled,
    otb_curves,
    otb_pooled,
    protocol_blocks,
)

N = 90
W, H = 640, 480
INFO = RecordingInfo("clip.mcap", N, W, H, np.arange(N, dtype=np.int64) * 33_333_333)


def _tracks() -> dict[str, TrackLabels]:
    return {
        "seq_a": TrackLabels(
            1,
            "cup",
            [
                BoxKey(0, (100, 120, 60, 80)),
                BoxKey(20, (180.5, 140.25, 64, 70), cover=5),
                BoxKey(30, None, absent=True, cover=0),
                BoxKey(38, (400, 200, 50, 50), cover=0),  # present but fully covered: not counted
                BoxKey(45, (420, 210, 52, 49), cover=8),
                BoxKey(70, (600, 300, 70, 60), cover=6),  # crosses the right edge: the toolkit clips
                BoxKey(89, (590, 320, 60, 60)),
            ],
        ),
        "seq_b": TrackLabels(
            2,
            "hand",
            [
                BoxKey(0, (10, 400, 90, 70)),
                BoxKey(60, (-20, 380, 80, 90), cover=4),
                BoxKey(89, (300, 300, 40, 40)),
            ],
        ),
    }


def _truth(t: TrackLabels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    labels = t.frames(N)
    boxes = np.array([lab.box_xywh if lab and lab.box_xywh else (np.nan,) * 4 for lab in labels], float)
    absent = np.array([lab is None or lab.absent for lab in labels])
    cover = np.array([0 if lab is None or lab.absent else lab.cover for lab in labels])
    return boxes, absent, cover


def _prediction(gt: np.ndarray, seed: int) -> np.ndarray:
    """The truth moved and scaled by noise (3 decimals, as a result file holds them), a few frames lost
    (NaN), some wildly off."""
    rng = np.random.default_rng(seed)
    g = np.nan_to_num(gt, nan=50.0)
    p = g + rng.normal(0, 1, g.shape) * np.array([8, 8, 6, 6])
    p[rng.random(len(p)) < 0.1] += 150
    p[:, 2:] = np.abs(p[:, 2:]) + 1
    p = np.round(p, 3)
    p[rng.random(len(p)) < 0.05] = np.nan
    return p


def test_got10k_block_equals_experiment_got10k_report(tmp_path: Path) -> None:
    import cv2
    from got10k.experiments import ExperimentGOT10k

    jpeg = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))[1].tobytes()
    root = tmp_path / "root"
    ours = []
    for s, (name, t) in enumerate(_tracks().items()):
        export_labels("got10k", [t], INFO, root / "val" / name, images=lambda f: jpeg)
        gt, absent, cover = _truth(t)
        pred = _prediction(gt, s)
        rec = tmp_path / "results" / "GOT-10k" / "ours" / name / f"{name}_001.txt"
        rec.parent.mkdir(parents=True)
        np.savetxt(rec, np.nan_to_num(pred, nan=0.0), fmt="%.3f", delimiter=",")  # lost: 0,0,0,0
        np.savetxt(rec.parent / f"{name}_time.txt", np.full(N, 0.02), fmt="%.8f")
        ious = got10k_ious(pred, gt, absent, cover, (W, H))
        ours.append(ious)
        seq = got10k_pooled([ious])
        assert seq["n_frames"] == int(((cover > 0) & ~absent)[1:].sum())
    exp = ExperimentGOT10k(
        str(root), subset="val", result_dir=str(tmp_path / "results"), report_dir=str(tmp_path / "rep")
    )
    official = exp.report(["ours"])["ours"]
    block = got10k_pooled(ours)
    assert 0.2 < block["ao"] < 0.95  # a mixed result, not a trivial one
    assert block["ao"] == pytest.approx(official["overall"]["ao"], abs=1e-12)
    assert block["sr50"] == pytest.approx(official["overall"]["sr"], abs=1e-12)
    np.testing.assert_allclose(block["success_curve"], official["overall"]["succ_curve"], atol=1e-12)
    assert block["sr75"] == official["overall"]["succ_curve"][75] and GOT10K_THRESHOLDS[75] == 0.75
    for name, ious in zip(_tracks(), ours, strict=True):
        assert got10k_pooled([ious])["ao"] == pytest.approx(official["seq_wise"][name]["ao"], abs=1e-12)


class _OneSequence:
    """What ExperimentOTB.report iterates: ``seq_names`` and ``(img_files, anno)`` per sequence."""

    def __init__(self, name: str, anno: np.ndarray) -> None:
        self.seq_names = [name]
        self.anno = anno

    def __len__(self) -> int:
        return 1

    def __iter__(self):  # type: ignore[no-untyped-def]
        yield [], self.anno.copy()


def test_otb_block_equals_experiment_otb_report(shared_dir: Path, tmp_path: Path) -> None:
    from got10k.experiments import ExperimentOTB

    gt = np.loadtxt(shared_dir / "data" / "otb_coke" / "groundtruth_rect.txt", delimiter=",")
    pred = _prediction(gt, 7)
    (tmp_path / "res" / "ours").mkdir(parents=True)
    np.savetxt(
        tmp_path / "res" / "ours" / "Coke.txt", np.nan_to_num(pred, nan=0.0), fmt="%.3f", delimiter=","
    )
    # ExperimentOTB's constructor downloads OTB-100; its report runs unchanged on the one sequence we have
    exp = ExperimentOTB.__new__(ExperimentOTB)
    exp.dataset, exp.result_dir, exp.report_dir = (
        _OneSequence("Coke", gt),
        str(tmp_path / "res"),
        str(tmp_path / "rep"),
    )
    exp.nbins_iou, exp.nbins_ce = 21, 51
    official = exp.report(["ours"])["ours"]["overall"]
    block = otb_pooled([otb_curves(pred, gt)])
    assert 0.2 < block["success_auc"] < 0.95
    assert block["success_auc"] == pytest.approx(official["success_score"], abs=1e-12)
    assert block["precision_20px"] == pytest.approx(official["precision_score"], abs=1e-12)
    assert block["success_rate_50"] == pytest.approx(official["success_rate"], abs=1e-12)
    np.testing.assert_allclose(block["success_curve"], official["success_curve"], atol=1e-12)
    np.testing.assert_allclose(block["precision_curve"], official["precision_curve"], atol=1e-12)


def test_blocks_say_what_they_count() -> None:
    t = _tracks()["seq_a"]
    gt, absent, cover = _truth(t)
    blocks = protocol_blocks(gt.copy(), gt, absent, cover, (W, H))
    assert set(blocks) == {"paper", "got10k", "otb"}
    assert all("frame 0" in b["counts"] for b in blocks.values())
    present = int((~absent).sum())
    assert blocks["paper"]["n_frames"] == present and blocks["paper"]["iou_mean"] == pytest.approx(1.0)
    # got10k: not frame 0, not the 8 absent frames nor the 7 present frames of cover 0
    assert blocks["got10k"]["n_frames"] == present - 1 - 7
    assert len(blocks["got10k"]["success_curve"]) == 101 and len(blocks["otb"]["success_curve"]) == 21
    # the truth against itself, clipped or not: AO 1 (to the toolkit's eps), SR75 1, OTB AUC 20/21
    assert blocks["got10k"]["ao"] == pytest.approx(1.0, abs=1e-12) and blocks["got10k"]["sr75"] == 1.0
    assert blocks["otb"]["success_auc"] == pytest.approx(20 / 21) and blocks["otb"]["precision_20px"] == 1.0
