"""Recordings -> pose features and per-frame pose results (used by ``pose``, ``train-pose`` and ``bench-pose``).

Feature extraction (de-fisheye, keypoints, segmentation, descriptors) is the slow part; it runs once per
recording and configuration and is cached as ``.npz`` under the cache folder, keyed by the recording's
path, size and modification time and the pipeline settings.

The predicted joints are a robot profile's ``predicted_joints`` (:data:`POSE_ROBOT` unless a trained
model says otherwise): they reach the features, and through training the checkpoint, as data.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from app.constants import META_SCENARIO, ROLE_GT_JOINTS
from pipelines.common.errors import HandoverStudioError
from pipelines.common.types import Frame, JointState
from pipelines.occlusion_pose.runner import PoseConfig, PosePipeline, PoseResult
from pipelines.occlusion_pose.train import ATTRIBUTES, FeatureSet
from robots.profiles import get_profile

FEATURE_VERSION = 3  # bump when feature extraction changes meaning
DEFAULT_CACHE = Path.home() / ".cache" / "handover-studio" / "pose-features"
POSE_ROBOT = "dual_arm_humanoid"  # the robot whose arm joints the pose stage predicts


def default_joint_names(robot: str = POSE_ROBOT) -> tuple[str, ...]:
    """The joints the pose stage predicts: ``robot``'s profile's ``predicted_joints`` (14 for the
    dual-arm humanoid). A profile that does not load raises its own error."""
    return tuple(get_profile(robot).predicted_joints)


def expand_recordings(items: list[str]) -> list[Path]:
    """Files as given, folders as their ``*.mcap`` (recursively, sorted), each once; errors name what is
    missing, and two recordings with one name (their feature caches would be one) are refused."""
    from app.batch.jobs import find_recordings

    return find_recordings(items, "eval")


def gt_degrees(frame: Frame, joint_names: tuple[str, ...]) -> np.ndarray:
    """The 14 ground-truth joint angles of ``frame`` in degrees (NaN where absent)."""
    gt = frame.extras.get(ROLE_GT_JOINTS)
    out = np.full(len(joint_names), np.nan, np.float32)
    if isinstance(gt, JointState):
        d = gt.as_dict()
        for i, n in enumerate(joint_names):
            if n in d:
                out[i] = np.degrees(d[n])
    return out


def scenario_attrs(metadata: dict[str, dict[str, str]], frame_index: int) -> dict[str, str]:
    """participant/pose/object/height/depth of one frame from the recording's scenario metadata.

    Grid recordings hold one participant and a ``variations`` JSON list (pose, object, height, depth of
    each variation) with ``frames_per_variation`` consecutive frames each; other recordings may carry the
    attributes directly.
    """
    meta = dict(metadata.get(META_SCENARIO, {}))
    out = {k: str(meta.get(k, "")) for k in ATTRIBUTES}
    variations = meta.get("variations")
    if variations:
        try:
            table = json.loads(variations)
            per = max(1, int(meta.get("frames_per_variation", "1")))
            v = table[min(frame_index // per, len(table) - 1)]
            out.update({k: str(v[k]) for k in ATTRIBUTES if k in v})
        except (ValueError, KeyError, IndexError, TypeError) as e:
            raise HandoverStudioError(f"{META_SCENARIO} metadata has unreadable variations: {e}") from e
    return out


def cache_key(path: Path, config: PoseConfig) -> str:
    st = path.stat()
    payload = json.dumps(
        {"v": FEATURE_VERSION, "path": str(path.resolve()), "size": st.st_size, "mtime": st.st_mtime_ns,
         "config": asdict(config)}, sort_keys=True, default=str,
    )  # fmt: skip
    return hashlib.sha1(payload.encode()).hexdigest()[:16]


def features_of(results: list[PoseResult], gts: list[np.ndarray], attrs: list[dict[str, str]], name: str,
                config: PoseConfig, joint_names: tuple[str, ...]) -> FeatureSet:  # fmt: skip
    n = len(results)
    s, dim = config.mask_size, config.descriptor_dim
    angles = np.zeros((n, 4), np.float32)
    masks = np.zeros((n, s, s), np.uint8)
    desc = np.zeros((n, dim), np.float32)
    found = np.zeros(n, bool)
    for i, r in enumerate(results):
        if r.features is not None:
            angles[i] = r.features.angles
            masks[i] = np.round(np.clip(r.features.mask, 0, 1) * 255).astype(np.uint8)
            desc[i] = r.features.descriptor
            found[i] = r.features.mask_found
    return FeatureSet(
        angles=angles, masks=masks, descriptor=desc,
        target=np.stack(gts).astype(np.float32) if gts else np.zeros((0, len(joint_names)), np.float32),
        filtered=np.array([r.filtered or r.features is None for r in results], bool), mask_found=found,
        index=np.array([r.index for r in results], np.int64), t_ns=np.array([r.t_ns for r in results], np.int64),
        recording=np.full(n, name), attrs={k: np.array([a[k] for a in attrs]) for k in ATTRIBUTES},
        joint_names=joint_names,
    )  # fmt: skip


ObjectBox = tuple[float, float, float, float]


def pose_steps(
    rec: Any,
    pipeline: PosePipeline,
    *,
    every: int = 1,
    tracker: Any = None,
    init_box: ObjectBox | None = None,
) -> Iterator[tuple[Frame, np.ndarray | None, PoseResult]]:
    """``(frame, object box, result)`` for every ``every``-th frame of the open source ``rec``, in order.

    With ``tracker`` (a :class:`~pipelines.fast_tracking.runner.FastTracker`), it is reset on
    ``init_box`` (None: its own detector starts it) and steps every frame, also those the pose pipeline
    skips; its box is the pose pipeline's object box, as the dashboard gives it when both pipelines run.
    A frame without a colour image is not tracked (the tracker compares consecutive images)."""
    if tracker is not None:
        tracker.reset(init_box)
    for i in range(len(rec)):
        if tracker is None and i % every:
            continue
        frame = rec.frame(i)
        box = None
        if tracker is not None and frame.color is not None:
            box = tracker.step(frame).box_xywh
        if i % every == 0:
            yield frame, box, pipeline.step(frame, object_box=box)


def run_recording(
    path: Path,
    pipeline: PosePipeline,
    *,
    every: int = 1,
    on_result: Any = None,
    tracker: Any = None,
    init_box: ObjectBox | None = None,
) -> tuple[list[PoseResult], list[np.ndarray], list[dict[str, str]]]:
    """Step ``pipeline`` through every ``every``-th frame of ``path`` (an MCAP recording or a video file),
    with ``tracker``'s boxes as the object box when given (:func:`pose_steps`)."""
    from app.recording.sources import open_source

    joint_names = pipeline.model.joint_names if pipeline.model is not None else default_joint_names()
    results: list[PoseResult] = []
    gts: list[np.ndarray] = []
    attrs: list[dict[str, str]] = []
    with open_source(path) as rec:
        if len(rec) == 0:
            raise HandoverStudioError(f"{path}: recording has no colour frames")
        for frame, _box, r in pose_steps(rec, pipeline, every=every, tracker=tracker, init_box=init_box):
            i = frame.index
            results.append(r)
            gts.append(gt_degrees(frame, joint_names))
            attrs.append(scenario_attrs(rec.metadata, i))
            if on_result is not None:
                on_result(r)
    return results, gts, attrs


def recording_features(job: tuple[Path, PoseConfig, Path | None]) -> FeatureSet:
    """One recording's features, from a pipeline of its own (and its cache file when there is a cache
    folder): the unit of work a batch engine runs in a worker."""
    path, config, cache_dir = job
    cached = _cache_file(path, config, cache_dir)
    if cached is not None and cached.is_file():
        return FeatureSet.load(cached)
    results, gts, attrs = run_recording(path, PosePipeline(config, load_model=False))
    fs = features_of(results, gts, attrs, path.stem, config, default_joint_names())
    if cached is not None:
        fs.save(cached)
    return fs


def _cache_file(path: Path, config: PoseConfig, cache_dir: Path | None) -> Path | None:
    if cache_dir is None:
        return None
    cache_dir.mkdir(parents=True, exist_ok=True)
    return cache_dir / f"{path.stem}.{cache_key(path, config)}.npz"


def extract_features(
    paths: list[Path], config: PoseConfig, *, cache_dir: Path | None = DEFAULT_CACHE, progress: Any = None,
    pipeline: PosePipeline | None = None, engine: Any = None,
) -> FeatureSet:  # fmt: skip
    """Features of every frame of ``paths`` (cached per recording); ``progress(n_frames)`` after each frame,
    or after each recording when an ``engine`` (``app.batch.engines``: ``LocalEngine(n)`` or
    ``RayEngine``) extracts the recordings not cached yet in parallel, each with a pipeline of its own."""
    if engine is not None and getattr(engine, "workers", 1) > 1 and pipeline is None:
        todo = [p for p in paths if not ((c := _cache_file(p, config, cache_dir)) and c.is_file())]
        done = dict(
            zip(todo, engine.map(recording_features, [(p, config, cache_dir) for p in todo]), strict=True)
        )
        sets = [done[p] if p in done else recording_features((p, config, cache_dir)) for p in paths]
        if progress is not None:
            for fs in sets:
                progress(len(fs))
        return FeatureSet.concat(sets)
    joint_names = default_joint_names()
    sets = []
    for p in paths:
        cached = _cache_file(p, config, cache_dir)
        if cached is not None and cached.is_file():
            fs = FeatureSet.load(cached)
            if progress is not None:
                progress(len(fs))
            sets.append(fs)
            continue
        # a pipeline of its own for each recording (unless one is given): what came before does not
        # change a recording's features, serial or in parallel
        pipe = pipeline if pipeline is not None else PosePipeline(config, load_model=False)
        results, gts, attrs = run_recording(p, pipe, on_result=(lambda _r: progress(1)) if progress else None)
        fs = features_of(results, gts, attrs, p.stem, config, joint_names)
        if cached is not None:
            fs.save(cached)
        sets.append(fs)
    return FeatureSet.concat(sets)
