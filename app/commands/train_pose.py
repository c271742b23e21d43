"""``handover-studio train-pose --train REC... --out MODEL.pt``: train the occlusion-pose DNN from recordings
with joint ground truth (the paper's settings: 100 epochs, Adam, lr 0.001, batch 16, MSE; seeded)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.commands._args import (
    add_engine_args,
    engine_from_args,
    float_in,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
)
from app.commands._overrides import add_set_option, parse_overrides


def add_pipeline_args(p: argparse.ArgumentParser, *, default_keypoints: str = "mediapipe") -> None:
    """Options that choose the pipeline's backends (shared by pose, train-pose, bench-pose)."""
    p.add_argument(
        "--keypoints",
        default=default_keypoints,
        help="keypoint backend: mediapipe, topic, onnx-pose, ultralytics",
    )
    p.add_argument(
        "--keypoint-weights", default=None, metavar="PATH", help="weights for onnx-pose / ultralytics"
    )
    p.add_argument("--segmenter", default="default", help="segmentation backend: default, fastsam")
    p.add_argument(
        "--segmenter-weights", default=None, metavar="PATH", help="FastSAM weights for --segmenter fastsam"
    )
    p.add_argument("--no-defisheye", action="store_true", help="skip the de-fisheye step")
    p.add_argument(
        "--tolerance",
        type=positive_float,
        default=None,
        help="eq. (3) tolerance, fraction of the image width",
    )
    add_set_option(
        p,
        "any other PoseConfig field (repeatable; e.g. min_confidence=0.5, chest_side=left, refine=off), "
        "applied after the options above",
    )


def pipeline_config(args: argparse.Namespace, **overrides: Any) -> Any:
    from pipelines.occlusion_pose.runner import PoseConfig

    kw: dict[str, Any] = dict(
        keypoints=args.keypoints, keypoint_weights=args.keypoint_weights, segmenter=args.segmenter,
        segmenter_weights=args.segmenter_weights, defisheye=not args.no_defisheye,
    )  # fmt: skip
    if args.tolerance is not None:
        kw["tolerance"] = args.tolerance
    kw.update(parse_overrides(PoseConfig, getattr(args, "overrides", [])))
    kw.update(overrides)
    config = PoseConfig(**kw)
    config.check()  # a wrong --set fails before anything loads
    return config


def add_train_args(p: argparse.ArgumentParser) -> None:
    """Regularisation options of :class:`TrainConfig` (shared by train-pose and bench-pose). Each defaults
    to None, which :func:`train_config` leaves out, so TrainConfig's own default applies and every command
    trains the same way unless told otherwise; and building the parser does not import torch."""
    p.add_argument(
        "--hidden", type=positive_int, default=None, help="width of the branch MLPs and the dense head"
    )
    p.add_argument("--weight-decay", type=nonnegative_float, default=None, help="Adam weight decay")
    p.add_argument(
        "--dropout", type=float_in(0.0, 0.99), default=None, help="dropout after every hidden ReLU"
    )
    p.add_argument(
        "--batch-norm",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="batch norm in the mask CNN",
    )
    p.add_argument(
        "--input-noise",
        type=nonnegative_float,
        default=None,
        help="std of Gaussian noise on the standardised angles and descriptor while training",
    )
    p.add_argument(
        "--descriptor-blocks",
        default=None,
        metavar="N,M",
        help="standardise the descriptor with one std per block of these sizes ('' = per feature)",
    )


def train_config(args: argparse.Namespace, **overrides: Any) -> Any:
    """The :class:`TrainConfig` of the parsed options (those a command lacks keep TrainConfig's default)."""
    from pipelines.common.errors import HandoverStudioError
    from pipelines.occlusion_pose.train import TrainConfig

    kw: dict[str, Any] = {}
    for name in (
        "epochs",
        "lr",
        "batch_size",
        "seed",
        "hidden",
        "weight_decay",
        "dropout",
        "batch_norm",
        "input_noise",
    ):
        if getattr(args, name, None) is not None:
            kw[name] = getattr(args, name)
    blocks = getattr(args, "descriptor_blocks", None)
    if blocks is not None:
        try:
            kw["descriptor_blocks"] = tuple(int(b) for b in str(blocks).split(",") if b.strip())
        except ValueError as e:
            raise HandoverStudioError(
                f"--descriptor-blocks must be comma-separated sizes, got {blocks!r}"
            ) from e
    kw.update(overrides)
    return TrainConfig(**kw)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "train-pose",
        help="train the occlusion-pose DNN from recordings with joint ground truth",
        description="Extract features from the recordings (cached), then train the three-branch model "
        "(100 epochs, Adam, lr 0.001, batch 16, MSE) and save it.",
    )
    p.add_argument("--train", nargs="+", required=True, metavar="REC", help=".mcap files or folders of them")
    p.add_argument("--out", required=True, metavar="MODEL.pt", help="where to write the model")
    p.add_argument(
        "--branches",
        default="angles,mask,descriptor",
        help="comma-separated subset of angles,mask,descriptor",
    )
    p.add_argument("--epochs", type=positive_int, default=100)
    p.add_argument("--lr", type=positive_float, default=1e-3)
    p.add_argument("--batch-size", type=positive_int, default=16)
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument(
        "--cache", default=None, metavar="DIR", help="feature cache folder (default ~/.cache/handover-studio)"
    )
    p.add_argument("--no-cache", action="store_true", help="do not read or write the feature cache")
    add_engine_args(p)
    add_train_args(p)
    add_pipeline_args(p, default_keypoints="topic")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    from tqdm import tqdm

    from app.eval.pose_features import DEFAULT_CACHE, expand_recordings, extract_features
    from pipelines.occlusion_pose.model import parse_branches
    from pipelines.occlusion_pose.train import train_model

    branches = parse_branches(args.branches)
    paths = expand_recordings(args.train)
    config = pipeline_config(args)
    cache = None if args.no_cache else Path(args.cache) if args.cache else DEFAULT_CACHE
    t0 = time.perf_counter()
    tc = train_config(args)  # a bad option fails before the features are extracted
    # progress bars on a terminal only (disable=None): a script's stderr keeps just an error's one line
    with tqdm(desc="features", unit="frame", disable=None) as bar:
        data = extract_features(
            paths, config, cache_dir=cache, progress=bar.update, engine=engine_from_args(args)
        )
    t_feat = time.perf_counter() - t0
    usable = int(data.usable().sum())
    print(f"{len(data)} frames from {len(paths)} recordings, {int(data.filtered.sum())} filtered "
          f"(keypoints failed), {usable} used; features {t_feat:.1f} s")  # fmt: skip
    t1 = time.perf_counter()
    with tqdm(total=args.epochs, desc=f"train {','.join(branches)}", unit="epoch", disable=None) as bar:

        def step(epoch: int, loss: float) -> None:
            bar.set_postfix(mse=f"{loss:.4f}")
            bar.update(1)

        model, history = train_model(data, branches, tc, progress=step)
    out = Path(args.out)
    from app.atomic import atomic_path
    from pipelines.common.errors import HandoverStudioError

    try:
        with atomic_path(out) as tmp:  # a model file appears whole or not at all
            _save(model, tmp, args, usable, history, config, tc)
    except OSError as e:
        raise HandoverStudioError(f"{e.filename or out}: cannot write the model: {e.strerror or e}") from None
    print(f"trained in {time.perf_counter() - t1:.1f} s, final MSE {history[-1]:.4f} -> {out} "
          f"({out.stat().st_size / 1024:.0f} KiB)")  # fmt: skip
    return 0


def _save(model: Any, path: Path, args: argparse.Namespace, usable: int, history: list[float], config: Any,
          tc: Any) -> None:  # fmt: skip
    from dataclasses import asdict

    model.save(path, extra={"train_frames": usable, "epochs": args.epochs, "seed": args.seed,
                           "final_mse": history[-1], "keypoints": config.keypoints,
                           "train_config": asdict(tc)})  # fmt: skip
