"""Both pipelines on: the pose worker takes the tracker's box of the same frame as its object box, and a
pose result is cached under that box (one cache; a result computed without the tracker, or with another
box, never stands for it)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.server.cache import ResultCache
from app.server.library import RecordingLibrary
from app.server.panels.pipelines import subscribe_pipelines
from app.server.tabs import ClientState
from app.server.workers import PipelineSpec, WorkerPool
from pipelines.common.types import Frame
from tests.server_support import write_recording


@dataclass(frozen=True)
class BoxConfig:
    delay_s: float = 0.05


@dataclass(frozen=True)
class PoseStandInConfig:
    delay_s: float = 0.0


@dataclass(frozen=True)
class BoxResult:
    index: int
    box_xywh: np.ndarray | None


@dataclass(frozen=True)
class PoseStandInResult:
    index: int
    object_box: tuple[float, ...] | None


class BoxTracker:
    """A stand-in tracker, slower than the pose stand-in: a box that moves 2 px a frame (none on frame 3)."""

    def __init__(self, config: BoxConfig = BoxConfig()) -> None:
        self.config = config

    def reset(self, box: Any = None) -> None:
        pass

    def step(self, frame: Frame) -> BoxResult:
        time.sleep(self.config.delay_s)
        box = None if frame.index == 3 else np.array([2.0 * frame.index, 10.0, 20.0, 30.0])
        return BoxResult(frame.index, box)


class PoseStandIn:
    """Says which object box it was given."""

    def __init__(self, config: PoseStandInConfig = PoseStandInConfig()) -> None:
        self.config = config

    def step(self, frame: Frame, object_box: Any = None) -> PoseStandInResult:
        time.sleep(self.config.delay_s)
        box = None if object_box is None else tuple(float(v) for v in object_box)
        return PoseStandInResult(frame.index, box)


SPECS = {
    "pose": PipelineSpec(
        name="pose", title="pose", runner=f"{__name__}:PoseStandIn", config=f"{__name__}:PoseStandInConfig",
        stateful=False, object_box_from="tracker",
    ),
    "tracker": PipelineSpec(
        name="tracker", title="tracker", runner=f"{__name__}:BoxTracker", config=f"{__name__}:BoxConfig",
        stateful=True,
    ),
}  # fmt: skip


def _got(result: PoseStandInResult | None) -> tuple[float, ...] | None:
    assert result is not None
    return result.object_box


def _wait(pred: Any, what: str, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, what
        time.sleep(0.01)


def test_the_pose_worker_takes_the_trackers_box_and_is_cached_under_it(tmp_path: Path) -> None:
    write_recording(tmp_path / "r.mcap", frames=8, width=64, height=48, with_depth=False)
    lib = RecordingLibrary(tmp_path, frame_cache_bytes=8 << 20, recording_cache_bytes=8 << 20)
    rec = lib.acquire("r.mcap")
    cache = ResultCache(8 << 20)
    pool = WorkerPool(cache, specs=SPECS)
    try:
        alone = pool.subscribe(1, rec, "pose", {})
        tracker = pool.subscribe(2, rec, "tracker", {})
        shared = pool.subscribe(2, rec, "pose", {}, box_source=tracker)
        assert shared is not alone and shared.box_source is tracker and alone.box_source is None
        for i in (0, 1, 2, 3):
            alone.request(1, i)
            shared.request(2, i)  # asked before the tracker: it waits for the tracker's box
            time.sleep(0.01)
            assert shared.cached(i) is None and not shared.done(i)
            tracker.request(2, i)
            _wait(lambda i=i: shared.done(i) and alone.done(i), f"frame {i}")
            assert _got(alone.cached(i)) is None
            want = None if i == 3 else (2.0 * i, 10.0, 20.0, 30.0)
            assert _got(shared.cached(i)) == want, i
        # one cache: the box is part of the key, so the two results of frame 2 are two entries, and frame 3
        # (the tracker has no box there) is the pose result without a box, whichever worker made it
        assert _got(cache.get(shared.key.result_key(2, (4.0, 10.0, 20.0, 30.0)))) is not None
        assert _got(cache.get(alone.key.result_key(2))) is None
        assert shared.key.result_key(3, None) == alone.key.result_key(3)
        # a re-run forgets only this worker's result of that frame
        shared.rerun(2, 2)
        assert cache.get(alone.key.result_key(2)) is not None
        _wait(lambda: shared.done(2), "frame 2 again")
        assert not shared.errors and not alone.errors and not tracker.errors
    finally:
        pool.stop_all()
        lib.release(rec)


def test_a_tab_with_both_pipelines_on_gives_the_pose_worker_the_trackers_box(tmp_path: Path) -> None:
    write_recording(tmp_path / "r.mcap", frames=4, width=64, height=48, with_depth=False)
    lib = RecordingLibrary(tmp_path, frame_cache_bytes=8 << 20, recording_cache_bytes=8 << 20)
    rec = lib.acquire("r.mcap")

    class App:
        workers = WorkerPool(ResultCache(8 << 20), specs=SPECS)

    cs = ClientState(client_id=7, client=None)  # type: ignore[arg-type]
    cs.recording = rec
    try:
        cs.pipelines_on = {"pose": True, "tracker": False}
        subscribe_pipelines(App(), cs)  # type: ignore[arg-type]
        assert cs.extras["workers"]["pose"].box_source is None
        cs.pipelines_on["tracker"] = True
        subscribe_pipelines(App(), cs)  # type: ignore[arg-type]
        ws = cs.extras["workers"]
        assert ws["pose"].box_source is ws["tracker"]
        cs.pipelines_on["tracker"] = False
        subscribe_pipelines(App(), cs)  # type: ignore[arg-type]
        assert set(cs.extras["workers"]) == {"pose"} and cs.extras["workers"]["pose"].box_source is None
    finally:
        App.workers.stop_all()
        lib.release(rec)


def test_playing_the_tracker_works_ahead_while_the_pose_pipeline_finishes_a_frame(tmp_path: Path) -> None:
    """The pose pipeline needs the tracker's box of its frame, so the two cannot run on one frame at once;
    while the pose pipeline finishes one, the tracker goes on to the next one asked, and complete frames
    come at the slower pipeline's rate (0.2 s), not at the sum of the two (0.35 s)."""
    from app.server.panels.pipelines import set_pipeline
    from tests.server_support import dashboard_playing_pipelines

    specs = {
        "pose": PipelineSpec(
            name="pose", title="pose", runner=f"{__name__}:PoseStandIn", config=f"{__name__}:PoseStandInConfig",
            stateful=False, object_box_from="tracker",
        ),
        "tracker": SPECS["tracker"],
    }  # fmt: skip
    with dashboard_playing_pipelines(tmp_path, specs) as (d, c, cs):
        cs.pipeline_params = {"pose": {"delay_s": 0.2}, "tracker": {"delay_s": 0.15}}
        set_pipeline(d.app, cs, "tracker", True)
        set_pipeline(d.app, cs, "pose", True)
        ws = cs.extras["workers"]
        assert ws["pose"].box_source is ws["tracker"]
        c.wait_for(lambda: all(w.cached(0) is not None for w in ws.values()), what="frame 0 computed")
        shown: list[int] = []
        d.app.frame_listeners.append(lambda _cs, frame: shown.append(frame.index))
        c.trigger("Play / pause")
        time.sleep(6.0)
        played = sorted(set(shown) - {0})
        c.trigger("Play / pause")
        for i in played:  # each shown pose result took the tracker's box of its own frame
            assert _got(ws["pose"].cached(i)) == (2.0 * i, 10.0, 20.0, 30.0), i
        # 6 s / 0.2 s = 30 frames at the pose pipeline's rate; one after the other (0.35 s) gives 17
        assert len(played) >= 22, played
