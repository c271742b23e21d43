"""The three-branch DNN: shapes, ablations, a short training run reducing loss, checkpoints, the default model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from pipelines.common.errors import HandoverStudioError
from pipelines.occlusion_pose.model import ModelSpec, PoseModel, PoseNet, default_joint_names, parse_branches
from pipelines.occlusion_pose.runner import DEFAULT_MODEL_PATH, PoseConfig
from pipelines.occlusion_pose.train import FeatureSet, TrainConfig, joint_errors_deg, predict, train_model

JOINTS = default_joint_names()


def _toy_set(n: int = 96, seed: int = 0, s: int = 32, d: int = 38) -> FeatureSet:
    """Targets that depend on all three inputs: angles linearly, mask area, descriptor[0]."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(0, 180, (n, 4)).astype(np.float32)
    masks = np.zeros((n, s, s), np.uint8)
    sizes = rng.integers(4, s // 2, n)
    for i, r in enumerate(sizes):
        masks[i, s // 2 - r : s // 2 + r, s // 2 - r : s // 2 + r] = 255
    desc = rng.normal(size=(n, d)).astype(np.float32)
    w = rng.normal(size=(4, 14))
    target = (angles @ w) / 50 + sizes[:, None] * 2.0 + desc[:, :1] * 5.0
    return FeatureSet(
        angles, masks, desc, target.astype(np.float32), np.zeros(n, bool), np.ones(n, bool),
        np.arange(n), np.arange(n) * 10, np.full(n, "toy"),
        {"participant": np.array([f"p{i % 3}" for i in range(n)])}, JOINTS,
    )  # fmt: skip


def test_joint_names_are_the_profile_s() -> None:
    assert len(JOINTS) == 14
    assert JOINTS[0] == "arm_left_1_joint" and JOINTS[-1] == "arm_right_7_joint"


@pytest.mark.parametrize(
    "branches", ["angles", "mask", "descriptor", "angles,mask", "angles,mask,descriptor"]
)
def test_shapes_per_ablation(branches: str) -> None:
    spec = ModelSpec(branches=parse_branches(branches), joint_names=JOINTS)
    net = PoseNet(spec)
    b = 5
    y = net(torch.zeros(b, 4), torch.zeros(b, 1, 32, 32), torch.zeros(b, 38))
    assert y.shape == (b, 14)
    has_cnn = any(isinstance(m, torch.nn.Conv2d) for m in net.modules())
    assert has_cnn == ("mask" in branches)


def test_parse_branches() -> None:
    assert parse_branches("descriptor,angles") == ("angles", "descriptor")
    with pytest.raises(HandoverStudioError, match="subset of angles,mask,descriptor"):
        parse_branches("angles,depth")
    with pytest.raises(HandoverStudioError):
        parse_branches("")


def test_mask_cnn_is_small() -> None:
    net = PoseNet(ModelSpec(joint_names=JOINTS))
    n_params = sum(p.numel() for p in net.parameters())
    assert n_params < 50_000


def test_short_training_reduces_loss_and_is_deterministic() -> None:
    data = _toy_set()
    cfg = TrainConfig(epochs=10, seed=3)
    model, hist = train_model(data, "angles,mask,descriptor", cfg)
    assert len(hist) == 10
    assert hist[-1] < 0.6 * hist[0]
    _, hist2 = train_model(data, "angles,mask,descriptor", cfg)
    assert hist2 == hist
    pred = predict(model, data)
    assert pred.shape == (len(data), 14)
    base = joint_errors_deg(np.broadcast_to(data.target.mean(axis=0), data.target.shape), data.target)
    assert joint_errors_deg(pred, data.target)["mae_deg"] < base["mae_deg"]


def test_filtered_frames_are_not_trained_on() -> None:
    data = _toy_set(n=20)
    data.filtered[:] = True
    with pytest.raises(HandoverStudioError, match="usable training frames"):
        train_model(data, "angles", TrainConfig(epochs=1))


def test_errors_eq14() -> None:
    e = joint_errors_deg(np.array([[1.0, -1.0], [3.0, 0.0]]), np.zeros((2, 2)))
    assert e["mae_deg"] == pytest.approx(5.0 / 4)
    assert e["rmse_deg"] == pytest.approx(np.sqrt(11.0 / 4))


def test_checkpoint_round_trip_and_feature_set_io(tmp_path: Path) -> None:
    data = _toy_set(n=32)
    model, _ = train_model(data, "angles,descriptor", TrainConfig(epochs=2))
    path = tmp_path / "m.pt"
    model.save(path, extra={"note": "test"})
    loaded = PoseModel.load(path)
    assert loaded.spec.branches == ("angles", "descriptor")
    a = predict(model, data)
    b = predict(loaded, data)
    assert np.abs(a - b).max() < 0.05 * np.abs(a).max()  # weights stored as float16
    fs_path = tmp_path / "f.npz"
    data.save(fs_path)
    back = FeatureSet.load(fs_path)
    np.testing.assert_array_equal(back.masks, data.masks)
    assert back.joint_names == JOINTS and list(back.attrs) == ["participant"]
    both = FeatureSet.concat([data, back])
    assert len(both) == 64


def test_bad_checkpoint_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.pt"
    p.write_bytes(b"not a checkpoint")
    with pytest.raises(HandoverStudioError, match="bad.pt"):
        PoseModel.load(p)
    with pytest.raises(HandoverStudioError, match="not found"):
        PoseModel.load(tmp_path / "missing.pt")


def test_default_model_loads_into_current_architecture() -> None:
    """The committed default (``handover-studio bench-pose --save-default``, see README) loads and runs."""
    if not DEFAULT_MODEL_PATH.is_file():
        pytest.skip(f"{DEFAULT_MODEL_PATH} not produced yet")
    model = PoseModel.load(DEFAULT_MODEL_PATH)
    cfg = PoseConfig()
    assert model.spec.mask_size == cfg.mask_size and model.spec.descriptor_dim == cfg.descriptor_dim
    assert model.joint_names == JOINTS
    assert DEFAULT_MODEL_PATH.stat().st_size < 500_000
    y = model.predict(np.full((1, 4), 90.0), np.zeros((1, 32, 32)), np.zeros((1, 38)))
    assert y.shape == (1, 14) and np.all(np.isfinite(y)) and np.all(np.abs(y) < 360)
