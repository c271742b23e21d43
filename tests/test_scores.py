"""Subjective scores: the paper's arithmetic, storage, and the Table II / Fig. 5 summary on known scores."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import pytest

from app.constants import META_SCENARIO
from app.labels.boxes import LabelError
from app.labels.scores import (
    TrialScore,
    attribute_score,
    delete_score,
    load_scores,
    plot_summary,
    save_score,
    scores_csv,
    summarize,
    summary_csv,
    summary_rows,
    trial_attributes_from_metadata,
)
from app.labels.store import LabelStore


def test_attribute_score_follows_the_paper() -> None:
    assert attribute_score() == 1.0
    assert attribute_score(minor_deviations=1) == 0.75  # e.g. a 2-5 cm height miss
    assert attribute_score(minor_deviations=2) == 0.5  # height miss and a sizeable hand tilt
    assert attribute_score(minor_deviations=5) == 0.0
    assert attribute_score(wrong=True) == 0.0
    with pytest.raises(LabelError):
        attribute_score(minor_deviations=-1)


def test_scores_must_be_quarter_points_and_have_a_rater() -> None:
    with pytest.raises(LabelError, match="one of 0, 0.25"):
        TrialScore("r.mcap", "ana", height=0.6)
    with pytest.raises(LabelError, match="rater"):
        TrialScore("r.mcap", " ", height=1)


def _known() -> list[TrialScore]:
    # 4 trials; hand-computed rates below
    rows = [
        ("box2", "sides", "high", "far", 1, 1, 1, 0),
        ("box2", "down", "low", "near", 0.75, 1, 0.5, 1),
        ("cushion", "sides", "low", "far", 0.5, 1, 1, 0.25),
        ("cushion", "one_side", "high", "near", 1, 0.75, 1, 1),
    ]
    return [
        TrialScore(
            f"p1_{i}.mcap",
            "ana",
            height=h,
            depth=d,
            object=o,
            pose=p,
            attributes={"object": obj, "pose": pose, "height": ht, "depth": dp},
        )
        for i, (obj, pose, ht, dp, h, d, o, p) in enumerate(rows)
    ]


def test_summary_on_known_scores() -> None:
    s = summarize(_known())
    assert s.overall.n == 4
    assert s.overall.rates == {"height": 81.25, "depth": 93.75, "object": 87.5, "pose": 56.25}
    assert s.overall.average == pytest.approx((81.25 + 93.75 + 87.5 + 56.25) / 4)
    assert s.by["object"]["box2"].rates == {"height": 87.5, "depth": 100.0, "object": 75.0, "pose": 50.0}
    assert s.by["pose"]["sides"].rates["pose"] == 12.5
    assert s.by["height"]["high"].n == 2 and s.by["depth"]["near"].rates["height"] == 87.5
    rows = summary_rows(s)
    assert rows[0]["group"] == "all" and len(rows) == 1 + 2 + 3 + 2 + 2
    parsed = list(csv.DictReader(io.StringIO(summary_csv(s))))
    assert parsed[0]["average"] == "79.69" and parsed[0]["pose"] == "56.25"


def test_table_ii_average_is_the_mean_of_the_four_rates() -> None:
    # the paper's Table II: 77.41, 95.25, 88.36, 62.74 -> 80.94
    from app.labels.scores import Rates

    r = Rates(400, {"height": 77.41, "depth": 95.25, "object": 88.36, "pose": 62.74})
    assert round(r.average, 2) == 80.94


def test_unscored_attributes_are_left_out() -> None:
    s = summarize([TrialScore("a", "ana", height=1), TrialScore("b", "ana", height=0, pose=0.5)])
    assert s.overall.rates["height"] == 50.0 and s.overall.rates["pose"] == 50.0
    assert math.isnan(s.overall.rates["depth"])
    assert s.overall.average == 50.0


def test_store_round_trip_and_csv(tmp_path: Path) -> None:
    store = LabelStore(tmp_path, author="ana")
    for sc in _known():
        save_score(store, sc)
    got = load_scores(store)
    assert [(g.height, g.depth, g.object, g.pose) for g in got] == [
        (k.height, k.depth, k.object, k.pose) for k in _known()
    ]
    assert got[0].author == "ana" and got[0].t_ns > 0
    span = save_score(
        store, TrialScore("p1_0.mcap", "ben", span_start=10, span_end=50, pose=0.75, note="tilted")
    )
    assert span.trial == "p1_0.mcap[10:50]" and span.note == "tilted"
    text = scores_csv(load_scores(store))
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 5 and {r["rater"] for r in rows} == {"ana", "ben"}
    assert rows[1]["note"] == "tilted" and rows[1]["height"] == ""
    store.undo("p1_0.mcap")  # scores are edits like any other
    assert len(load_scores(store)) == 4
    delete_score(store, "p1_3.mcap", "ana")
    assert len(load_scores(store)) == 3


def test_attributes_prefilled_from_metadata() -> None:
    meta = {
        META_SCENARIO: {
            "participant": "3",
            "pose": "sides",
            "object": "basket",
            "height": "high",
            "depth": "far",
        }
    }
    assert trial_attributes_from_metadata(meta) == {
        "object": "basket",
        "pose": "sides",
        "height": "high",
        "depth": "far",
    }
    assert trial_attributes_from_metadata({}) == {"object": "", "pose": "", "height": "", "depth": ""}


def test_plot_is_a_png(tmp_path: Path) -> None:
    data = plot_summary(summarize(_known()), tmp_path / "fig5.png")
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and (tmp_path / "fig5.png").stat().st_size == len(data) > 10_000
