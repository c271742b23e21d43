"""The dashboard's pose worker and the offline ``pose`` command give the same result for the same frame,
without the tracker and with it (``pose --tracker`` against the dashboard with both pipelines on).

A real CORSMAL clip is imported to MCAP; ``handover-studio pose --every 10`` runs its frames in order,
the dashboard's worker (``app.server.workers``, the pose ``PipelineSpec`` as the dashboard builds it)
gets the same frames asked in a scrambled order, with a +10 jump sequence and seeks back and forth.
Frames 90-110 of this clip are the ones where mediapipe's tracking mode found nobody when run in order.
With the tracker, the tab steps +10 from frame 0 (the tracker's worker steps the frames in between, as a
sequential run does) and the pose worker takes the tracker's box of each frame.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.cli import main
from app.server.cache import ResultCache
from app.server.library import RecordingLibrary
from app.server.workers import PIPELINES, WorkerPool

pytestmark = pytest.mark.shared


@pytest.fixture(scope="module")
def clip_mcap(shared_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    clip = shared_dir / "data" / "corsmal_benchmark" / "cup2_middle_cut.mp4"
    rec_path = tmp_path_factory.mktemp("parity") / "clip.mcap"
    assert main(["import-video", str(clip), "--out", str(rec_path), "--resize", "640"]) == 0
    return rec_path


def _offline(rec_path: Path, out: Path, *extra: str) -> tuple[dict[int, Any], dict[int, Any]]:
    assert main(["pose", str(rec_path), "--out", str(out), "--every", "10", *extra]) == 0
    with (out / "predictions.csv").open() as f:
        offline = {int(r["frame"]): r for r in csv.DictReader(f)}
    with (out / "stages.csv").open() as f:
        stages = {int(r["frame"]): r for r in csv.DictReader(f)}
    assert sorted(offline) == list(range(0, 180, 10))
    return offline, stages


def _defaults(name: str) -> dict[str, Any]:
    return {p.name: p.default for p in PIPELINES[name].params()}  # the pipelines panel's defaults


def _ask(workers: list[Any], i: int) -> None:
    """Ask every worker for frame ``i`` (as the player does) and wait until the last one has it."""
    for w in workers:
        w.request(1, i)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not all(w.done(i) and not w.busy() for w in workers):
        time.sleep(0.02)
    assert all(w.done(i) for w in workers), f"frame {i} not done: {[w.status for w in workers]}"


def _same(r: Any, row: dict[str, str], st: dict[str, str], joints: list[str], i: int) -> None:
    assert (r.joints_deg is None) == (row[joints[0]] == ""), (i, r.reason, st["reason"])
    assert r.reason == st["reason"], i
    if r.joints_deg is not None:
        dash = np.array([r.joints_deg[n] for n in joints])
        off = np.array([float(row[n]) for n in joints])
        assert np.abs(dash - off).max() < 0.01, (i, dash, off)  # the CSV keeps 3 decimals
    box = [int(v) for v in r.mask_box_xywh] if r.mask_box_xywh is not None else None
    assert box == (
        [int(st[k]) for k in ("mask_x", "mask_y", "mask_w", "mask_h")] if st["mask_x"] else None
    ), i


def test_dashboard_pose_worker_matches_the_pose_command(
    clip_mcap: Path, models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    offline, stages = _offline(clip_mcap, tmp_path / "pose")
    capsys.readouterr()
    joints = [k for k in next(iter(offline.values())) if k not in ("frame", "log_time_ns")]
    found = [i for i, r in offline.items() if r[joints[0]] != ""]
    assert len(found) >= 15, stages  # the person is found in (nearly) every frame offline

    lib = RecordingLibrary(clip_mcap.parent, frame_cache_bytes=64 << 20, recording_cache_bytes=64 << 20)
    rec = lib.acquire(clip_mcap.name)
    pool = WorkerPool(ResultCache(256 << 20), models_dir=models_dir)
    w = pool.subscribe(1, rec, "pose", _defaults("pose"))
    order = [100, 90, 110, 0, 170, 50, 60, 70, 80, 120, 130, 10, 20, 160, 150, 140, 30, 40]
    try:
        for i in order:
            _ask([w], i)
        assert not w.errors, w.errors
        for i in order:
            r = w.cached(i)
            assert r is not None, i
            _same(r, offline[i], stages[i], joints, i)
    finally:
        pool.stop_all()
        lib.release(rec)


def test_dashboard_with_both_pipelines_matches_pose_tracker(
    clip_mcap: Path, models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    offline, stages = _offline(clip_mcap, tmp_path / "pose", "--tracker")
    capsys.readouterr()
    joints = [k for k in next(iter(offline.values())) if k not in ("frame", "log_time_ns")]
    boxes = {i: st["object_box_x"] for i, st in stages.items()}
    assert all(boxes.values()), boxes  # the tracker gave a box on every frame the pose ran on

    lib = RecordingLibrary(clip_mcap.parent, frame_cache_bytes=64 << 20, recording_cache_bytes=64 << 20)
    rec = lib.acquire(clip_mcap.name)
    pool = WorkerPool(ResultCache(256 << 20), models_dir=models_dir)
    # lockstep: the tracker's Siamese matcher in step with the frames, as `pose --tracker` runs it (the
    # dashboard's default, a worker thread, gives boxes that depend on the machine's load)
    tracker = pool.subscribe(1, rec, "tracker", {**_defaults("tracker"), "siamese_mode": "lockstep"})
    pose = pool.subscribe(1, rec, "pose", _defaults("pose"), box_source=tracker)
    try:
        for i in range(0, 180, 10):  # +10 steps from frame 0, paused
            _ask([tracker, pose], i)
        assert not pose.errors and not tracker.errors, (pose.errors, tracker.errors)
        for i in range(0, 180, 10):
            r = pose.cached(i)
            assert r is not None, i
            st = stages[i]
            want = [float(st[f"object_box_{k}"]) for k in "xywh"]
            assert np.allclose(r.extras["object_box"], want, atol=0.006), (i, r.extras["object_box"], want)
            _same(r, offline[i], st, joints, i)
            # cached under its box: a tab running the pose pipeline alone does not get it
            assert pose.cache.get(pose.key.result_key(i)) is None, i
    finally:
        pool.stop_all()
        lib.release(rec)
