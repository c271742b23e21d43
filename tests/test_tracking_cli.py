"""The ``track`` and ``bench-tracking`` commands, on a tiny recording, the real clip and synthetic scenes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.cli import main
from app.commands.track import (
    ABLATION_CHOICES,
    DEPTH_SEGMENT_CHOICES,
    FLOW_MEASURE_CHOICES,
    SIZE_DISTANCE_CHOICES,
)
from app.constants import SCHEMA_GT_BOX, TOPIC_COLOR, TOPIC_COLOR_INFO, TOPIC_DEPTH, TOPIC_GT_BOX
from app.eval.tracking_bench.real_registry import LABELS_ROOT
from app.generate.tracking_sequences import make_sequence
from pipelines.fast_tracking.config import (
    ABLATIONS,
    DEPTH_SEGMENTS,
    FLOW_MEASURES,
    SIZE_DISTANCES,
    TrackerConfig,
)

REAL_LABELS = LABELS_ROOT / "corsmal"


def _write_recording(path: Path, n: int = 30) -> np.ndarray:
    from app.recording.writer import RecordingWriter

    seq = make_sequence("simple", seed=5, n_frames=n)
    with RecordingWriter(path) as w:
        for f, box in zip(seq.frames, seq.gt_xywh, strict=True):
            assert f.color is not None and f.depth_m is not None and f.camera is not None
            w.write_camera_info(TOPIC_COLOR_INFO, f.t_ns, f.camera)
            w.write_compressed_image(TOPIC_COLOR, f.t_ns, f.color, quality=95)
            w.write_depth_mm(TOPIC_DEPTH, f.t_ns, f.depth_m)
            w.write_json(
                TOPIC_GT_BOX, f.t_ns, SCHEMA_GT_BOX, {"box_xywh": [float(v) for v in box], "absent": False}
            )
    return seq.gt_xywh


def test_ablation_choices_match_the_runner() -> None:
    assert tuple(ABLATION_CHOICES) == tuple(ABLATIONS)
    assert tuple(FLOW_MEASURE_CHOICES) == tuple(FLOW_MEASURES)
    assert tuple(SIZE_DISTANCE_CHOICES) == tuple(SIZE_DISTANCES)
    assert tuple(DEPTH_SEGMENT_CHOICES) == tuple(DEPTH_SEGMENTS)


def test_track_writes_boxes_stages_and_metrics(tmp_path: Path) -> None:
    rec = tmp_path / "tiny.mcap"
    gt = _write_recording(rec)
    out = tmp_path / "out"
    rc = main(["track", str(rec), "--out", str(out), "--init-box", "gt", "--matcher", "ncc",
               "--detector", "none", "--keypoints", "none"])  # fmt: skip
    assert rc == 0
    boxes = np.loadtxt(out / "boxes.txt", delimiter=",")
    assert boxes.shape == (len(gt), 4)
    m = json.loads((out / "metrics.json").read_text())
    for k in (
        "iou_mean",
        "iou_min",
        "precision",
        "ncle",
        "latency_ms_median",
    ):
        assert k in m
    # the named protocols, each saying what it counts
    assert {"ao", "sr50", "sr75", "success_curve", "counts"} <= m["got10k"].keys()
    assert {"success_auc", "precision_20px", "counts"} <= m["otb"].keys()
    assert m["paper"]["iou_mean"] == m["iou_mean"] and len(m["got10k"]["success_curve"]) == 101
    assert m["got10k"]["n_frames"] == len(gt) - 1  # frame 0 is not counted
    assert m["iou_mean"] > 0.6
    header = (out / "stages.csv").read_text().splitlines()[0].split(",")
    assert {"depth_x", "flow_w", "siamese_score", "ms_fused", "var_cx", "ee_distance_m", "flow_check"} <= set(
        header
    )


def test_track_reports_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["track", str(tmp_path / "missing.mcap"), "--out", str(tmp_path)]) == 2
    assert "no such recording" in capsys.readouterr().err
    rec = tmp_path / "tiny.mcap"
    _write_recording(rec, n=3)
    assert main(["track", str(rec), "--out", str(tmp_path / "o"), "--init-box", "1,2,3"]) == 2
    assert "x,y,w,h" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(
    ("clip", "init"), [("handover_c1", "gt"), ("handover_c2", "gt"), ("handover_c1", "detector")]
)
def test_tracker_stays_on_the_cup_in_the_real_clips(
    shared_dir: Path, models_dir: Path, tmp_path: Path, clip: str, init: str
) -> None:
    # scored against the project's labels of the clip (recordings/labels/corsmal, see its README);
    # started from the first label, or (the default) by the YOLOX detector on the first frame
    video = shared_dir / "data/corsmal" / f"{clip}.mp4"
    out = tmp_path / "real"
    start = ["--init-box", "gt", "--detector", "none"] if init == "gt" else ["--detector", "yolox"]
    rc = main(["track", str(video), "--out", str(out), *start, "--gt", str(REAL_LABELS / clip),
               "--models-dir", str(models_dir), "--keypoints", "none"])  # fmt: skip
    assert rc == 0
    first = (out / "stages.csv").read_text().splitlines()[1]
    assert ("detector" in first) == (init == "detector")
    met = json.loads((out / "metrics.json").read_text())
    assert met["iou_mean"] > 0.7 and met["precision"] > 0.6, met
    boxes = np.loadtxt(out / "boxes.txt", delimiter=",")
    gt = np.loadtxt(REAL_LABELS / clip / "groundtruth.txt", delimiter=",")
    assert len(boxes) == len(gt) == 77
    c = boxes[:, :2] + boxes[:, 2:] / 2
    # the box centre stays on the cup in every frame
    inside = (c[:, 0] > gt[:, 0]) & (c[:, 0] < gt[:, 0] + gt[:, 2])
    inside &= (c[:, 1] > gt[:, 1]) & (c[:, 1] < gt[:, 1] + gt[:, 3])
    assert inside.all(), np.flatnonzero(~inside)


def test_bench_tracking_on_synthetic_scenes(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bench-tracking", "--synthetic", "--real", "none", "--scenarios", "fast", "--seeds", "0", "--seconds", "1",
               "--matcher", "ncc", "--methods", "full,siamese only,+flow,csrt,kcf"])  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert "Table 1" in text and "Table 2" in text and "THOR-fod (ours, full)" in text and "CSRT" in text
    assert "ours / CSRT" in text
    # the ablation step of the two ours-methods run, as a paired difference with its interval
    assert "Ablation steps, paired" in text and "THOR-f -> THOR-fo" in text and "THOR-fo -> THOR-fod" in text
    assert "by object" not in text  # the built-in synthetic scenes have no object name


def test_bench_tracking_reports_saved_runs_merged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # seeds run in two processes, then one report over both: the paired steps see all the runs
    for seed in ("0", "1"):
        rc = main(["bench-tracking", "--synthetic", "--real", "none", "--scenarios", "fast", "--seeds", seed,
                   "--seconds", "0.5", "--matcher", "ncc", "--methods", "siamese only,+flow",
                   "--json", str(tmp_path / f"s{seed}.json")])  # fmt: skip
        assert rc == 0
    capsys.readouterr()
    a, b = str(tmp_path / "s0.json"), str(tmp_path / "s1.json")
    assert main(["bench-tracking", "--load", a, "--load", b]) == 0
    text = capsys.readouterr().out
    assert "4 runs of 2 methods" in text
    step = next(line for line in text.splitlines() if "THOR-f -> THOR-fo" in line)
    assert "/2 runs" in step  # paired over both files' recordings
    lat = text.split("Per-frame latency")[1]
    row = next(line for line in lat.splitlines() if line.strip().startswith("THOR-fo (+flow)"))
    assert float(row.split()[-1]) > 0  # per-frame latencies were saved with the runs
    # the same runs twice, a missing file and a file of something else are refused by name
    assert main(["bench-tracking", "--load", a, "--load", a]) == 2
    assert "is also in" in capsys.readouterr().err
    assert main(["bench-tracking", "--load", str(tmp_path / "none.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "other.json").write_text("[1, 2]")
    assert main(["bench-tracking", "--load", str(tmp_path / "other.json")]) == 2
    assert "not a bench-tracking --json file" in capsys.readouterr().err


def test_bench_tracking_compares_against_a_baseline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a change (here: the Siamese every frame instead of every 3rd) against the runs saved before it
    common = ["bench-tracking", "--synthetic", "--real", "none", "--scenarios", "fast", "--seeds", "0", "--seconds",
              "0.5", "--matcher", "ncc", "--methods", "siamese only,csrt"]  # fmt: skip
    base = str(tmp_path / "base.json")
    assert main([*common, "--json", base]) == 0
    capsys.readouterr()
    assert main([*common, "--siamese-period", "1", "--baseline", base]) == 0
    text = capsys.readouterr().out.split("Against the baseline")[1].split("Targets:")[0]
    siamese = [line for line in text.splitlines() if "THOR-f (siamese only)" in line]
    assert [line.split()[3] for line in siamese] == ["all", "fast"]
    assert "/1 runs" in siamese[0] and "too few to resolve" in siamese[0]
    assert float(siamese[0].split()[4]) != 0.0  # the Siamese on every frame gives other boxes
    assert "CSRT" in text and "unchanged on all 1 runs" in text
    # a missing baseline is refused by name before anything runs
    assert main([*common, "--baseline", str(tmp_path / "none.json")]) == 2
    assert "no such file" in capsys.readouterr().err


def _spy_tracker_configs(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The ``TrackerConfig`` of every ``FastTracker`` made from now on, in order (the tracker still runs)."""
    import pipelines.fast_tracking.runner as runner

    configs: list[Any] = []
    real_init = runner.FastTracker.__init__

    def spy(self: runner.FastTracker, config: TrackerConfig = TrackerConfig(), **kw: Any) -> None:
        configs.append(config)
        real_init(self, config, **kw)

    monkeypatch.setattr(runner.FastTracker, "__init__", spy)
    return configs


def test_bench_tracking_runs_ours_with_the_depth_segment_asked_for(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--depth-segment best`` runs ours with the paper's single segment, the default with the parts
    merge: one bench command per version, compared with ``--baseline``, without a second checkout."""
    configs = _spy_tracker_configs(monkeypatch)
    common = ["bench-tracking", "--synthetic", "--real", "none", "--scenarios", "fast", "--seeds", "0", "--seconds",
              "0.3", "--matcher", "ncc", "--methods", "full"]  # fmt: skip
    base = str(tmp_path / "best.json")
    assert main([*common, "--depth-segment", "best", "--json", base]) == 0
    assert main([*common, "--baseline", base]) == 0
    assert [c.depth_segment for c in configs] == ["best", "parts"]
    assert "THOR-fod (ours, full)" in capsys.readouterr().out.split("Against the baseline")[1]
    with pytest.raises(SystemExit):  # argparse refuses an unknown choice by name
        main([*common, "--depth-segment", "nope"])
    assert "invalid choice: 'nope'" in capsys.readouterr().err


def test_bench_tracking_sets_any_tracker_field_and_says_so_against_a_baseline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--set NAME=VALUE`` reaches every one of ours' trackers, typed by the field; it is saved with
    each run, and ``--baseline`` says when the two ran with different settings. Wrong ones fail first."""
    configs = _spy_tracker_configs(monkeypatch)
    common = ["bench-tracking", "--synthetic", "--real", "none", "--scenarios", "fast", "--seeds", "0", "--seconds",
              "0.3", "--matcher", "ncc", "--methods", "full,compensated"]  # fmt: skip
    base = str(tmp_path / "base.json")
    assert main([*common, "--json", base]) == 0
    new = str(tmp_path / "new.json")
    sets = ["--set", "thor_iou_threshold=0.85", "--set", "siamese_std=0.04,0.1", "--set", "reanchor_after=0"]
    assert main([*common, *sets, "--json", new, "--baseline", base]) == 0
    assert len(configs) == 4
    assert all(c.thor_iou_threshold == 0.5 and c.siamese_std == (0.05, 0.08) for c in configs[:2])
    for c in configs[2:]:
        assert (c.thor_iou_threshold, c.siamese_std, c.reanchor_after) == (0.85, (0.04, 0.1), 0)
    assert {c.ablation for c in configs[2:]} == {"full", "compensated"}  # each method keeps its own
    runs = json.loads(Path(new).read_text())["runs"]
    assert runs[0]["config"] == {"thor_iou_threshold": 0.85, "siamese_std": [0.04, 0.1], "reanchor_after": 0}
    assert "config" not in json.loads(Path(base).read_text())["runs"][0]
    out = capsys.readouterr().out.split("Against the baseline")[1]
    assert (
        "ours ran with reanchor_after=0, siamese_std=[0.04, 0.1], thor_iou_threshold=0.85; the baseline with defaults"
        in out
    )
    n = len(configs)
    for bad, says in [
        ("thor_iou=0.8", "TrackerConfig has no such field (did you mean thor_iou_threshold"),
        ("stm_size=two", "--set stm_size=two: not an int"),
        ("ablation=simple", "--set ablation: set by this command; use --methods"),
        ("matcher_options=1", "cannot be set from the command line"),
        ("flow_motion=affine", "unknown flow_motion 'affine'; valid: similarity, homography, median"),
    ]:
        assert main([*common, "--set", bad]) == 2
        assert says in capsys.readouterr().err
    assert len(configs) == n  # nothing ran


def test_track_sets_any_tracker_field_and_records_the_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    configs = _spy_tracker_configs(monkeypatch)
    rec = tmp_path / "tiny.mcap"
    _write_recording(rec, n=4)
    out = tmp_path / "out"
    rc = main(["track", str(rec), "--out", str(out), "--init-box", "gt", "--matcher", "ncc", "--detector", "none",
               "--keypoints", "none", "--ablation", "simple", "--set", "box_in_image=off", "--set",
               "flow_std=0.03,0.1", "--set", "ablation=compensated"])  # fmt: skip
    assert rc == 0
    (cfg,) = configs
    assert (cfg.box_in_image, cfg.flow_std, cfg.ablation) == (False, (0.03, 0.1), "compensated")  # --set last
    saved = json.loads((out / "metrics.json").read_text())["config"]
    assert saved["box_in_image"] is False and saved["flow_std"] == [0.03, 0.1] and saved["matcher"] == "ncc"
    assert main(["track", str(rec), "--out", str(out), "--set", "nope=1"]) == 2
    assert "TrackerConfig has no such field" in capsys.readouterr().err


def test_bench_tracking_scores_every_box_by_its_part_in_the_image(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A peer's box that hangs off the top of the image is scored by its part inside it, as the truth
    is; ``--raw-boxes`` scores it whole and runs ours with its whole box too. Each saved run says which."""
    import app.eval.tracking_bench.methods as bench

    def tall_peer(seq: Any, name: str, models_dir: Any) -> tuple[np.ndarray, list[float]]:
        g = np.asarray(seq.gt, dtype=np.float64)
        h = seq.frames[0].color.shape[0]
        # from a full image height above the image down to the object's bottom edge
        return np.stack([g[:, 0], np.full(len(g), -h), g[:, 2], g[:, 1] + g[:, 3] + h], axis=1), [1.0]

    monkeypatch.setattr(bench, "run_peer", tall_peer)
    configs = _spy_tracker_configs(monkeypatch)
    common = ["bench-tracking", "--synthetic", "--real", "none", "--scenarios", "fast", "--seeds", "0", "--seconds",
              "0.3", "--matcher", "ncc", "--methods", "full,kcf"]  # fmt: skip
    runs = {}
    for raw in (False, True):
        out = tmp_path / f"raw{raw}.json"
        assert main([*common, "--json", str(out), *(["--raw-boxes"] if raw else [])]) == 0
        runs[raw] = {r["method"]: r for r in json.loads(out.read_text())["runs"]}
    assert [c.box_in_image for c in configs] == [True, False]
    assert {r["boxes"] for r in runs[False].values()} == {"in_image"}
    assert {r["boxes"] for r in runs[True].values()} == {"raw"}
    kcf_part, kcf_whole = runs[False]["KCF"]["metrics"], runs[True]["KCF"]["metrics"]
    assert kcf_part["iou_mean"] > kcf_whole["iou_mean"] + 0.1, (kcf_part, kcf_whole)
    capsys.readouterr()
    assert (
        main(
            [
                "bench-tracking",
                "--load",
                str(tmp_path / "rawFalse.json"),
                "--baseline",
                str(tmp_path / "rawTrue.json"),
            ]
        )
        == 0
    )
    assert "the boxes are scored differently: this run in_image, the baseline raw" in capsys.readouterr().out


def test_bench_tracking_sweeps_the_siamese_delay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--siamese-period 1,4`` runs ours at each period (the peers once), prints the delay sweep and
    Tables 1-2 at the first period; the saved runs carry their period and load back the same way."""
    common = ["bench-tracking", "--synthetic", "--real", "none", "--scenarios", "fast", "--seeds", "0", "--seconds",
              "0.5", "--matcher", "ncc", "--methods", "compensated,simple kf,kcf"]  # fmt: skip
    out = str(tmp_path / "sweep.json")
    assert main([*common, "--siamese-period", "1,4", "--json", out]) == 0
    text = capsys.readouterr().out
    assert "compensated (no adaptation) @4" in text and "KCF @" not in text
    assert "ours with the Siamese every 1 frames, 1 late" in text
    sweep = text.split("Siamese delay sweep")[1].split("Targets:")[0]
    rows = {line.split()[0]: line for line in sweep.splitlines()[2:] if line.strip()[:1].isdigit()}
    assert set(rows) == {"1", "4"}
    assert "fast " in rows["4"] and "[" in rows["4"]  # simple -> compensated, paired, at that period
    runs = json.loads(Path(out).read_text())["runs"]
    assert sorted((r["method"], r.get("siamese_period")) for r in runs) == [
        ("KCF", None),
        ("compensated (no adaptation)", 1),
        ("compensated (no adaptation)", 4),
        ("simple KF", 1),
        ("simple KF", 4),
    ]
    # loaded back: the same sweep; the tables at the period asked for
    assert main(["bench-tracking", "--load", out, "--siamese-period", "4"]) == 0
    loaded = capsys.readouterr().out
    assert loaded.split("Siamese delay sweep")[1].split("Targets:")[0] == sweep
    assert "ours with the Siamese every 4 frames, 4 late" in loaded
    for bad in ("0", "3,x", ""):
        assert main([*common, "--siamese-period", bad]) == 2
        assert "--siamese-period" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_tracking_takes_the_labelled_real_clips(
    shared_dir: Path, models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    real = shared_dir / "data/corsmal"
    rc = main(["bench-tracking", "--real", str(shared_dir / "data"), "--clips", "corsmal", "--max-frames", "20",
               "--models-dir", str(models_dir)])  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert (
        "handover_c1 (corsmal, 20 frames, 1280x720;" in text and "handover_c2 (corsmal, 20 frames, " in text
    )
    row = next(line for line in text.splitlines() if line.split()[:2] == ["handover_c1", "ours"])
    assert float(row.split("IoU ")[1].split()[0]) > 0.7  # scored against the project's labels
    # any other labelled recording or video joins with --extra, its labels by path
    video = real / "handover_c1.mp4"
    rc = main(["bench-tracking", "--scenarios", "", "--real", "none", "--extra", f"{video}={REAL_LABELS / 'handover_c1'}",
               "--max-frames", "10", "--models-dir", str(models_dir), "--methods", "full"])  # fmt: skip
    assert rc == 0 and "handover_c1 (real, 10 frames, " in capsys.readouterr().out
    assert (
        main(
            ["bench-tracking", "--scenarios", "", "--real", "none", "--extra", f"{video}={tmp_path / 'none'}"]
        )
        == 2
    )
    assert "no groundtruth.txt" in capsys.readouterr().err


def test_bench_tracking_generates_approaches_with_a_plain_object(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.generate.scenes.approach import APPROACH_VERSION
    from app.recording import Recording

    # a recording cached by an earlier generator version is not reused (it would be another recording)
    stale = tmp_path / f"approach_simple_s0_0.3s_cup_v{APPROACH_VERSION - 1}.mcap"
    stale.write_bytes(b"not an mcap")
    rc = main(["bench-tracking", "--scenarios", "simple", "--seeds", "0", "--seconds", "0.3", "--object", "cup",
               "--real", "none", "--cache", str(tmp_path), "--matcher", "ncc", "--methods", "full",
               "--json", str(tmp_path / "runs.json")])  # fmt: skip
    assert rc == 0
    (rec,) = tmp_path.glob(f"approach_simple_s0_0.3s_cup_v{APPROACH_VERSION}.mcap")
    with Recording.open(rec) as r:
        assert r.metadata["handover_studio.scenario"]["object"] == "cup"
    text = capsys.readouterr().out
    assert f"approach_simple_s0_0.3s_cup_v{APPROACH_VERSION} (simple" in text
    # each run names the recording's object, and the report has a column per object
    (run,) = json.loads((tmp_path / "runs.json").read_text())["runs"]
    assert run["object"] == "cup"
    table = text.split("Mean IoU (%) by object")[1].splitlines()
    assert table[1].split() == ["method", "cup"]
    assert table[2].split()[:5] == [
        "THOR-fod",
        "(ours,",
        "full)",
        f"{100 * run['metrics']['iou_mean']:.1f}",
        "(1)",
    ]
    assert "ours' worst run per scenario: simple cup" in text
    assert stale.read_bytes() == b"not an mcap"
    # the cache is tagged, so the dashboard's recording list leaves it out
    from app.cache_dir import is_cache_dir

    assert is_cache_dir(tmp_path)
    # the approach state is scored against the generator's object pose, frame by frame
    assert run["approach_frames"] == 9 and 0.0 <= run["approach_agreement"] <= 1.0
    line = text.split("against the state of the true object position:")[1].splitlines()[1]
    assert line.split()[:4] == ["THOR-fod", "(ours,", "full)", f"{100 * run['approach_agreement']:.1f}"]


def test_true_distances_need_the_object_pose_in_the_camera_frame() -> None:
    from app.eval.tracking_bench.data import Sequence_, true_distances
    from pipelines.common.types import CameraModel, Frame

    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    cam = CameraModel(320, 240, K, frame_id="cam_optical")

    def seq(poses: list, absent: list[bool]) -> Sequence_:
        frames = [
            Frame(i, i, camera=cam, extras={} if g is None else {"gt_object": g}) for i, g in enumerate(poses)
        ]
        return Sequence_("s", "simple", frames, np.zeros((len(frames), 4)), np.array(absent))

    pose = {"frame_id": "cam_optical", "position_m": [0.0, 0.3, 1.0]}
    d = true_distances(seq([pose, pose], [False, True]), (0.0, 0.3, 0.2))
    assert d is not None and d[0] is not None and abs(d[0] - 0.8) < 1e-9
    assert d[1] is None  # an absent object has no distance
    assert true_distances(seq([pose, None], [False, False]), (0.0, 0.0, 0.0)) is None  # a frame without it
    other = {**pose, "frame_id": "world"}  # not in the camera's frame: not scored
    assert true_distances(seq([other], [False]), (0.0, 0.0, 0.0)) is None
