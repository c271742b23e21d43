"""``labels set`` and ``labels accept``: one key from the command line, and review of machine-made keys."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli import main
from app.labels.boxes import BoxKey
from app.labels.store import LabelStore
from app.labels.synthetic import write_scene


@pytest.fixture()
def rec(tmp_path: Path) -> str:
    path = tmp_path / "scene.mcap"
    write_scene(path, 10, 64, 48)
    return str(path)


def test_set_keys_a_box_and_an_absence_as_the_operators(rec: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["labels", "set", rec, "--frame", "2", "--box", "5,6,10,12", "--cover", "5", "--author", "ann"])
        == 0
    )
    assert "track 1 frame 2: 5,6,10,12 cover 5/8 (a key by ann)" in capsys.readouterr().out
    assert main(["labels", "set", rec, "--frame", "7", "--absent"]) == 0
    store = LabelStore(Path(rec).parent)
    keys = store.keys("scene.mcap", 1)
    assert [(k.frame, k.box_xywh, k.absent, k.cover, k.machine) for k in keys] == [
        (2, (5.0, 6.0, 10.0, 12.0), False, 5, False),
        (7, None, True, 0, False),
    ]
    assert store.history("scene.mcap")[-1].author == "ann"
    # a box without --cover keeps the frame's current cover (the held key's 5), as the dashboard does
    assert main(["labels", "set", rec, "--frame", "4", "--box", "6,6,10,12"]) == 0
    assert store.label_at("scene.mcap", 1, 4).cover == 5  # type: ignore[union-attr]


def test_accept_clears_the_machine_flag_in_a_span_only(rec: str, capsys: pytest.CaptureFixture[str]) -> None:
    store = LabelStore(Path(rec).parent)
    store.ensure_track("scene.mcap", 1)
    store.set_keys(
        "scene.mcap",
        1,
        [BoxKey(f, (5.0 + f, 5.0, 10.0, 10.0), False, 8, True) for f in range(6)],
        op="propagate",
    )
    assert main(["labels", "accept", rec, "--frames", "1-3"]) == 0
    assert "track 1: 3 machine-made keys on frames 1-3 accepted" in capsys.readouterr().out
    assert [k.machine for k in store.keys("scene.mcap", 1)] == [True, False, False, False, True, True]
    assert main(["labels", "accept", rec]) == 0
    assert "track 1: 3 machine-made keys accepted" in capsys.readouterr().out
    assert not any(k.machine for k in store.keys("scene.mcap", 1))


def test_marking_cover_on_a_machine_made_frame_makes_it_the_operators(rec: str) -> None:
    store = LabelStore(Path(rec).parent)
    store.ensure_track("scene.mcap", 1)
    store.set_keys("scene.mcap", 1, [BoxKey(3, (5.0, 5.0, 10.0, 10.0), False, 8, True)], op="propagate")
    store.set_cover("scene.mcap", 1, 3, 2)
    (key,) = store.keys("scene.mcap", 1)
    assert (key.cover, key.machine) == (2, False)
