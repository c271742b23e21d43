"""The three-branch multimodal DNN regression model (section III-D) and its checkpoint format.

Branch 1 (``angles``): the four shoulder/elbow angles -> an MLP. Branch 2 (``mask``): the refined object
mask (``1 x S x S``) -> a small CNN. Branch 3 (``descriptor``): Fourier descriptor + pose vector -> an MLP.
The outputs of the enabled branches are concatenated and pass through dense layers to the 14 joint angles
(degrees) of a robot profile's ``predicted_joints`` (``dual_arm_humanoid``'s for the committed weights),
which come in as data: from the training features, then from the checkpoint. Any non-empty subset of
branches can be enabled, which gives the paper's ablations (pose only = ``angles``; segmentation only =
``mask``; pose + segmentation = ``angles,mask``; full = all three).

Inputs and targets are standardised with statistics of the training set, which the checkpoint stores so the
model takes raw features and returns degrees.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pipelines.common.errors import HandoverStudioError

BRANCHES: tuple[str, ...] = ("angles", "mask", "descriptor")
CHECKPOINT_VERSION = 1


def parse_branches(text: str | tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """``"angles,mask"`` -> ``("angles", "mask")`` in canonical order; errors name the valid branches."""
    items = [t.strip() for t in (text.split(",") if isinstance(text, str) else text) if t.strip()]
    bad = [t for t in items if t not in BRANCHES]
    if bad or not items:
        raise HandoverStudioError(
            f"branches must be a non-empty subset of {','.join(BRANCHES)}; got {text!r}"
        )
    return tuple(b for b in BRANCHES if b in items)


@dataclass(frozen=True)
class ModelSpec:
    """Shapes and widths of a :class:`PoseNet` (stored in the checkpoint)."""

    branches: tuple[str, ...] = BRANCHES
    n_angles: int = 4
    mask_size: int = 32
    descriptor_dim: int = 38
    n_joints: int = 14
    hidden: int = 64
    mask_channels: tuple[int, ...] = (8, 16, 32)
    #: the predicted joints, in output order: a robot profile's ``predicted_joints`` (given by the
    #: caller, or read from the checkpoint; this module knows no robot)
    joint_names: tuple[str, ...] = field(kw_only=True)
    #: dropout after every hidden ReLU (branches and head); 0 adds no layers
    dropout: float = 0.0
    #: batch norm after every convolution of the mask CNN
    batch_norm: bool = False


class MaskCNN(nn.Module):
    """A small CNN: stride-2 3x3 convolutions (optionally batch-normed) with ReLU, global average pooling
    -> ``channels[-1]``."""

    def __init__(self, channels: tuple[int, ...], *, batch_norm: bool = False) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 1
        for c in channels:
            layers.append(nn.Conv2d(c_in, c, 3, stride=2, padding=1))
            if batch_norm:
                layers.append(nn.BatchNorm2d(c))
            layers.append(nn.ReLU(inplace=True))
            c_in = c
        self.body = nn.Sequential(*layers)
        self.out_dim = c_in

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x).mean(dim=(2, 3))


def _mlp(sizes: list[int], dropout: float, *, last_relu: bool = True) -> nn.Sequential:
    """Linear layers ``sizes[0] -> ... -> sizes[-1]``, ReLU (+ dropout when > 0) after each hidden one
    (and after the last when ``last_relu``). Without dropout the layer indices are those of the original
    ``Linear, ReLU, ...`` stacks, so checkpoints from before the option load unchanged."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_relu:
            layers.append(nn.ReLU())
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class PoseNet(nn.Module):
    """Three-branch regression: ``forward(angles (B,4), mask (B,1,S,S), descriptor (B,D)) -> (B,14)``.

    Disabled branches ignore their input (``None`` is fine). Works in standardised units; use
    :class:`PoseModel` for raw features in and degrees out.
    """

    def __init__(self, spec: ModelSpec) -> None:
        super().__init__()
        self.spec = spec
        h = spec.hidden
        width = 0
        self.angles_branch: nn.Module | None = None
        self.mask_branch: nn.Module | None = None
        self.descriptor_branch: nn.Module | None = None
        p = spec.dropout
        if "angles" in spec.branches:
            self.angles_branch = _mlp([spec.n_angles, h // 2, h // 2], p)
            width += h // 2
        if "mask" in spec.branches:
            cnn = MaskCNN(spec.mask_channels, batch_norm=spec.batch_norm)
            self.mask_branch = nn.Sequential(cnn, *_mlp([cnn.out_dim, h // 2], p))
            width += h // 2
        if "descriptor" in spec.branches:
            self.descriptor_branch = _mlp([spec.descriptor_dim, h, h // 2], p)
            width += h // 2
        if width == 0:
            raise HandoverStudioError("PoseNet needs at least one branch")
        self.head = _mlp([width, h, h, spec.n_joints], p, last_relu=False)

    def forward(
        self, angles: torch.Tensor | None, mask: torch.Tensor | None, descriptor: torch.Tensor | None
    ) -> torch.Tensor:
        parts = []
        if self.angles_branch is not None:
            assert angles is not None
            parts.append(self.angles_branch(angles))
        if self.mask_branch is not None:
            assert mask is not None
            parts.append(self.mask_branch(mask))
        if self.descriptor_branch is not None:
            assert descriptor is not None
            parts.append(self.descriptor_branch(descriptor))
        return self.head(torch.cat(parts, dim=1))


@dataclass
class Normaliser:
    """Per-feature mean/std of the angles, descriptor and targets (from the training set)."""

    angles_mean: np.ndarray
    angles_std: np.ndarray
    descriptor_mean: np.ndarray
    descriptor_std: np.ndarray
    target_mean: np.ndarray
    target_std: np.ndarray

    @classmethod
    def fit(
        cls,
        angles: np.ndarray,
        descriptor: np.ndarray,
        target: np.ndarray,
        *,
        descriptor_blocks: tuple[int, ...] = (),
    ) -> Normaliser:
        """Per-feature mean and std; with ``descriptor_blocks`` (sizes summing to the descriptor width)
        the descriptor's std is shared within each block (the RMS of the block's per-feature stds), which
        keeps the relative scale of the features inside a block."""

        def ms(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return x.mean(axis=0).astype(np.float32), np.maximum(x.std(axis=0), 1e-3).astype(np.float32)

        (am, asd), (dm, dsd), (tm, tsd) = ms(angles), ms(descriptor), ms(target)
        if descriptor_blocks:
            if sum(descriptor_blocks) != descriptor.shape[1] or min(descriptor_blocks) < 1:
                raise HandoverStudioError(
                    f"descriptor_blocks {descriptor_blocks} must be positive sizes summing to the "
                    f"descriptor width {descriptor.shape[1]} (train-pose / bench-pose --descriptor-blocks)"
                )
            sd = descriptor.std(axis=0)
            edges = np.cumsum((0, *descriptor_blocks))
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                dsd[lo:hi] = max(float(np.sqrt(np.mean(sd[lo:hi] ** 2))), 1e-3)
        return cls(am, asd, dm, dsd, tm, tsd)

    def to_dict(self) -> dict[str, list[float]]:
        return {k: np.asarray(v).tolist() for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, list[float]]) -> Normaliser:
        return cls(**{k: np.asarray(v, np.float32) for k, v in d.items()})


class PoseModel:
    """A trained :class:`PoseNet` with its normaliser: raw features in, joint degrees out (CPU, no grad).

    ``single_thread`` sets torch to one intra-op thread (process-wide): this 24k-parameter net runs in
    about 0.5 ms on one thread, while two OpenMP threads spinning against mediapipe and OpenCV on a
    2-core machine took ~90 ms a call.
    """

    def __init__(self, net: PoseNet, normaliser: Normaliser, *, single_thread: bool = True) -> None:
        if single_thread and torch.get_num_threads() != 1:
            torch.set_num_threads(1)
        self.net = net.eval()
        self.norm = normaliser
        self.spec = net.spec

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.spec.joint_names

    def predict(self, angles: np.ndarray, mask: np.ndarray, descriptor: np.ndarray) -> np.ndarray:
        """Batched ``(B,4)``, ``(B,S,S)``, ``(B,D)`` raw features -> ``(B,14)`` degrees."""
        n = self.norm
        a = torch.from_numpy(
            ((np.asarray(angles, np.float32) - n.angles_mean) / n.angles_std).astype(np.float32)
        )
        m = torch.from_numpy(np.asarray(mask, np.float32)[:, None])
        d = torch.from_numpy(
            ((np.asarray(descriptor, np.float32) - n.descriptor_mean) / n.descriptor_std).astype(np.float32)
        )
        with torch.inference_mode():
            y = self.net(a, m, d).numpy()
        return y * n.target_std + n.target_mean

    def save(self, path: str | Path, *, extra: dict[str, Any] | None = None) -> None:
        spec = asdict(self.spec)
        torch.save(
            {
                "version": CHECKPOINT_VERSION,
                "spec": spec,
                "normaliser": self.norm.to_dict(),
                "state_dict": {
                    k: v.half() if v.is_floating_point() else v for k, v in self.net.state_dict().items()
                },
                "extra": extra or {},
            },
            str(path),
        )

    @classmethod
    def load(cls, path: str | Path) -> PoseModel:
        p = Path(path)
        if not p.is_file():
            raise HandoverStudioError(
                f"pose model {p} not found (train one with `handover-studio train-pose`)"
            )
        try:
            ckpt = torch.load(str(p), map_location="cpu", weights_only=True)
        except Exception as e:
            raise HandoverStudioError(f"pose model {p} could not be read: {e}") from e
        if not isinstance(ckpt, dict) or ckpt.get("version") != CHECKPOINT_VERSION:
            raise HandoverStudioError(
                f"pose model {p} is not a version-{CHECKPOINT_VERSION} occlusion-pose checkpoint"
            )
        s = dict(ckpt["spec"])
        for k in ("branches", "mask_channels", "joint_names"):
            s[k] = tuple(s[k])
        spec = ModelSpec(**s)
        net = PoseNet(spec)
        try:
            net.load_state_dict(
                {k: v.float() if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()}
            )
        except RuntimeError as e:
            raise HandoverStudioError(
                f"pose model {p} does not fit the current PoseNet architecture: {e}"
            ) from e
        model = cls(net, Normaliser.from_dict(ckpt["normaliser"]))
        model.extra = dict(ckpt.get("extra", {}))
        return model

    extra: dict[str, Any] = {}
