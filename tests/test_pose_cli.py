"""pose / train-pose on tiny MCAPs written with the real writer (drawn scenes, topic keypoints, joint truth)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.constants import META_SCENARIO, TOPIC_COLOR, TOPIC_GT_JOINTS, TOPIC_KEYPOINTS
from app.eval.pose_features import default_joint_names
from pipelines.common.types import JointState
from tests.test_pose_runner import PTS, draw_scene, keypoints


def write_recording(path: Path, n: int, participant: str, seed: int) -> None:
    from app.recording.writer import RecordingWriter

    rng = np.random.default_rng(seed)
    names = default_joint_names()
    with RecordingWriter(path) as w:
        w.add_metadata(META_SCENARIO, {"participant": participant, "pose": "down", "object": "box",
                                       "height": "low", "depth": "near"})  # fmt: skip
        for i in range(n):
            t = 1_000_000_000 + i * 100_000_000
            shift = rng.uniform(-15, 15, 2)
            pts = {k: (v[0] + shift[0], v[1] + shift[1]) for k, v in PTS.items()}
            img = np.roll(draw_scene(), (int(round(shift[1])), int(round(shift[0]))), axis=(0, 1))
            w.write_compressed_image(TOPIC_COLOR, t, img)
            w.write_keypoints(TOPIC_KEYPOINTS, t, keypoints(pts))
            q = np.radians(10.0 * np.arange(14) + shift[0])
            w.write_joint_state(TOPIC_GT_JOINTS, t, JointState(names, q))


@pytest.mark.slow
def test_train_pose_then_pose(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    recs = [tmp_path / "p1.mcap", tmp_path / "p2.mcap"]
    write_recording(recs[0], 4, "1", 0)
    write_recording(recs[1], 3, "2", 1)
    model = tmp_path / "m.pt"
    cache = tmp_path / "cache"
    rc = main(["train-pose", "--train", str(tmp_path), "--out", str(model), "--epochs", "2",
               "--keypoints", "topic", "--cache", str(cache)])  # fmt: skip
    assert rc == 0 and model.is_file()
    assert len(list(cache.glob("*.npz"))) == 2  # one feature cache per recording
    out = capsys.readouterr().out
    assert "7 frames from 2 recordings, 0 filtered" in out

    rc = main(
        ["pose", str(recs[0]), "--out", str(tmp_path / "out"), "--model", str(model), "--keypoints", "topic"]
    )
    assert rc == 0
    rows = list(csv.DictReader((tmp_path / "out" / "predictions.csv").read_text().splitlines()))
    assert len(rows) == 4
    assert list(rows[0])[:3] == ["frame", "log_time_ns", "arm_left_1_joint"] and len(rows[0]) == 16
    assert int(rows[1]["log_time_ns"]) == 1_100_000_000
    stages = list(csv.DictReader((tmp_path / "out" / "stages.csv").read_text().splitlines()))
    assert stages[0]["keypoints_found"] == "8" and stages[0]["mask_found"] == "1"
    x, y, w, h = (float(stages[0][k]) for k in ("mask_x", "mask_y", "mask_w", "mask_h"))
    assert 250 < x + w / 2 < 390 and 240 < y + h / 2 < 350  # the held box's centre, +-15 px shift
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert set(metrics) >= {"mae_deg", "rmse_deg", "rt_s_median", "filtered_frames"}
    assert metrics["filtered_frames"] == 0 and metrics["rmse_deg"] >= metrics["mae_deg"] > 0


def test_cli_errors_name_the_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train-pose", "--train", str(tmp_path / "nope"), "--out", str(tmp_path / "m.pt")]) == 2
    assert "nope: no such recording" in capsys.readouterr().err
    assert main(["train-pose", "--train", str(tmp_path), "--out", "m.pt", "--branches", "angles,x"]) == 2
    assert "subset of angles,mask,descriptor" in capsys.readouterr().err


def test_pose_sets_any_pipeline_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--set NAME=VALUE`` reaches the pipeline: 9 required keypoints of 8 filters every frame."""
    rec = tmp_path / "p.mcap"
    write_recording(rec, 2, "1", 0)
    base = ["pose", str(rec), "--keypoints", "topic"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    assert main([*base, "--out", str(tmp_path / "b"), "--set", "min_found=9"]) == 0
    filtered = [json.loads((tmp_path / d / "metrics.json").read_text())["filtered_frames"] for d in "ab"]
    assert filtered == [0, 2]
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "c"), "--set", "min_fond=9"]) == 2
    assert "--set min_fond: PoseConfig has no such field (did you mean min_" in capsys.readouterr().err
    assert main([*base, "--out", str(tmp_path / "c"), "--set", "chest_side=middle"]) == 2
    assert "unknown chest_side 'middle'; valid: left, right, mean" in capsys.readouterr().err


def test_pose_on_the_real_clip_as_a_video_file(
    shared_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    clip = shared_dir / "data" / "corsmal" / "handover_c1.mp4"
    if not clip.is_file():
        pytest.skip(f"{clip} not found")
    out = tmp_path / "out"
    assert main(["pose", str(clip), "--out", str(out), "--every", "25"]) == 0  # frames 0, 25, 50, 75
    with (out / "stages.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frame"]) for r in rows] == [0, 25, 50, 75]
    assert all(int(r["keypoints_found"]) >= 6 and r["mask_found"] == "1" for r in rows), rows
    with (out / "predictions.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 4
    assert not (out / "metrics.json").exists() or "mae_deg" not in json.loads(
        (out / "metrics.json").read_text()
    )
    assert main(["pose", str(tmp_path / "missing.mp4"), "--out", str(out)]) == 2
    assert "missing.mp4: no such recording" in capsys.readouterr().err


def test_pose_tracker_starts_from_the_recordings_box_and_refuses_stray_options(
    models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``pose --tracker``: the tracker starts as the dashboard starts it (frame 0's ground-truth box) and
    its box of each frame is the object box, written to stages.csv; its options need ``--tracker``."""
    from tests.server_support import gt_box
    from tests.server_support import write_recording as write_boxed

    rec = write_boxed(tmp_path / "r.mcap", frames=6, width=320, height=240, with_depth=False)
    out = tmp_path / "out"
    assert main(["pose", str(rec), "--out", str(out), "--keypoints", "topic", "--tracker",
                 "--models-dir", str(models_dir), "--every", "2"]) == 0  # fmt: skip
    with (out / "stages.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frame"]) for r in rows] == [0, 2, 4]
    boxes = [[float(r[f"object_box_{k}"]) for k in "xywh"] for r in rows]
    assert np.allclose(boxes[0], gt_box(0, 320, 240), atol=2.0), boxes
    assert not np.allclose(boxes[2], boxes[0], atol=1.0)  # it tracked the moving box, every frame
    capsys.readouterr()
    assert main(["pose", str(rec), "--out", str(out), "--init-box", "1,2,3,4"]) == 2
    assert "--init-box and --tracker-set need --tracker" in capsys.readouterr().err
    assert main(["pose", str(rec), "--out", str(out), "--tracker", "--tracker-set", "nope=1"]) == 2
    assert "--set nope: TrackerConfig has no such field" in capsys.readouterr().err
