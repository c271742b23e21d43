"""bench-pose helpers: the paper's participant split, Fig. 3 breakdowns, per-frame grid attributes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.commands.bench_pose import breakdown, split_by_participant
from app.constants import META_SCENARIO
from app.eval.pose_features import scenario_attrs
from pipelines.common.errors import HandoverStudioError


def test_split_10_train_5_test_natural_order() -> None:
    parts = np.array([f"p{i:02d}" for i in range(15) for _ in range(3)])
    train, tr, te = split_by_participant(parts, 10)
    assert tr == [f"p{i:02d}" for i in range(10)] and te == [f"p{i:02d}" for i in range(10, 15)]
    assert train.sum() == 30 and not train[-1]
    with pytest.raises(HandoverStudioError, match="need more than 10 participants"):
        split_by_participant(np.array(["a", "b"]), 10)


def test_breakdown_by_attribute() -> None:
    gt = np.zeros((4, 2))
    pred = np.array([[1.0, 1.0], [3.0, 3.0], [2.0, -2.0], [0.0, 0.0]])
    bd = breakdown(pred, gt, np.array(["box", "box", "cushion", "cushion"]))
    assert bd["box"]["mae_deg"] == pytest.approx(2.0) and bd["box"]["frames"] == 2
    assert bd["cushion"]["rmse_deg"] == pytest.approx(np.sqrt(8.0 / 4))


def test_grid_attributes_per_frame() -> None:
    variations = [{"variation": i, "pose": p, "object": "box1", "height": "low", "depth": d}
                  for i, (p, d) in enumerate([("down", "near"), ("sides", "far")])]  # fmt: skip
    meta = {
        META_SCENARIO: {
            "participant": "p03",
            "frames_per_variation": "8",
            "variations": json.dumps(variations),
        }
    }
    assert scenario_attrs(meta, 7) == {
        "participant": "p03",
        "pose": "down",
        "object": "box1",
        "height": "low",
        "depth": "near",
    }
    assert scenario_attrs(meta, 8)["pose"] == "sides" and scenario_attrs(meta, 15)["depth"] == "far"
    assert scenario_attrs({}, 0) == {k: "" for k in ("participant", "pose", "object", "height", "depth")}
    with pytest.raises(HandoverStudioError, match="variations"):
        scenario_attrs({META_SCENARIO: {"variations": "[1, 2"}}, 0)


def test_training_options_reach_train_config() -> None:
    from app.cli import build_parser
    from app.commands.train_pose import train_config
    from pipelines.occlusion_pose.train import TrainConfig

    parser = build_parser()
    args = parser.parse_args(["bench-pose", "--epochs", "7", "--dropout", "0.2", "--weight-decay", "1e-4",
                              "--input-noise", "0.1", "--batch-norm", "--descriptor-blocks", "32,6",
                              "--cv-folds", "5", "--hidden", "32"])  # fmt: skip
    tc = train_config(args)
    assert tc.hidden == 32
    assert (tc.epochs, tc.dropout, tc.weight_decay, tc.input_noise, tc.batch_norm) == (
        7,
        0.2,
        1e-4,
        0.1,
        True,
    )
    assert tc.descriptor_blocks == (32, 6) and args.cv_folds == 5
    assert (tc.lr, tc.batch_size) == (1e-3, 16)  # the paper's settings stay
    defaults = train_config(parser.parse_args(["train-pose", "--train", "x", "--out", "m.pt"]))
    assert defaults == TrainConfig()
    args = parser.parse_args(["bench-pose", "--descriptor-blocks", "32,x"])
    with pytest.raises(HandoverStudioError, match="descriptor-blocks"):
        train_config(args)


@pytest.mark.slow
def test_bench_grid_is_a_cache_the_dashboard_leaves_out(tmp_path: Path) -> None:
    """The grid bench-pose generates is tagged as its cache; a grid already there is left untagged."""
    from app.cache_dir import is_cache_dir
    from app.commands.bench_pose import ensure_grid
    from app.generate.scenes.grid import GridConfig
    from app.server.library import RecordingLibrary

    small = GridConfig(frames_per_variation=1, width=160, height=120)
    grid = tmp_path / "recordings" / "grid"
    assert ensure_grid(grid, participants=1, seed=0, config=small)
    assert is_cache_dir(grid) and [p.name for p in grid.glob("*.mcap")] == ["participant_00.mcap"]
    library = RecordingLibrary(
        tmp_path / "recordings", frame_cache_bytes=1 << 20, recording_cache_bytes=1 << 20
    )
    listed, caches = library.scan()
    assert listed == [] and caches == [("grid", 1)]
    assert not ensure_grid(grid, participants=1, seed=0, config=small)  # recordings there: not regenerated

    mine = tmp_path / "recordings" / "mine"
    mine.mkdir()
    (grid / "participant_00.mcap").rename(mine / "participant_00.mcap")
    assert not ensure_grid(mine, participants=1, seed=0, config=small) and not is_cache_dir(mine)
    assert [e.name for e in library.list()] == ["mine/participant_00.mcap"]
