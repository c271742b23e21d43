"""The learned weighing of each Siamese result (pipelines/fast_tracking/siamese_quality.py): its features,
its fit, its saved form and its place in the tracker."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.generate.tracking_sequences import make_sequence
from pipelines.common.errors import HandoverStudioError
from pipelines.fast_tracking.config import TrackerConfig
from pipelines.fast_tracking.runner import FastTracker
from pipelines.fast_tracking.siamese_quality import (
    DEFAULT_MODEL_PATH,
    FEATURES,
    Logistic,
    QualityModel,
    box_errors,
    evidence,
    fit,
    fit_model,
    load,
)


def test_evidence_measures_the_siamese_box_against_the_filters() -> None:
    hint = np.array([100.0, 100, 40, 40])
    box = np.array([120.0, 100, 40, 20])  # half a side right, half as tall
    x = dict(zip(FEATURES, evidence(box, hint, (0.1, -0.2), 0.999, 80.0), strict=True))
    assert x["margin_position"] == 0.1 and x["margin_size"] == -0.2
    assert x["shift"] == pytest.approx(math.hypot(20, -10) / 40)
    assert x["log_area"] == pytest.approx(math.log(0.5)) and x["abs_log_area"] == pytest.approx(math.log(2))
    assert x["log_aspect"] == pytest.approx(math.log(2))
    assert x["iou"] == pytest.approx(400 / (1600 + 800 - 400))
    assert x["speed"] == pytest.approx(2.0) and x["score_gap"] == pytest.approx(3.0)
    assert evidence(box, hint, (0, 0), 1.0, 0.0)[-1] == 6.0  # a score of 1 is clipped, not infinite


def test_box_errors_are_in_the_truths_sides_and_log_sizes() -> None:
    c, s = box_errors(np.array([10.0, 0, 20, 20]), np.array([0.0, 0, 20, 20]))
    assert c == pytest.approx(0.5) and s == 0.0
    c, s = box_errors(np.array([0.0, 0, 40, 10]), np.array([10.0, -5, 20, 20]))
    assert c == pytest.approx(0.0) and s == pytest.approx(2 * math.log(2))


def test_fit_recovers_a_rule_and_weights_the_choices_that_matter() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(400, len(FEATURES)))
    y = (X[:, 0] - 2 * X[:, 7] > 0).astype(float)
    m = fit(X, y, l2=0.1)
    assert np.mean((np.array([m.logit(x) for x in X]) > 0) == (y > 0)) > 0.95
    assert m.weights[0] > 0 > m.weights[7] and abs(m.weights[3]) < abs(m.weights[0]) / 4
    # the same labels, but only the examples where feature 3 decides carry weight
    y3 = (X[:, 3] > 0).astype(float)
    w = np.where(np.abs(X[:, 3]) > 1.0, 1.0, 1e-3)
    m3 = fit(X, y3, w, l2=0.1)
    assert m3.weights[3] > 0 and np.argmax(np.abs(m3.weights)) == 3
    with pytest.raises(HandoverStudioError, match="no examples"):
        fit(np.zeros((0, 3)), np.zeros(0))


def test_fit_model_labels_the_nearer_box_for_centre_and_size_apart() -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(300, len(FEATURES)))
    ef = np.ones((300, 2))
    es = np.stack(
        [1 - np.sign(X[:, 0]) * 0.5, 1 + np.sign(X[:, 1]) * 0.5], axis=1
    )  # centre: x0>0; size: x1<0
    m = fit_model(X, es, ef, trained_on=("a", "b"))
    assert m.position.weights[0] > 0 and m.size.weights[1] < 0
    gp, gs, sizes = m.factors(np.where(np.arange(len(FEATURES)) == 0, 3.0, 0.0))
    assert 0.25 <= gp < 1.0 and m.trained_on == ("a", "b")


def test_a_model_of_zeros_leaves_r_alone_and_factors_are_bounded() -> None:
    assert QualityModel.zero().factors(np.ones(len(FEATURES))) == (1.0, 1.0, False)
    big = Logistic(np.zeros(len(FEATURES)), 50.0, np.zeros(len(FEATURES)), np.ones(len(FEATURES)))
    gp, gs, sizes = QualityModel(big, big).factors(np.zeros(len(FEATURES)))
    assert gp == gs == 0.25 and sizes
    small = Logistic(np.zeros(len(FEATURES)), -50.0, np.zeros(len(FEATURES)), np.ones(len(FEATURES)))
    assert QualityModel(small, small).factors(np.zeros(len(FEATURES))) == (4.0, 4.0, False)


def test_save_and_load_round_trip_and_the_shipped_model_loads(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    X = rng.normal(size=(100, len(FEATURES)))
    m = fit_model(X, rng.random((100, 2)), rng.random((100, 2)), trained_on=("clip",))
    m.save(tmp_path / "m.json")
    back = load(tmp_path / "m.json")
    np.testing.assert_allclose(back.position.weights, m.position.weights)
    assert back.size.bias == pytest.approx(m.size.bias) and back.trained_on == ("clip",)
    x = X[0]
    assert back.factors(x) == pytest.approx(m.factors(x))
    shipped = load("default")
    assert len(shipped.trained_on) >= 18 and load(DEFAULT_MODEL_PATH).trained_on == shipped.trained_on


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("{not json", "not JSON"),
        (json.dumps({"features": ["x"]}), "features are not"),
        (
            json.dumps({"features": list(FEATURES), "position": {"weights": [1]}}),
            "'position' model is malformed",
        ),
        (
            json.dumps(
                {
                    "features": list(FEATURES),
                    "position": {"weights": [0] * 10, "bias": 0, "mean": [0] * 10, "std": [0] * 10},
                }
            ),
            "'position' model is malformed",
        ),
    ],
)
def test_a_bad_model_file_is_one_line_naming_it(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(HandoverStudioError, match=needle) as e:
        load(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(HandoverStudioError, match="cannot read"):
        load(tmp_path / "missing.json")
    with pytest.raises(HandoverStudioError, match="bad.json"):
        FastTracker(TrackerConfig(matcher="ncc", siamese_quality=str(p), detector=None, keypoints=None))


def _boxes(cfg: TrackerConfig, seq) -> tuple[np.ndarray, list[dict]]:  # type: ignore[no-untyped-def]
    tracker = FastTracker(cfg)
    try:
        tracker.reset(tuple(seq.gt_xywh[0]))
        res = [tracker.step(f) for f in seq.frames]
    finally:
        tracker.close()
    boxes = np.array([r.box_xywh for r in res])
    return boxes, [r.extras["siamese_evidence"] for r in res if "siamese_evidence" in r.extras]


def test_the_tracker_with_a_zero_model_is_the_tracker_without_one(tmp_path: Path) -> None:
    seq = make_sequence("occlusion", seed=2, n_frames=45)
    base = dict(matcher="ncc", siamese_mode="lockstep", detector=None, keypoints=None, hands=None)
    plain, none = _boxes(TrackerConfig(**base, siamese_quality=""), seq)  # type: ignore[arg-type]
    assert none == []  # without a model or the verification, no evidence is computed
    assert TrackerConfig().siamese_quality == "default"  # the shipped model is the default
    QualityModel.zero().save(tmp_path / "zero.json")
    zero, ev = _boxes(TrackerConfig(**base, siamese_quality=str(tmp_path / "zero.json")), seq)  # type: ignore[arg-type]
    np.testing.assert_array_equal(zero, plain)
    assert len(ev) >= 10 and all(e["x"].shape == (len(FEATURES),) and e["step"] >= 1 for e in ev)
    # a model that trusts every Siamese box fully moves the filter
    n = len(FEATURES)
    trust = Logistic(np.zeros(n), 50.0, np.zeros(n), np.ones(n))
    QualityModel(trust, trust).save(tmp_path / "trust.json")
    trusting, _ = _boxes(TrackerConfig(**base, siamese_quality=str(tmp_path / "trust.json")), seq)  # type: ignore[arg-type]
    assert not np.allclose(trusting, plain)


def test_the_experiment_refuses_bad_input_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.eval.siamese_quality import main

    assert main(["loco", "--examples", str(tmp_path)]) == 2
    assert main(["collect", "--out", str(tmp_path), "--set", "nope=1"]) == 2
    assert main(["collect", "--out", str(tmp_path), "--set", "siamese_period=three"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert (
        len(err) == 3 and "no examples" in err[0] and "nope=1" in err[1] and "not a Python literal" in err[2]
    )


@pytest.mark.shared
def test_collect_without_a_model_is_the_benchs_run_without_one_and_loco_holds_each_clip_out(
    models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.eval.siamese_quality import _clips, main
    from app.eval.tracking_bench.real_registry import load_clip
    from app.eval.tracking_bench.real_run import run_clip

    r0 = tmp_path / "r0"
    assert main(["collect", "--out", str(r0), "--clips", "handover_c1,handover_c2"]) == 0
    clip = _clips("handover_c1")[0]
    seq = load_clip(clip, tmp_path, None)
    bench = run_clip(clip, seq, models_dir, {"siamese_quality": ""}, methods=("ours",))  # the weighing off
    got = json.loads((r0 / "handover_c1.json").read_text())
    assert got["iou_mean"] == pytest.approx(bench["methods"]["ours"]["iou_mean"], abs=1e-12)
    z = np.load(r0 / "handover_c1.npz")
    assert z["X"].shape == (got["examples"], len(FEATURES)) and got["examples"] >= 10
    assert z["es"].shape == z["ef"].shape == (got["examples"], 2) and np.all(np.diff(z["frame"]) == 3)
    capsys.readouterr()
    assert main(["loco", "--examples", str(r0), "--clips", "handover_c1,handover_c2"]) == 0
    out = capsys.readouterr().out
    assert "| handover_c1 | " in out and "| **mean over 2** |" in out
    assert load(r0 / "loco_models" / "handover_c1.json").trained_on == ("handover_c2",)
    assert main(["fit", "--examples", str(r0), "--out", str(tmp_path / "m.json")]) == 0
    assert load(tmp_path / "m.json").trained_on == ("handover_c1", "handover_c2")
