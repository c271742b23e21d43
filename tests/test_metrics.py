"""Metrics against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipelines.common.boxes import clip_to_image
from pipelines.metrics import (
    center_error,
    iou,
    joint_errors_deg,
    scenario_min_iou,
    tracking_metrics,
)


def test_iou_hand_cases() -> None:
    a = np.array([0.0, 0.0, 10.0, 10.0])
    assert iou(a, a) == pytest.approx(1.0)
    assert iou(a, np.array([5.0, 0.0, 10.0, 10.0])) == pytest.approx(50 / 150)
    assert iou(a, np.array([0.0, 0.0, 5.0, 5.0])) == pytest.approx(25 / 100)
    assert iou(a, np.array([20.0, 20.0, 5.0, 5.0])) == 0.0
    assert iou(a, np.array([10.0, 0.0, 10.0, 10.0])) == 0.0  # touching edges
    assert iou(a, np.array([np.nan] * 4)) == 0.0
    # vectorised, broadcast against one box
    out = iou(np.array([[0, 0, 10, 10], [5, 5, 10, 10]], float), a)
    np.testing.assert_allclose(out, [1.0, 25 / 175])


def test_clip_to_image_hand_cases() -> None:
    W, H = 100, 80
    # inside: kept
    np.testing.assert_allclose(clip_to_image(np.array([10.0, 10, 20, 30]), W, H), [10, 10, 20, 30])
    # off top-left
    np.testing.assert_allclose(clip_to_image(np.array([-5.0, -10, 20, 30]), W, H), [0, 0, 15, 20])
    # off bottom-right
    np.testing.assert_allclose(clip_to_image(np.array([90.0, 70, 20, 30]), W, H), [90, 70, 10, 10])
    over_all = clip_to_image(np.array([-10.0, -10, 120, 100]), W, H)
    np.testing.assert_allclose(over_all, [0, 0, 100, 80])
    # wholly outside
    np.testing.assert_allclose(clip_to_image(np.array([120.0, 10, 20, 30]), W, H), [100, 10, 0, 30])
    rows = clip_to_image(np.array([[np.nan] * 4, [-5.0, 0, 10, 10]]), W, H)
    assert np.isnan(rows[0]).all()
    np.testing.assert_allclose(rows[1], [0, 0, 5, 10])
    # against a truth inside the image the part inside never scores lower: the same overlap, less union
    truth = np.array([0.0, 0, 30, 20])
    whole = np.array([-20.0, -15, 45, 40])
    assert iou(clip_to_image(whole, W, H), truth) == pytest.approx(500 / (25 * 25 + 600 - 500))
    assert float(iou(clip_to_image(whole, W, H), truth)) > float(iou(whole, truth))


def test_center_error() -> None:
    assert center_error(np.array([0, 0, 10, 10]), np.array([3, 4, 10, 10])) == pytest.approx(5.0)
    assert math.isinf(float(center_error(np.array([np.nan] * 4), np.array([0, 0, 1, 1]))))


def test_tracking_metrics_hand_computed() -> None:
    gt = np.array([[0, 0, 10, 10]] * 5, float)
    pred = [
        [0, 0, 10, 10],  # IoU 1, ce 0
        [5, 0, 10, 10],  # IoU 1/3, ce 5, nce 0.5
        None,  # lost: IoU 0
        [0, 30, 10, 10],  # IoU 0, ce 30, nce 3
        [50, 50, 10, 10],  # absent frame: skipped
    ]
    m = tracking_metrics(pred, gt, absent=np.array([0, 0, 0, 0, 1]))
    assert m["n_frames"] == 4 and m["n_lost"] == 1
    assert m["iou_mean"] == pytest.approx((1 + 1 / 3) / 4)
    assert m["ao"] == m["iou_mean"]
    assert m["iou_min"] == 0.0
    assert m["precision"] == pytest.approx(1 / 4) and m["sr50"] == m["precision"]
    assert m["prec20px"] == pytest.approx(2 / 4)
    assert m["ncle"] == pytest.approx(math.sqrt((0 + 0.25 + 9) / 3))
    # success curve: thresholds 0, .05, ..., 1; IoU 1 beats all but 1.0 (20/21), IoU 1/3 beats 0..0.3 (7/21)
    assert m["auc"] == pytest.approx((20 + 7) / 21 / 4)


def test_scenario_min_iou_is_the_worst_runs_mean() -> None:
    # the paper: "the minimum value of the IoU among all the experiments in the specific scenario"
    assert scenario_min_iou([0.7, 0.4, float("nan"), 0.9]) == pytest.approx(0.4)
    assert math.isnan(scenario_min_iou([]))


def test_tracking_metrics_skips_invalid_gt_and_checks_lengths() -> None:
    gt = np.array([[0, 0, 10, 10], [0, 0, 0, 0], [np.nan] * 4], float)
    m = tracking_metrics(gt, gt)
    assert m["n_frames"] == 1 and m["iou_mean"] == 1.0
    with pytest.raises(ValueError):
        tracking_metrics(gt[:2], gt)
    assert math.isnan(tracking_metrics(gt[1:], gt[1:])["iou_mean"])


def test_joint_errors_deg() -> None:
    pred = np.array([[10.0, 179.0], [0.0, 0.0]])
    gt = np.array([[0.0, -179.0], [0.0, 4.0]])
    e = joint_errors_deg(pred, gt)
    assert e["mae_deg"] == pytest.approx((10 + 2 + 0 + 4) / 4)
    assert e["rmse_deg"] == pytest.approx(math.sqrt((100 + 4 + 0 + 16) / 4))


def test_paired_difference_on_hand_computed_runs() -> None:
    from pipelines.metrics import paired_difference

    # b beats a by 2, 4, 6, 2 and 6 points: mean 4, every run won; the bootstrap means lie in [2, 6]
    d = paired_difference([50.0, 60.0, 70.0, 55.0, 65.0], [52.0, 64.0, 76.0, 57.0, 71.0])
    assert d.mean == pytest.approx(4.0) and d.wins == 5 and d.n == 5
    assert 2.0 <= d.lo <= d.mean <= d.hi <= 6.0 and d.resolved
    # the first three alone are as consistent, but too few runs to call it resolved
    few = paired_difference([50.0, 60.0, 70.0], [52.0, 64.0, 76.0])
    assert few.lo > 0 and not few.resolved
    # the same spread around zero is not resolved; NaN pairs are dropped
    d = paired_difference([50.0, 60.0, 70.0, 1.0], [48.0, 61.0, 71.0, float("nan")])
    assert d.n == 3 and d.wins == 2 and d.mean == pytest.approx(0.0)
    assert d.lo < 0 < d.hi and not d.resolved
    assert paired_difference([1.0, 2.0, 3.0], [1.0, 2.5, 3.0]).ties == 2
    # deterministic for a seed; one pair is its own interval
    assert paired_difference([1.0, 2.0], [2.0, 2.5]) == paired_difference([1.0, 2.0], [2.0, 2.5])
    one = paired_difference([1.0], [3.0])
    assert (one.mean, one.lo, one.hi, one.n, one.resolved) == (2.0, 2.0, 2.0, 1, False)
