"""The real benchmark of ``bench-tracking --real``: its registry of labelled real sequences, its targets
on constructed figures, and one real clip, truncated, end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.eval.tracking_bench.real_registry import LABELS_ROOT, REAL_SETS, find_real_clips, select_clips
from app.eval.tracking_bench.real_report import clip_verdict, lead_on_best, mean_scores, overall_verdicts
from pipelines.common.errors import HandoverStudioError

NAN = float("nan")


def _labels(folder: Path) -> None:
    folder.mkdir(parents=True)
    (folder / "groundtruth.txt").write_text("10,10,20,20\n")


def _tree(tmp_path: Path) -> tuple[Path, Path]:
    """A labels root and a data root holding one sequence of each kind, and a labelled clip with no video."""
    labels, data = tmp_path / "labels", tmp_path / "data"
    for s, clip in (("corsmal", "c1"), ("corsmal_benchmark", "b2"), ("corsmal_benchmark", "b1")):
        _labels(labels / s / clip)
        (data / s).mkdir(parents=True, exist_ok=True)
        (data / s / f"{clip}.mp4").write_bytes(b"")
    _labels(labels / "corsmal_benchmark" / "no_video")
    (labels / "corsmal_benchmark" / "README.md").write_text("not a clip")
    _labels(labels / "rgbd_mug")
    (data / "rgbd_mug").mkdir()
    (data / "otb_coke").mkdir()
    (data / "otb_coke" / "groundtruth_rect.txt").write_text("1,2,3,4\n")
    return labels, data


def test_the_registry_finds_every_labelled_sequence_whose_data_is_there(tmp_path: Path) -> None:
    labels, data = _tree(tmp_path)
    clips = find_real_clips(data, labels)
    assert [(c.name, c.set, c.kind) for c in clips] == [
        ("c1", "corsmal", "videos"),
        ("b1", "corsmal_benchmark", "videos"),  # sorted within a set, sets in REAL_SETS' order
        ("b2", "corsmal_benchmark", "videos"),
        ("rgbd_mug", "rgbd_mug", "rgbd"),
        ("otb_coke", "otb_coke", "images"),  # OTB's own truth: no labels folder
    ]
    assert clips[1].source == data / "corsmal_benchmark" / "b1.mp4"
    assert clips[1].labels == labels / "corsmal_benchmark" / "b1"
    assert clips[3].source == data / "rgbd_mug" and clips[4].labels is None
    # the mug without its labels yet, and a missing data root, leave them out
    (labels / "rgbd_mug" / "groundtruth.txt").unlink()
    assert "rgbd_mug" not in [c.name for c in find_real_clips(data, labels)]
    assert find_real_clips(tmp_path / "missing", labels) == []


def test_clips_are_selected_by_clip_or_set_and_a_wrong_name_is_refused(tmp_path: Path) -> None:
    clips = find_real_clips(*reversed(_tree(tmp_path)))
    assert select_clips(clips, ()) == clips
    assert [c.name for c in select_clips(clips, ("otb_coke", "corsmal_benchmark"))] == [
        "b1",
        "b2",
        "otb_coke",
    ]
    with pytest.raises(
        HandoverStudioError, match=r"--clips nope: no such real clip or set; there are: c1, b1"
    ):
        select_clips(clips, ("c1", "nope"))


def test_the_projects_labels_are_all_in_the_registry(shared_dir: Path) -> None:
    """Every labels folder of a real set is one sequence the bench runs (its data is in ../shared)."""
    clips = {(c.set, c.name) for c in find_real_clips(shared_dir / "data")}
    for s in REAL_SETS:
        if s.kind == "videos":
            want = {
                (s.name, p.name)
                for p in (LABELS_ROOT / s.name).glob("*")
                if (p / "groundtruth.txt").is_file()
            }
            assert want and want <= clips, s.name
    assert ("rgbd_mug", "rgbd_mug") in clips and ("otb_coke", "otb_coke") in clips


def test_a_clips_targets_against_the_best_peer_at_each_figure() -> None:
    peers = {"CSRT": (0.70, 0.30), "KCF": (0.60, 0.50), "NanoTrack": (0.75, 0.20)}
    ok = clip_verdict({"ours": (0.76, 0.46), **peers, "ours default start": (0.72, 0.0)})
    # the best mean and the best min are two peers' (NanoTrack's mean, KCF's min)
    assert ok.best_mean == ("NanoTrack", 0.75) and ok.best_min == ("KCF", 0.50)
    assert ok.vs_peers and ok.default_start  # min 0.46 >= 0.50 - 0.05; default start 0.04 below
    low_min = clip_verdict({"ours": (0.80, 0.44), **peers, "ours default start": (0.80, 0.0)})
    assert not low_min.vs_peers  # a better mean does not make up for the min 0.06 under KCF's
    low_mean = clip_verdict({"ours": (0.74, 0.60), **peers, "ours default start": (0.74, 0.0)})
    assert not low_mean.vs_peers
    late = clip_verdict({"ours": (0.80, 0.60), **peers, "ours default start": (0.74, 0.9)})
    assert late.vs_peers and not late.default_start  # 0.06 below the given-box start
    better = clip_verdict({"ours": (0.80, 0.60), **peers, "ours default start": (0.95, 0.9)})
    assert better.default_start  # one-sided: a better default start passes
    assert not clip_verdict({"ours": (NAN, NAN), **peers, "ours default start": (0.8, 0.8)}).vs_peers
    assert not clip_verdict({"ours": (0.80, 0.60), **peers}).default_start  # not run: not met


def test_the_targets_over_all_clips() -> None:
    a = {"ours": (0.90, 0.50), "CSRT": (0.80, 0.40), "KCF": (0.70, 0.10), "NanoTrack": (0.85, 0.30),
         "ours default start": (0.88, 0.40)}  # fmt: skip
    b = {"ours": (0.70, 0.30), "CSRT": (0.60, 0.20), "KCF": (0.65, 0.30), "NanoTrack": (0.50, 0.10),
         "ours default start": (0.69, 0.30)}  # fmt: skip
    mean = mean_scores([a, b])
    assert mean["ours"] == pytest.approx((0.80, 0.40)) and mean["CSRT"] == pytest.approx((0.70, 0.30))
    (per_clip, ok), (over_all, ok_mean), (default, ok_default) = overall_verdicts({"a": a, "b": b})
    assert ok and "2 of 2 clips" in per_clip
    # ours 0.80 against the best peer over the clips, CSRT 0.70 (NanoTrack 0.675, KCF 0.675), + 0.03
    assert ok_mean and "ours' mean IoU 0.800 >= the best peer's (CSRT 0.700) + 0.03" in over_all
    assert ok_default and "over all: 0.785 against 0.800" in default
    # ours 0.02 above the best peer over the clips: the mean target misses; one clip loses to a peer
    b2 = {**b, "ours": (0.49, 0.30), "ours default start": (0.49, 0.30)}
    (per_clip, ok), (over_all, ok_mean), _ = overall_verdicts({"a": a, "b": b2})
    assert not ok and "1 of 2 clips (not on b)" in per_clip
    assert not ok_mean
    assert [v[1] for v in overall_verdicts({})] == [False, False, False]  # nothing measured: nothing met


def test_ours_lead_on_the_best_peer_is_paired_by_clip() -> None:
    clips = {
        n: {"ours": (o, 0.0), "CSRT": (c, 0.0), "NanoTrack": (k, 0.0)}
        for n, o, c, k in (("a", 0.9, 0.8, 0.7), ("b", 0.6, 0.7, 0.5), ("c", 0.8, 0.75, 0.6))
    }
    best, lead = lead_on_best(clips)
    assert best == "CSRT"  # the highest mean over the clips, 0.75
    assert lead.mean == pytest.approx(0.05 / 3) and lead.n == 3 and lead.wins == 2
    assert lead.lo < 0 < lead.hi  # one clip lost by 0.1: three clips do not resolve the lead
    same = {n: {**s, "ours": (s["CSRT"][0] + 0.05, 0.0)} for n, s in clips.items()}
    assert lead_on_best(same)[1].lo == pytest.approx(0.05) == lead_on_best(same)[1].hi


def _real_args(shared_dir: Path, models_dir: Path, cache: Path, clip: str, frames: int) -> list[str]:
    """``bench-tracking --real`` on one clip's first ``frames`` frames, the clips imported into ``cache``."""
    return [
        "bench-tracking",
        "--real",
        str(shared_dir / "data"),
        "--models-dir",
        str(models_dir),
        "--clips",
        clip,
        "--max-frames",
        str(frames),
        "--cache",
        str(cache),
    ]


def test_the_real_benchmark_on_one_real_clip(
    shared_dir: Path, models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--real`` alone runs only the real benchmark; the five methods on one real clip's first frames,
    the table, the targets, and the same table from the saved runs."""
    out = tmp_path / "real.json"
    common = ["bench-tracking", "--real", str(shared_dir / "data"), "--models-dir", str(models_dir)]
    assert main([*common, "--clips", "nope"]) == 2  # refused before anything runs, naming the clips there are
    assert (
        "--clips nope: no such real clip or set; there are: handover_c1, handover_c2"
        in capsys.readouterr().err
    )
    rc = main([*_real_args(shared_dir, models_dir, tmp_path, "handover_c2", 12), "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "Table 1" not in text  # no generated recording
    assert "handover_c2 (corsmal, 12 frames, 1280x720; scored from frame 1" in text
    saved = json.loads(out.read_text())
    assert saved["runs"] == []
    (clip,) = saved["real"]
    assert (clip["clip"], clip["set"], clip["frames"], clip["scored"]) == ("handover_c2", "corsmal", 12, 11)
    assert set(clip["methods"]) == {"ours", "CSRT", "KCF", "NanoTrack", "ours default start"}
    ours = clip["methods"]["ours"]
    assert ours["iou_mean"] > 0.7 and ours["n_frames"] == 11  # scored against the project's labels
    table = text.split("Real sequences:")[1]
    row = next(line for line in table.splitlines() if line.strip().startswith("handover_c2"))
    assert f"{ours['iou_mean']:.3f}/{ours['iou_min']:.3f}" in row
    assert "mean over 1 clips" in table and table.count(": met") + table.count(": MISSED") == 3
    assert main(["bench-tracking", "--load", str(out)]) == 0
    loaded = capsys.readouterr().out
    assert (
        loaded.split("Real sequences:")[1].split("bench-tracking took")[0]
        == table.split("bench-tracking took")[0]
    )


def test_methods_limits_the_real_run_and_the_targets_are_not_judged(
    shared_dir: Path, models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--methods kcf`` runs KCF alone on the real clips; the table shows the others as not run and the
    targets, which need every method, are not judged rather than failed."""
    from app.eval.tracking_bench.real_run import REAL_METHODS, selected_real_methods

    assert selected_real_methods(()) == REAL_METHODS
    assert selected_real_methods(("default start",)) == ("ours default start",)
    assert selected_real_methods(("ours",)) == ("ours", "ours default start")
    out = tmp_path / "real.json"
    args = _real_args(shared_dir, models_dir, tmp_path, "handover_c2", 6)
    rc = main([*args, "--methods", "kcf", "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    (clip,) = json.loads(out.read_text())["real"]
    assert set(clip["methods"]) == {"KCF"}
    assert "not judged: the targets need every method, and ours, CSRT, NanoTrack, ours default start" in text
    assert ": met" not in text and ": MISSED" not in text


def test_phases_run_ours_at_each_and_a_clips_figure_is_their_mean(
    shared_dir: Path, models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--phases 0,1,2`` runs ours at each phase of its Siamese's schedule: the clip's figure is the mean
    of the three runs, each the same as a run at that phase alone (``--set siamese_phase`` is refused:
    the option sets it); the peers run once."""
    common = _real_args(shared_dir, models_dir, tmp_path, "handover_c1", 30)
    assert main([*common, "--set", "siamese_phase=1"]) == 2
    assert "--set siamese_phase: set by this command; use --phases" in capsys.readouterr().err
    assert main([*common, "--phases", "0,-1"]) == 2
    assert "--phases '0,-1'" in capsys.readouterr().err
    assert (
        main([*common, "--methods", "ours,kcf", "--phases", "0,1,2", "--json", str(tmp_path / "p.json")]) == 0
    )
    text = capsys.readouterr().out
    (clip,) = json.loads((tmp_path / "p.json").read_text())["real"]
    ours = clip["methods"]["ours"]
    per_phase = ours["phase_iou_means"]
    assert (
        clip["phases"] == [0, 1, 2]
        and len(per_phase) == 3
        and "phase_iou_means" not in clip["methods"]["KCF"]
    )
    assert ours["iou_mean"] == pytest.approx(sum(per_phase) / 3)
    assert len(clip["methods"]["ours default start"]["phase_iou_means"]) == 3
    assert "at Siamese phases 0,1,2: each clip's figure is the mean over them" in text
    from app.eval.tracking_bench.real_registry import find_real_clips, load_clip, select_clips
    from app.eval.tracking_bench.real_run import run_clip

    (real,) = select_clips(find_real_clips(shared_dir / "data"), ("handover_c1",))
    seq = load_clip(real, tmp_path, 30)
    for k, v in enumerate(per_phase):
        alone = run_clip(real, seq, models_dir, {"siamese_phase": k}, methods=("ours",))
        assert alone["methods"]["ours"]["iou_mean"] == pytest.approx(v, abs=1e-12)


def test_the_models_are_found_beside_the_default_data_root_without_real_clips(
    shared_dir: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """``--real none`` (generated recordings only) still finds ``../shared/models`` beside the repository,
    from any folder; a real data root with ``models/`` beside it comes first, and the option before all."""
    from app.commands.bench_tracking import models_dir
    from pipelines.common.detectors import SHARED_MODELS

    monkeypatch.delenv("HANDOVER_STUDIO_MODELS", raising=False)
    monkeypatch.chdir(tmp_path)
    assert models_dir(None, None) == SHARED_MODELS
    assert SHARED_MODELS.resolve() == (shared_dir / "models").resolve()
    (tmp_path / "root" / "data").mkdir(parents=True)
    (tmp_path / "root" / "models").mkdir()
    assert models_dir(None, tmp_path / "root" / "data") == tmp_path / "root" / "models"
    assert models_dir("given", tmp_path / "root" / "data") == Path("given")
