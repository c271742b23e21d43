"""Training of the three-branch model (section III-D): 100 epochs, Adam, lr 0.001, batch 16, MSE.

Training works on a :class:`FeatureSet`: the model inputs extracted once per frame by the pipeline
(angles, mask crop, descriptor), the 14 ground-truth joint angles, and the scenario attributes used for
the paper's breakdowns. Filtered frames (keypoint detection failed for a large part of the body) are
dropped before training and evaluation and counted. Deterministic for a given seed (one CPU thread).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pipelines.common.errors import HandoverStudioError
from pipelines.occlusion_pose.model import ModelSpec, Normaliser, PoseModel, PoseNet, parse_branches

ATTRIBUTES: tuple[str, ...] = ("participant", "pose", "object", "height", "depth")


@dataclass
class FeatureSet:
    """Per-frame model inputs and targets. ``masks`` are stored as uint8 0..255 to keep caches small."""

    angles: np.ndarray  # (N, 4) float32 degrees
    masks: np.ndarray  # (N, S, S) uint8
    descriptor: np.ndarray  # (N, D) float32
    target: np.ndarray  # (N, 14) float32 degrees (NaN rows: no ground truth)
    filtered: np.ndarray  # (N,) bool: keypoints failed, not used
    mask_found: np.ndarray  # (N,) bool
    index: np.ndarray  # (N,) int64 frame index in its recording
    t_ns: np.ndarray  # (N,) int64
    recording: np.ndarray  # (N,) str
    attrs: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N,) str
    joint_names: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.angles.shape[0])

    @classmethod
    def empty(cls, mask_size: int, descriptor_dim: int, joint_names: tuple[str, ...]) -> FeatureSet:
        return cls(
            np.zeros((0, 4), np.float32), np.zeros((0, mask_size, mask_size), np.uint8),
            np.zeros((0, descriptor_dim), np.float32), np.zeros((0, len(joint_names)), np.float32),
            np.zeros(0, bool), np.zeros(0, bool), np.zeros(0, np.int64), np.zeros(0, np.int64),
            np.zeros(0, "<U1"), {}, joint_names,
        )  # fmt: skip

    def subset(self, keep: np.ndarray) -> FeatureSet:
        k = np.asarray(keep)
        return FeatureSet(
            self.angles[k], self.masks[k], self.descriptor[k], self.target[k], self.filtered[k],
            self.mask_found[k], self.index[k], self.t_ns[k], self.recording[k],
            {n: v[k] for n, v in self.attrs.items()}, self.joint_names,
        )  # fmt: skip

    @staticmethod
    def concat(sets: list[FeatureSet]) -> FeatureSet:
        if not sets:
            raise HandoverStudioError("no feature sets to concatenate")
        names = sets[0].joint_names
        for s in sets:
            if s.joint_names != names:
                raise HandoverStudioError(f"recordings disagree on joint names: {s.joint_names} vs {names}")
        keys = sorted(set().union(*(s.attrs for s in sets)))
        attrs = {
            k: np.concatenate([s.attrs.get(k, np.full(len(s), "")) for s in sets]).astype(str) for k in keys
        }
        return FeatureSet(
            np.concatenate([s.angles for s in sets]), np.concatenate([s.masks for s in sets]),
            np.concatenate([s.descriptor for s in sets]), np.concatenate([s.target for s in sets]),
            np.concatenate([s.filtered for s in sets]), np.concatenate([s.mask_found for s in sets]),
            np.concatenate([s.index for s in sets]), np.concatenate([s.t_ns for s in sets]),
            np.concatenate([s.recording for s in sets]).astype(str), attrs, names,
        )  # fmt: skip

    def save(self, path: str | Path) -> None:
        arrays = {
            "angles": self.angles, "masks": self.masks, "descriptor": self.descriptor, "target": self.target,
            "filtered": self.filtered, "mask_found": self.mask_found, "index": self.index, "t_ns": self.t_ns,
            "recording": self.recording.astype(str), "joint_names": np.array(self.joint_names, dtype=str),
        }  # fmt: skip
        arrays.update({f"attr_{k}": v.astype(str) for k, v in self.attrs.items()})
        tmp = Path(str(path) + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> FeatureSet:
        with np.load(path, allow_pickle=False) as z:
            attrs = {k[5:]: z[k] for k in z.files if k.startswith("attr_")}
            return cls(
                z["angles"], z["masks"], z["descriptor"], z["target"], z["filtered"], z["mask_found"],
                z["index"], z["t_ns"], z["recording"], attrs, tuple(str(n) for n in z["joint_names"]),
            )  # fmt: skip

    def usable(self) -> np.ndarray:
        """Frames that are not filtered and have complete ground truth."""
        return ~self.filtered & np.all(np.isfinite(self.target), axis=1)


def _tensors(
    fs: FeatureSet, norm: Normaliser
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    a = torch.from_numpy(((fs.angles - norm.angles_mean) / norm.angles_std).astype(np.float32))
    m = torch.from_numpy((fs.masks.astype(np.float32) / 255.0)[:, None])
    d = torch.from_numpy(((fs.descriptor - norm.descriptor_mean) / norm.descriptor_std).astype(np.float32))
    y = torch.from_numpy(((fs.target - norm.target_mean) / norm.target_std).astype(np.float32))
    return a, m, d, y


@dataclass(frozen=True)
class TrainConfig:
    """The paper's training settings (III-D), the seed, and regularisation the paper leaves open.

    The regularisation options apply to whichever branches are enabled, so every ablation gets the same
    treatment: ``weight_decay`` (Adam's L2 term), ``dropout`` (after every hidden ReLU), ``batch_norm``
    (in the mask CNN), ``input_noise`` (Gaussian noise of this std added to the standardised angles and
    descriptor while training) and ``descriptor_blocks`` (standardise the descriptor with one std per
    block of these sizes instead of one per feature, which blows the near-constant high-frequency
    Fourier terms up to unit variance; ``()`` = per feature).

    Defaults: dropout 0.1 and blocks ``(32, 6)`` (the Fourier part of ``PoseConfig``'s default 8
    coefficients, and the 6-keypoint pose vector), then width 128 (``hidden``; was 64), each chosen by
    5-fold participant-grouped cross-validation over the 10 training participants of the grid
    (docs/experiments/pose.md).
    """

    epochs: int = 100
    lr: float = 1e-3
    batch_size: int = 16
    seed: int = 0
    hidden: int = 128
    mask_channels: tuple[int, ...] = (8, 16, 32)
    weight_decay: float = 0.0
    dropout: float = 0.1
    batch_norm: bool = False
    input_noise: float = 0.0
    descriptor_blocks: tuple[int, ...] = (32, 6)


def train_model(
    data: FeatureSet,
    branches: str | tuple[str, ...] = ("angles", "mask", "descriptor"),
    config: TrainConfig = TrainConfig(),
    *,
    progress: Callable[[int, float], None] | None = None,
) -> tuple[PoseModel, list[float]]:
    """Train a :class:`PoseModel` on the usable frames of ``data``; returns it and the per-epoch MSE.

    ``progress(epoch, mean_loss)`` is called after each epoch (the CLI draws a bar with it). MSE is on
    standardised targets, as the optimiser sees it.
    """
    br = parse_branches(branches)
    usable = data.usable()
    train = data.subset(usable)
    if len(train) < 2:
        raise HandoverStudioError(f"need at least 2 usable training frames, got {len(train)} of {len(data)}")
    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # determinism and a fair share of a 2-core machine
    try:
        spec = ModelSpec(
            branches=br, n_angles=train.angles.shape[1], mask_size=train.masks.shape[1],
            descriptor_dim=train.descriptor.shape[1], n_joints=train.target.shape[1], hidden=config.hidden,
            mask_channels=tuple(config.mask_channels), joint_names=train.joint_names,
            dropout=config.dropout, batch_norm=config.batch_norm,
        )  # fmt: skip
        net = PoseNet(spec)
        norm = Normaliser.fit(
            train.angles, train.descriptor, train.target, descriptor_blocks=config.descriptor_blocks
        )
        a, m, d, y = _tensors(train, norm)
        use_a, use_m, use_d = ("angles" in br), ("mask" in br), ("descriptor" in br)
        noise = float(config.input_noise)
        opt = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        loss_fn = nn.MSELoss()
        n = len(train)
        history: list[float] = []
        net.train()
        for epoch in range(config.epochs):
            perm = torch.randperm(n, generator=gen)
            total = 0.0
            for s in range(0, n, config.batch_size):
                idx = perm[s : s + config.batch_size]
                ai = a[idx] if use_a else None
                di = d[idx] if use_d else None
                if noise > 0:
                    ai = None if ai is None else ai + noise * torch.randn(ai.shape, generator=gen)
                    di = None if di is None else di + noise * torch.randn(di.shape, generator=gen)
                pred = net(ai, m[idx] if use_m else None, di)
                loss = loss_fn(pred, y[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            history.append(total / n)
            if progress is not None:
                progress(epoch, history[-1])
    finally:
        torch.set_num_threads(threads)
    return PoseModel(net, norm), history


def predict(model: PoseModel, data: FeatureSet, batch: int = 512) -> np.ndarray:
    """``(N, 14)`` predicted degrees for every frame of ``data`` (filtered ones too)."""
    out = np.zeros((len(data), len(model.joint_names)), np.float32)
    for s in range(0, len(data), batch):
        sl = slice(s, s + batch)
        out[sl] = model.predict(
            data.angles[sl], data.masks[sl].astype(np.float32) / 255.0, data.descriptor[sl]
        )
    return out


def joint_errors_deg(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """MAE and RMSE (eq. 14) over all joints and frames, degrees."""
    e = np.asarray(pred, float) - np.asarray(gt, float)
    if e.size == 0:
        return {"mae_deg": float("nan"), "rmse_deg": float("nan")}
    return {"mae_deg": float(np.mean(np.abs(e))), "rmse_deg": float(np.sqrt(np.mean(e**2)))}


def participant_folds(participants: np.ndarray, n_folds: int) -> list[list[str]]:
    """The distinct participants (sorted naturally) in ``n_folds`` contiguous groups of near-equal size."""
    names = sorted({str(p) for p in participants}, key=lambda t: (len(t), t))
    if not 2 <= n_folds <= len(names):
        raise HandoverStudioError(f"need 2..{len(names)} folds for {len(names)} participants, got {n_folds}")
    return [[str(n) for n in g] for g in np.array_split(np.array(names, dtype=object), n_folds)]


def cross_validate(
    data: FeatureSet,
    branches: str | tuple[str, ...],
    config: TrainConfig = TrainConfig(),
    n_folds: int = 5,
    *,
    progress: Callable[[int, int, float], None] | None = None,
) -> dict[str, Any]:
    """Participant-grouped k-fold cross-validation of one model configuration on ``data``.

    Each fold holds out a group of participants (:func:`participant_folds`), trains on the rest with
    ``config`` and predicts the held-out usable frames. Returns ``mae_deg`` / ``rmse_deg`` pooled over all
    held-out frames, ``fold_mae_deg`` per fold, ``folds`` (the held-out participants) and
    ``final_mse`` (training loss of each fold). ``progress(fold, epoch, loss)`` is called every epoch.
    Meant for choosing options on the training participants only, never on the test ones.
    """
    if "participant" not in data.attrs:
        raise HandoverStudioError("cross-validation needs the participant attribute of every frame")
    part = data.attrs["participant"]
    folds = participant_folds(part, n_folds)
    usable = data.usable()
    preds, gts, fold_mae, final_mse = [], [], [], []
    for f, held in enumerate(folds):
        is_held = np.isin(part, held)
        step = None if progress is None else (lambda e, loss, f=f: progress(f, e, loss))
        model, hist = train_model(data.subset(~is_held), branches, config, progress=step)
        val = data.subset(is_held & usable)
        pred = predict(model, val)
        preds.append(pred)
        gts.append(val.target)
        fold_mae.append(joint_errors_deg(pred, val.target)["mae_deg"])
        final_mse.append(hist[-1])
    pooled = joint_errors_deg(np.concatenate(preds), np.concatenate(gts))
    return {**pooled, "fold_mae_deg": fold_mae, "folds": folds, "final_mse": final_mse}
