"""The dashboard's pose worker and the offline ``pose`` command give the same result for the same frame.

A real CORSMAL clip is imported to MCAP; ``handover-studio pose --every 10`` runs its frames in order,
the dashboard's worker (``app.server.workers``, the pose ``PipelineSpec`` as the dashboard builds it)
gets the same frames asked in a scrambled order, with a +10 jump sequence and seeks back and forth.
Frames 90-110 of this clip are the ones where mediapipe's tracking mode found nobody when run in order.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.server.cache import ResultCache
from app.server.library import RecordingLibrary
from app.server.workers import PIPELINES, PipelineWorker, WorkerKey, params_key


@pytest.mark.shared
def test_dashboard_pose_worker_matches_the_pose_command(
    shared_dir: Path, models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    clip = shared_dir / "data" / "corsmal_benchmark" / "cup2_middle_cut.mp4"
    rec_path = tmp_path / "clip.mcap"
    assert main(["import-video", str(clip), "--out", str(rec_path), "--resize", "640"]) == 0
    out = tmp_path / "pose"
    assert main(["pose", str(rec_path), "--out", str(out), "--every", "10"]) == 0
    capsys.readouterr()
    with (out / "predictions.csv").open() as f:
        offline = {int(r["frame"]): r for r in csv.DictReader(f)}
    with (out / "stages.csv").open() as f:
        stages = {int(r["frame"]): r for r in csv.DictReader(f)}
    assert sorted(offline) == list(range(0, 180, 10))
    joints = [k for k in next(iter(offline.values())) if k not in ("frame", "log_time_ns")]
    found = [i for i, r in offline.items() if r[joints[0]] != ""]
    assert len(found) >= 15, stages  # the person is found in (nearly) every frame offline

    lib = RecordingLibrary(tmp_path, frame_cache_bytes=64 << 20, recording_cache_bytes=64 << 20)
    rec = lib.acquire("clip.mcap")
    spec = PIPELINES["pose"]
    params = {p.name: p.default for p in spec.params()}  # the pipelines panel's defaults
    w = PipelineWorker(
        WorkerKey(rec.key, "pose", params_key(params)), spec, params, rec, ResultCache(256 << 20),
        models_dir=models_dir,
    )  # fmt: skip
    order = [100, 90, 110, 0, 170, 50, 60, 70, 80, 120, 130, 10, 20, 160, 150, 140, 30, 40]
    try:
        for i in order:
            w.request(1, i)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not (w.done(i) and not w.busy()):
                time.sleep(0.02)
            assert w.done(i), f"frame {i} not done: {w.status}"
        assert not w.errors, w.errors
        for i in order:
            r = w.cached(i)
            assert r is not None, i
            row, st = offline[i], stages[i]
            assert (r.joints_deg is None) == (row[joints[0]] == ""), (i, r.reason, st["reason"])
            assert r.reason == st["reason"], i
            if r.joints_deg is not None:
                dash = np.array([r.joints_deg[n] for n in joints])
                off = np.array([float(row[n]) for n in joints])
                assert np.abs(dash - off).max() < 0.01, (i, dash, off)  # the CSV keeps 3 decimals
            box = [int(v) for v in r.mask_box_xywh] if r.mask_box_xywh is not None else None
            assert box == (
                [int(st[k]) for k in ("mask_x", "mask_y", "mask_w", "mask_h")] if st["mask_x"] else None
            )
    finally:
        w.stop()
        w.join(5)
        lib.release(rec)
