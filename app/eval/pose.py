"""Pose predictions against recorded joints: the occlusion paper's Table I (MAE, RMSE in degrees, RT in
seconds a frame), with the Fig. 3 breakdowns by object, pose, height and depth.

Predictions are ``PoseResult.joints_deg`` (name -> degrees); the truth is the recording's gt_joints
stream (``JointState`` in radians, in ``Frame.extras["gt_joints"]``). Frames the pipeline filters
(too few keypoints) are left out, as in the paper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.constants import META_SCENARIO, ROLE_GT_JOINTS
from app.labels.boxes import LabelError
from pipelines.metrics import joint_errors_deg

GROUPS = ("object", "pose", "height", "depth")
TABLE_COLUMNS = ("group", "value", "frames", "MAE", "RMSE", "RT")


@dataclass(frozen=True)
class PoseRun:
    recording: str
    attributes: dict[str, str]
    pred_deg: np.ndarray  # (N, J)
    gt_deg: np.ndarray  # (N, J)
    rt_s: np.ndarray  # (N,) seconds a frame


def pairs_from_results(
    results: Sequence[Any], frames_gt: Sequence[Any]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Stack predicted and true joint angles (degrees) of the frames that have both, in truth's order."""
    preds, gts = [], []
    names: list[str] = []
    for res, gt in zip(results, frames_gt, strict=True):
        if res is None or res.joints_deg is None or res.filtered or gt is None:
            continue
        truth = gt.as_dict()
        if not names:
            names = [n for n in gt.names if n in res.joints_deg]
            if not names:
                raise LabelError("pose predictions and recorded joints share no joint names")
        preds.append([res.joints_deg.get(n, math.nan) for n in names])
        gts.append([math.degrees(truth[n]) for n in names])
    return (
        np.asarray(preds, float).reshape(-1, len(names)),
        np.asarray(gts, float).reshape(-1, len(names)),
        names,
    )


def run_pose(rec: Any, pipeline: Any, *, stride: int = 1) -> PoseRun:
    if ROLE_GT_JOINTS not in rec.roles:
        raise LabelError(f"{rec.path}: no recorded robot joints (gt_joints) to compare the pose with")
    results, truths, rts = [], [], []
    for i in range(0, len(rec), stride):
        frame = rec.frame(i)
        gt = frame.extras.get("gt_joints")
        res = pipeline.step(frame)
        results.append(res)
        truths.append(gt)
        rts.append(sum(res.latency_ms.values()) / 1000.0 if res.latency_ms else math.nan)
    pred, gt, _names = pairs_from_results(results, truths)
    keep = [
        not (r.joints_deg is None or r.filtered or t is None) for r, t in zip(results, truths, strict=True)
    ]
    attrs = {g: str(rec.metadata.get(META_SCENARIO, {}).get(g, "")) for g in GROUPS}
    return PoseRun(str(rec.path), attrs, pred, gt, np.asarray(rts)[np.asarray(keep, bool)])


def table_rows(runs: Sequence[PoseRun], method: str = "multimodal") -> list[dict[str, Any]]:
    """Table I (group "all") and the Fig. 3 breakdowns: MAE, RMSE in degrees, RT in seconds."""

    def row(group: str, value: str, rs: Sequence[PoseRun]) -> dict[str, Any]:
        pred = np.concatenate([r.pred_deg for r in rs]) if rs else np.zeros((0, 0))
        gt = np.concatenate([r.gt_deg for r in rs]) if rs else np.zeros((0, 0))
        rt = np.concatenate([r.rt_s for r in rs]) if rs else np.zeros(0)
        err = joint_errors_deg(pred, gt) if pred.size else {"mae_deg": math.nan, "rmse_deg": math.nan}
        return {
            "method": method,
            "group": group,
            "value": value,
            "frames": int(len(pred)),
            "MAE": err["mae_deg"],
            "RMSE": err["rmse_deg"],
            "RT": float(np.nanmean(rt)) if rt.size else math.nan,
        }

    rows = [row("all", "all", runs)]
    for g in GROUPS:
        for v in sorted({r.attributes.get(g, "") for r in runs}):
            rows.append(row(g, v or "(unset)", [r for r in runs if r.attributes.get(g, "") == v]))
    return rows
