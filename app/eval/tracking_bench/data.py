"""The bench's sequences: generated approach recordings (``app.generate``, cached in a folder tagged
``CACHEDIR.TAG`` that the dashboard does not list) and any labelled recording or video given with
``--extra``, each decoded into memory with its ground truth, one at a time."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from app.cache_dir import mark_cache_dir
from app.eval.tracking_bench.options import BenchOptions
from pipelines.common.errors import HandoverStudioError

log = logging.getLogger(__name__)


class Sequence_:
    """One recording decoded: its frames, ground-truth boxes (N, 4) xywh and absent flags (N,)."""

    def __init__(
        self,
        name: str,
        scenario: str,
        frames: list[Any],
        gt: np.ndarray,
        absent: np.ndarray,
        obj: str = "",
    ) -> None:
        self.name, self.scenario, self.frames, self.gt, self.absent = name, scenario, frames, gt, absent
        self.obj = obj  # the generator's object ("" when the recording does not say)


def load_recording(
    path: Path, scenario: str | None, max_frames: int | None, gt_arg: str | None = None
) -> Sequence_:
    """A recording or video with its ground truth (``gt_arg``: a GOT-10k folder, or the recording's
    own), its frames decoded into memory; scenario ``real`` when it has none of the generator's."""
    from app.commands.track import load_ground_truth, open_source
    from app.eval.tracking import object_of, scenario_of

    src = open_source(path)
    try:
        gt = load_ground_truth(path, src, gt_arg)
        if gt is None:
            raise HandoverStudioError(f"{path}: no ground truth (gt topic or {path.with_suffix('.gt')}/)")
        n = len(src) if max_frames is None else min(len(src), max_frames)
        frames = [src.frame(i) for i in range(n)]
        # a recording without the generator's scenario (a robot bag, a video) is a row of its own
        has_meta = hasattr(src, "metadata")  # a video has none
        sc = scenario or (scenario_of(src) if has_meta else "all")
        sc = "real" if sc == "all" else sc
        obj = object_of(src) if has_meta else ""
    finally:
        src.close()
    return Sequence_(path.stem, sc, frames, gt[0][:n], gt[1][:n], obj)


SequenceSpec = tuple[Any, ...]
"""What to load, before it is loaded: ``("synthetic", scenario, seed)``, ``("generated", scenario, seed)``
or ``("extra", recording, ground truth or None)``; small and picklable, so a worker loads its own."""


def sequence_specs(opts: BenchOptions) -> list[SequenceSpec]:
    """The bench's recordings in order; a wrong ``--extra`` path is reported before anything runs."""
    for rec, _gt in opts.extras:
        if not Path(rec).exists():
            raise HandoverStudioError(f"--extra {rec}: no such file")
    kind = "synthetic" if opts.synthetic else "generated"
    specs: list[SequenceSpec] = [(kind, sc, seed) for sc in opts.scenarios for seed in opts.seeds]
    return specs + [("extra", rec, gt_arg or None) for rec, gt_arg in opts.extras]


def load_spec(opts: BenchOptions, spec: SequenceSpec) -> Sequence_:
    """One recording decoded (a generated one made into ``opts.cache`` first when missing)."""
    kind = spec[0]
    if kind == "extra":
        return load_recording(Path(spec[1]), None, opts.max_frames, spec[2])
    sc, seed = spec[1], spec[2]
    if kind == "synthetic":
        from app.generate.tracking_sequences import make_sequence

        n = int(round(opts.seconds * 30))
        s = make_sequence(sc, seed=seed, n_frames=n if opts.max_frames is None else min(n, opts.max_frames))
        return Sequence_(f"synthetic_{sc}_s{seed}", sc, s.frames, s.gt_xywh, s.absent)
    from app.generate.scenes.approach import APPROACH_VERSION, generate_approach

    obj = f"_{opts.object_name}" if opts.object_name else ""
    # the generator's version in the name: a recording cached by another version is not reused
    path = Path(opts.cache) / f"approach_{sc}_s{seed}_{opts.seconds:g}s{obj}_v{APPROACH_VERSION}.mcap"
    mark_cache_dir(path.parent, "handover-studio bench-tracking")  # the dashboard leaves it out
    if not path.is_file():
        t0 = time.perf_counter()
        generate_approach(path, scenario=sc, seed=seed, seconds=opts.seconds, object_name=opts.object_name)
        print(f"generated {path} in {time.perf_counter() - t0:.0f} s", flush=True)
    return load_recording(path, sc, opts.max_frames)


def load_sequences(opts: BenchOptions) -> Iterator[Sequence_]:
    """The bench's recordings, one at a time (a 4 s recording decoded is ~250 MB with its depth, so
    only the one being run is kept in memory), generated into ``opts.cache`` when missing."""
    for spec in sequence_specs(opts):
        yield load_spec(opts, spec)


def true_distances(seq: Sequence_, ee_cam_m: tuple[float, float, float]) -> list[float | None] | None:
    """The end effector's distance to the true object on each frame (None where it is absent), from the
    generator's object pose in the colour camera's frame; None when the recording has no such pose."""
    out: list[float | None] = []
    for f, absent in zip(seq.frames, seq.absent, strict=True):
        g = f.extras.get("gt_object") if f.extras else None
        if not isinstance(g, dict) or g.get("position_m") is None:
            return None
        if f.camera is not None and g.get("frame_id") not in (None, "", f.camera.frame_id):
            return None
        p = np.asarray(g["position_m"], dtype=np.float64)
        out.append(None if absent else float(np.linalg.norm(p - np.asarray(ee_cam_m))))
    return out
