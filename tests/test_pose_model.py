"""The three-branch DNN: shapes, ablations, a short training run reducing loss, checkpoints, the default model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from app.eval.pose_features import default_joint_names
from pipelines.common.errors import HandoverStudioError
from pipelines.occlusion_pose.model import (
    ModelSpec,
    Normaliser,
    PoseModel,
    PoseNet,
    parse_branches,
)
from pipelines.occlusion_pose.runner import DEFAULT_MODEL_PATH, PoseConfig
from pipelines.occlusion_pose.train import (
    FeatureSet,
    TrainConfig,
    cross_validate,
    joint_errors_deg,
    participant_folds,
    predict,
    train_model,
)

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
    """The committed default (``handover-studio bench-pose --save-default``, see docs/pose.md) loads and runs."""
    if not DEFAULT_MODEL_PATH.is_file():
        pytest.skip(f"{DEFAULT_MODEL_PATH} not produced yet")
    model = PoseModel.load(DEFAULT_MODEL_PATH)
    cfg = PoseConfig()
    assert model.spec.mask_size == cfg.mask_size and model.spec.descriptor_dim == cfg.descriptor_dim
    assert model.joint_names == JOINTS
    assert DEFAULT_MODEL_PATH.stat().st_size < 500_000
    y = model.predict(np.full((1, 4), 90.0), np.zeros((1, 32, 32)), np.zeros((1, 38)))
    assert y.shape == (1, 14) and np.all(np.isfinite(y)) and np.all(np.abs(y) < 360)


def test_regularisation_layers_are_opt_in_and_keep_old_keys() -> None:
    """Without dropout / batch norm the state-dict keys are the original ones (old checkpoints load)."""
    plain = PoseNet(ModelSpec(joint_names=JOINTS))
    assert not any(isinstance(m, (torch.nn.Dropout, torch.nn.BatchNorm2d)) for m in plain.modules())
    assert {"head.4.weight", "angles_branch.2.weight", "mask_branch.1.weight"} <= set(plain.state_dict())
    reg = PoseNet(ModelSpec(joint_names=JOINTS, dropout=0.2, batch_norm=True))
    n_dropout = sum(isinstance(m, torch.nn.Dropout) for m in reg.modules())
    assert n_dropout == 7  # angles 2, mask 1, descriptor 2, head 2
    assert sum(isinstance(m, torch.nn.BatchNorm2d) for m in reg.modules()) == 3
    reg.eval()
    x = (torch.zeros(3, 4), torch.zeros(3, 1, 32, 32), torch.zeros(3, 38))
    assert torch.equal(reg(*x), reg(*x))  # dropout off in eval
    reg.train()
    torch.manual_seed(0)
    assert not torch.equal(reg(*x), reg(*x))


def test_regularised_training_checkpoint_round_trip(tmp_path: Path) -> None:
    data = _toy_set(n=48)
    cfg = TrainConfig(epochs=3, seed=1, weight_decay=1e-3, dropout=0.1, batch_norm=True, input_noise=0.2)
    model, hist = train_model(data, "angles,mask,descriptor", cfg)
    _, hist2 = train_model(data, "angles,mask,descriptor", cfg)
    assert hist2 == hist  # noise and dropout draw from the seeded generators
    _, hist_plain = train_model(data, "angles,mask,descriptor", TrainConfig(epochs=3, seed=1))
    assert hist_plain != hist
    model.save(tmp_path / "r.pt")
    loaded = PoseModel.load(tmp_path / "r.pt")
    assert loaded.spec.dropout == 0.1 and loaded.spec.batch_norm
    a, b = predict(model, data), predict(loaded, data)
    assert np.abs(a - b).max() < 0.05 * np.abs(a).max()


def test_descriptor_blocks_share_one_std_per_block() -> None:
    rng = np.random.default_rng(0)
    desc = np.concatenate([rng.normal(0, [1.0, 0.01, 0.01], (500, 3)), rng.normal(5, 20, (500, 2))], axis=1)
    angles, target = rng.normal(size=(500, 4)), rng.normal(size=(500, 14))
    per_feature = Normaliser.fit(angles, desc, target)
    assert per_feature.descriptor_std[1] == pytest.approx(0.01, rel=0.1)
    blocks = Normaliser.fit(angles, desc, target, descriptor_blocks=(3, 2))
    rms = np.sqrt((1.0 + 2 * 0.01**2) / 3)
    np.testing.assert_allclose(blocks.descriptor_std[:3], rms, rtol=0.1)
    assert blocks.descriptor_std[0] == blocks.descriptor_std[2]
    np.testing.assert_allclose(blocks.descriptor_std[3:], 20.0, rtol=0.15)
    np.testing.assert_allclose(blocks.descriptor_mean, per_feature.descriptor_mean)
    with pytest.raises(HandoverStudioError, match="summing to the descriptor width 5"):
        Normaliser.fit(angles, desc, target, descriptor_blocks=(3, 3))


def test_participant_folds_and_cross_validation() -> None:
    parts = np.array(["p10", "p2", "p0", "p1", "p2", "p3", "p4"])
    assert participant_folds(parts, 2) == [["p0", "p1", "p2"], ["p3", "p4", "p10"]]
    assert participant_folds(parts, 6) == [["p0"], ["p1"], ["p2"], ["p3"], ["p4"], ["p10"]]
    with pytest.raises(HandoverStudioError, match="folds"):
        participant_folds(parts, 7)
    data = _toy_set(n=96)  # participants p0, p1, p2
    data.filtered[:6] = True
    seen: set[int] = set()
    r = cross_validate(data, "angles,mask,descriptor", TrainConfig(epochs=15), 3,
                       progress=lambda f, e, loss: seen.add(f))  # fmt: skip
    assert r["folds"] == [["p0"], ["p1"], ["p2"]] and seen == {0, 1, 2}
    assert len(r["fold_mae_deg"]) == 3 and len(r["final_mse"]) == 3
    base = joint_errors_deg(np.broadcast_to(data.target.mean(axis=0), data.target.shape), data.target)
    assert r["mae_deg"] < base["mae_deg"]
    # the pooled error is over the held-out usable frames: a fold's model never saw its own frames
    model, _ = train_model(data.subset(data.attrs["participant"] != "p0"), "angles,mask,descriptor",
                           TrainConfig(epochs=15))  # fmt: skip
    held = data.subset((data.attrs["participant"] == "p0") & data.usable())
    assert r["fold_mae_deg"][0] == pytest.approx(
        joint_errors_deg(predict(model, held), held.target)["mae_deg"]
    )
