"""``handover-studio batch``: many recordings, each folder exactly the single command's, local and Ray
engines giving the same results, failures recorded, resume, Ctrl-C."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.batch.bench import result_files
from app.batch.jobs import BatchError, find_recordings
from app.cli import main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three 1 s generated recordings with their ground truth."""
    folder = tmp_path_factory.mktemp("recs")
    for seed in range(3):
        rc = main(["generate", "approach", "--scenario", "simple", "--seconds", "1", "--seed", str(seed),
                   "--out", str(folder / f"rec{seed}.mcap")])  # fmt: skip
        assert rc == 0
    return folder


def _summary(out: Path) -> list[dict[str, str]]:
    with open(out / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_folders_expand_and_bad_inputs_are_refused(tmp_path: Path, recordings: Path) -> None:
    found = find_recordings([str(recordings)], "track")
    assert [p.name for p in found] == ["rec0.mcap", "rec1.mcap", "rec2.mcap"]
    assert find_recordings([str(recordings / "rec1.mcap"), str(recordings)], "track")[0].name == "rec1.mcap"
    with pytest.raises(BatchError, match="no such recording or folder"):
        find_recordings([str(tmp_path / "nope")], "track")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BatchError, match="folder holds no .mcap or .mp4"):
        find_recordings([str(tmp_path / "empty")], "track")
    (tmp_path / "other").mkdir()
    shutil.copy(recordings / "rec0.mcap", tmp_path / "other" / "rec0.mcap")
    with pytest.raises(BatchError, match="have one name"):
        find_recordings([str(recordings), str(tmp_path / "other")], "track")


def test_local_batch_is_the_single_command_per_recording(
    tmp_path: Path, recordings: Path, models_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "in"
    shutil.copytree(recordings, bad)
    (bad / "broken.mcap").write_bytes((recordings / "rec0.mcap").read_bytes()[:300])  # truncated
    out = tmp_path / "out"
    rc = main(["batch", "track", str(bad), "--out", str(out), "--workers", "2", "--", "--init-box", "gt"])
    assert rc == 1  # one failed, the batch went on
    rows = {r["recording"]: r for r in _summary(out)}
    assert rows["broken"]["status"] == "failed" and "broken.mcap" in rows["broken"]["error"]
    assert "\n" not in rows["broken"]["error"]
    assert all(rows[f"rec{i}"]["status"] == "ok" for i in range(3))
    assert float(rows["rec0"]["iou_mean"]) > 0.5
    assert not (out / "broken").exists() and not [p for p in out.iterdir() if ".partial-" in p.name]
    doc = json.loads((out / "summary.json").read_text())
    assert doc["counts"]["ok"] == 3 and doc["counts"]["failed"] == 1
    # the whole-set table: eval tracking over the three
    with open(out / "tracking.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert table[0]["method"] == "ours" and table[0]["runs"] == "3"
    # each folder holds what the single command writes, the same bytes (timings aside)
    single = tmp_path / "single"
    assert main(["track", str(bad / "rec1.mcap"), "--out", str(single / "rec1"), "--init-box", "gt"]) == 0
    assert sorted(p.name for p in (out / "rec1").iterdir()) == sorted(
        p.name for p in (single / "rec1").iterdir()
    )
    assert (out / "rec1" / "boxes.txt").read_bytes() == (single / "rec1" / "boxes.txt").read_bytes()
    mine, theirs = result_files(out), result_files(single)
    assert mine["rec1/stages.csv"] == theirs["rec1/stages.csv"]
    assert mine["rec1/metrics.json"] == theirs["rec1/metrics.json"]
    # a second batch into the same folder needs --resume
    assert main(["batch", "track", str(recordings), "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err


def test_resume_skips_complete_folders_and_reruns_half_written_ones(
    tmp_path: Path, recordings: Path, models_dir: Path
) -> None:
    out = tmp_path / "out"
    args = ["batch", "track", str(recordings), "--out", str(out), "--workers", "2", "--", "--init-box", "gt"]
    assert main(args) == 0
    before = (out / "rec0" / "boxes.txt").stat().st_mtime_ns
    shutil.rmtree(out / "rec2")
    (out / ".rec2.partial-host-1").mkdir()  # a run killed half-way
    (out / ".rec2.partial-host-1" / "boxes.txt").write_text("half")
    assert main([*args[:7], "--resume", *args[7:]]) == 0
    rows = {r["recording"]: r for r in _summary(out)}
    assert rows["rec0"]["status"] == rows["rec1"]["status"] == "skipped"
    assert rows["rec2"]["status"] == "ok" and (out / "rec2" / "boxes.txt").is_file()
    assert (out / "rec0" / "boxes.txt").stat().st_mtime_ns == before
    assert not (out / ".rec2.partial-host-1").exists()
    assert rows["rec0"]["iou_mean"]  # a skipped recording keeps its metrics


def test_ray_engine_gives_the_local_engines_results(
    tmp_path: Path, recordings: Path, models_dir: Path
) -> None:
    opts = ["--", "--init-box", "gt"]
    assert (
        main(["batch", "track", str(recordings), "--out", str(tmp_path / "local"), "--workers", "2", *opts])
        == 0
    )
    rc = main(["batch", "track", str(recordings), "--out", str(tmp_path / "ray"), "--engine", "ray",
               "--workers", "2", *opts])  # fmt: skip
    assert rc == 0
    assert result_files(tmp_path / "ray") == result_files(tmp_path / "local")
    assert {r["status"] for r in _summary(tmp_path / "ray")} == {"ok"}


def test_eval_batch_writes_the_whole_set_table_eval_writes(
    tmp_path: Path, recordings: Path, models_dir: Path
) -> None:
    recs = [str(recordings / f"rec{i}.mcap") for i in range(2)]
    assert (
        main(["batch", "eval", *recs, "--out", str(tmp_path / "b"), "--", "tracking", "--run", "simple"]) == 0
    )
    assert main(["eval", "tracking", *recs, "--run", "simple", "--out", str(tmp_path / "e")]) == 0
    assert (tmp_path / "b" / "tracking.csv").read_text() == (tmp_path / "e" / "tracking.csv").read_text()
    assert (tmp_path / "b" / "rec0" / "tracking.csv").is_file()


def test_ctrl_c_stops_cleanly(tmp_path: Path, recordings: Path, models_dir: Path) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    for i in range(6):
        shutil.copy(recordings / "rec0.mcap", inputs / f"r{i}.mcap")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.cli",
            "batch",
            "track",
            str(inputs),
            "--out",
            str(out),
            "--workers",
            "1",
            "--",
            "--init-box",
            "gt",
        ],  # fmt: skip
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "r0").is_dir():
        time.sleep(0.2)
    assert (out / "r0").is_dir(), "the first recording never completed"
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()[-2000:]
    assert b"Traceback" not in err
    assert not [p for p in out.iterdir() if ".partial-" in p.name]
    statuses = {r["recording"]: r["status"] for r in _summary(out)}
    assert statuses["r0"] == "ok" and "interrupted" in statuses.values()
    assert all((out / s).is_dir() == (st == "ok") for s, st in statuses.items())


def test_ray_cluster_of_two_nodes_runs_the_batch(tmp_path: Path, recordings: Path, models_dir: Path) -> None:
    """A head and a second node (a raylet of its own, started as on another machine) on this machine:
    the batch reaches the cluster by its address and both nodes run recordings."""
    import socket

    ray_cli = str(Path(sys.executable).with_name("ray"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"127.0.0.1:{port}"
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    start = [ray_cli, "start", "--num-cpus", "1", "--disable-usage-stats"]
    try:
        subprocess.run([*start, "--head", "--port", str(port), "--include-dashboard", "false"],
                       check=True, capture_output=True, env=env, timeout=120)  # fmt: skip
        subprocess.run([*start, "--address", address], check=True, capture_output=True, env=env, timeout=120)
        out = tmp_path / "out"
        inputs = tmp_path / "in"
        inputs.mkdir()
        for i in range(4):
            shutil.copy(recordings / f"rec{i % 3}.mcap", inputs / f"r{i}.mcap")
        rc = main(["batch", "track", str(inputs), "--out", str(out), "--engine", "ray", "--address", address,
                   "--", "--init-box", "gt"])  # fmt: skip
        assert rc == 0
        rows = _summary(out)
        assert {r["status"] for r in rows} == {"ok"}
        nodes = {r["host"].rsplit("-", 1)[-1] for r in rows}
        assert len(nodes) == 2, rows  # both nodes ran tasks
    finally:
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, env=env, timeout=120)


def test_engines_map_a_function_in_order() -> None:
    """The engines' ``map`` (what the benchmarks' own loops run on): results in the items' order."""
    from app.batch.engines import LocalEngine, RayEngine

    items = [-5, 3, -1, 0, 7]
    seen: list[int] = []
    assert LocalEngine(2).map(abs, items, seen.append) == [5, 3, 1, 0, 7]
    assert sorted(seen) == [0, 1, 2, 3, 4]
    assert LocalEngine(1).map(abs, items) == [5, 3, 1, 0, 7]
    assert RayEngine(2).map(abs, items) == [5, 3, 1, 0, 7]
    with pytest.raises(TypeError):
        LocalEngine(2).map(abs, ["a", "b"])


def test_pose_features_extracted_in_parallel_are_the_serial_ones(tmp_path: Path) -> None:
    """bench-pose and train-pose extract each recording's features in a worker of their own: the same
    arrays as one after another."""
    import numpy as np

    from app.batch.engines import LocalEngine
    from app.eval.pose_features import extract_features
    from pipelines.occlusion_pose.runner import PoseConfig

    grid = tmp_path / "grid"
    assert main(["generate", "grid", "--participants", "2", "--frames", "1", "--out", str(grid)]) == 0
    paths = sorted(grid.glob("*.mcap"))
    config = PoseConfig(keypoints="topic")
    serial = extract_features(paths, config, cache_dir=None)
    parallel = extract_features(paths, config, cache_dir=tmp_path / "cache", engine=LocalEngine(2))
    assert len(serial) == len(parallel) > 0
    for name in ("angles", "masks", "descriptor", "target", "filtered", "mask_found", "index", "recording"):
        np.testing.assert_array_equal(getattr(serial, name), getattr(parallel, name), err_msg=name)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2


def test_bench_tracking_runs_through_the_engines_with_the_serial_figures(
    tmp_path: Path, models_dir: Path
) -> None:
    """bench-tracking's own loop on the batch engine: each worker loads and runs its recordings, and
    every run's figures are the serial ones (latencies aside: measured, not computed)."""
    from app.batch.engines import LocalEngine
    from app.eval.tracking_bench.options import BenchOptions
    from app.eval.tracking_bench.runs import run_all

    opts = BenchOptions(scenarios=("simple",), seeds=(0, 1), seconds=1.0, cache=tmp_path / "cache",
                        max_frames=12, models_dir=models_dir)  # fmt: skip
    methods = ["THOR-fod (ours, full)", "CSRT"]
    serial = run_all(opts, methods)
    parallel = run_all(opts, methods, LocalEngine(2))
    assert [(r["recording"], r["method"]) for r in parallel] == [
        (r["recording"], r["method"]) for r in serial
    ]
    assert len(serial) == 4
    for a, b in zip(serial, parallel, strict=True):
        assert a["metrics"] == b["metrics"], (a["recording"], a["method"])
