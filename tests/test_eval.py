"""Evaluation tables: Tables 1-2 aggregation (min IoU over runs), Table I from pose results, plots."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from app.eval import pose as pose_eval
from app.eval import tracking as tr
from app.eval.tables import csv_text, text_table
from pipelines.common.types import JointState


def _gt(n: int) -> tr.GroundTruth:
    boxes = np.tile([100.0, 100.0, 40.0, 40.0], (n, 1))
    absent = np.zeros(n, bool)
    absent[-2:] = True  # absent frames are skipped
    return tr.GroundTruth(boxes, absent, "test")


def test_tracking_table_aggregates_runs_like_the_paper() -> None:
    gt = _gt(10)
    perfect = gt.boxes.copy()
    shifted = gt.boxes.copy()
    shifted[:, 0] += 20  # half a box: IoU 1/3
    lost = gt.boxes.copy()
    lost[3] = np.nan  # one lost frame: IoU 0
    runs = [
        tr.evaluate_run("a.mcap", "simple", "ours", perfect, gt),
        tr.evaluate_run("b.mcap", "simple", "ours", lost, gt),
        tr.evaluate_run("a.mcap", "simple", "base", shifted, gt),
        tr.evaluate_run("c.mcap", "fast", "ours", shifted, gt),
    ]
    rows = {(r["scenario"], r["method"]): r for r in tr.table_rows(runs)}
    ours = rows[("simple", "ours")]
    assert ours["runs"] == 2
    assert ours["IoU"] == pytest.approx(
        100 * (1 + 7 / 8) / 2
    )  # mean of the runs' mean IoU over 8 counted frames
    assert ours["min IoU"] == pytest.approx(100 * 7 / 8)  # the lowest of the scenario's runs' IoU
    assert ours["P"] == pytest.approx(100 * (1 + 7 / 8) / 2)
    assert ours["nCLE"] == pytest.approx(0.0)
    base = rows[("simple", "base")]
    assert base["IoU"] == pytest.approx(100 / 3) and base["min IoU"] == pytest.approx(100 / 3)
    assert base["nCLE"] == pytest.approx(0.5) and base["P"] == 0
    text = text_table(list(rows.values()), tr.TABLE_COLUMNS)
    assert "min IoU" in text.splitlines()[0] and "simple" in text
    assert (
        csv_text(list(rows.values()), tr.TABLE_COLUMNS).splitlines()[0]
        == "scenario,method,runs,IoU,min IoU,P,nCLE"
    )


def test_tracking_plots_and_prediction_files(tmp_path: Path) -> None:
    gt = _gt(6)
    rows = tr.table_rows([tr.evaluate_run("a", "simple", "ours", gt.boxes, gt)])
    paths = tr.plot_rows(rows, tmp_path)
    assert [p.name for p in paths] == [
        "tracking_iou.png",
        "tracking_p.png",
        "tracking_min_iou.png",
        "tracking_ncle.png",
    ]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    f = tmp_path / "a.txt"
    f.write_text("1,2,3,4\n0,0,0,0\nnan,nan,nan,nan\n")
    got = tr.predictions_from_file(f, 3)
    assert got[0].tolist() == [1, 2, 3, 4] and np.isnan(got[1]).all() and np.isnan(got[2]).all()
    with pytest.raises(tr.LabelError, match="has 3 boxes"):
        tr.predictions_from_file(f, 4)


def test_pose_pairs_and_table_i() -> None:
    names = ("arm_left_1", "arm_left_2")
    gts = [JointState(names, np.radians([10.0, 20.0])), JointState(names, np.radians([30.0, -170.0])), None]
    results = [
        SimpleNamespace(joints_deg={"arm_left_1": 12.0, "arm_left_2": 20.0}, filtered=False),
        SimpleNamespace(
            joints_deg={"arm_left_1": 30.0, "arm_left_2": 176.0}, filtered=False
        ),  # wraps: 14 deg
        SimpleNamespace(joints_deg={"arm_left_1": 0.0, "arm_left_2": 0.0}, filtered=False),  # no truth
    ]
    pred, gt, got_names = pose_eval.pairs_from_results(results, gts)
    assert got_names == list(names) and pred.shape == gt.shape == (2, 2)
    run_a = pose_eval.PoseRun(
        "a",
        {"object": "box2", "pose": "sides", "height": "high", "depth": "far"},
        pred,
        gt,
        np.array([0.2, 0.18]),
    )
    run_b = pose_eval.PoseRun(
        "b",
        {"object": "cushion", "pose": "down", "height": "low", "depth": "near"},
        pred[:1],
        gt[:1],
        np.array([0.1]),
    )
    rows = pose_eval.table_rows([run_a, run_b])
    overall = rows[0]
    errs = np.array([2.0, 0.0, 0.0, 14.0, 2.0, 0.0])
    assert overall["frames"] == 3
    assert overall["MAE"] == pytest.approx(errs.mean()) and overall["RMSE"] == pytest.approx(
        math.sqrt((errs**2).mean())
    )
    assert overall["RT"] == pytest.approx((0.2 + 0.18 + 0.1) / 3)
    by_obj = {r["value"]: r for r in rows if r["group"] == "object"}
    assert by_obj["cushion"]["MAE"] == pytest.approx(1.0) and by_obj["box2"]["frames"] == 2


def test_tracking_protocols_pool_like_the_toolkits() -> None:
    gt = _gt(10)
    cover = np.full(10, 8)
    cover[4] = 0  # fully covered: GOT-10k does not count it
    gt = tr.GroundTruth(gt.boxes, gt.absent, "test", cover)
    perfect = gt.boxes.copy()
    shifted = gt.boxes.copy()
    shifted[:, 0] += 20  # IoU 1/3 on every frame
    runs = [
        tr.evaluate_run("a.mcap", "simple", "ours", perfect, gt, (640, 480)),
        tr.evaluate_run("b.mcap", "simple", "ours", shifted, gt, (640, 480)),
    ]
    rows = tr.protocol_rows(runs)
    g = rows["got10k"][0]
    # 10 frames - frame 0 - 2 absent - 1 cover 0 = 6 frames a run, pooled over the two runs
    assert g["frames"] == 12 and g["AO"] == pytest.approx(100 * (1 + 1 / 3) / 2)
    assert g["SR50"] == pytest.approx(50) and g["SR75"] == pytest.approx(50)
    o = rows["otb"][0]
    # OTB: 8 present frames a run, frame 0 set to the truth; curves averaged over the runs
    assert o["frames"] == 16
    auc_shifted = (7 / 8) * 7 / 21 + (1 / 8) * 20 / 21  # IoU 1/3 passes 7 thresholds (0..0.3); frame 0 20
    assert o["AUC"] == pytest.approx(100 * (20 / 21 + auc_shifted) / 2)
    assert o["Prec20"] == pytest.approx(100)  # a 20 px shift is within 20 px
    report = tr.protocol_report(runs)
    assert set(report["counts"]) == {"paper", "got10k", "otb"}
    group = report["groups"][0]
    assert group["paper"]["iou_mean"] == pytest.approx((1 + 1 / 3) / 2)
    assert group["got10k"]["n_frames"] == 12 and len(group["got10k"]["success_curve"]) == 101
    assert [r["recording"] for r in report["runs"]] == ["a.mcap", "b.mcap"]
    assert report["runs"][1]["got10k"]["ao"] == pytest.approx(1 / 3)
