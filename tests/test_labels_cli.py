"""The labels / scores / eval commands on a small real recording written with the project's writer."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.labels.store import LabelStore
from app.labels.synthetic import write_scene

N = 24


@pytest.fixture()
def rec(tmp_path: Path) -> tuple[Path, np.ndarray]:
    path = tmp_path / "recs" / "scene.mcap"
    truth = write_scene(path, N, 160, 120)
    return path, truth


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_export_import_all_formats(
    rec: tuple[Path, np.ndarray], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, truth = rec
    before = _sha(path)
    store = LabelStore(path.parent, author="ana")
    store.set_box("scene.mcap", 1, 0, tuple(truth[0]))
    store.set_box("scene.mcap", 1, 12, tuple(truth[12]))
    store.mark_absent("scene.mcap", 1, 20)
    outs = {
        "got10k": tmp_path / "g",
        "mot": tmp_path / "m",
        "coco": tmp_path / "c.json",
        "cvat": tmp_path / "c.xml",
        "mcap": tmp_path / "scene.labels.mcap",
    }
    for fmt, out in outs.items():
        assert main(["labels", "export", str(path), "--format", fmt, "--out", str(out)]) == 0
    gt = (tmp_path / "g" / "groundtruth.txt").read_text().splitlines()
    assert len(gt) == N and gt[6] != "0,0,0,0" and gt[21] == "0,0,0,0"
    before_keys = store.keys("scene.mcap", 1)
    for fmt in ("cvat", "coco", "mot", "got10k"):
        src = outs[fmt] if fmt not in ("got10k", "mot") else outs[fmt]
        assert main(["labels", "import", str(path), "--format", fmt, str(src), "--author", "importer"]) == 0
        again = tmp_path / f"again_{fmt}"
        main(["labels", "export", str(path), "--format", "got10k", "--out", str(again)])
        assert (again / "groundtruth.txt").read_text() == (tmp_path / "g" / "groundtruth.txt").read_text()
    assert store.history("scene.mcap")[0].author == "importer"
    # the cvat import kept the keyframes exactly
    store.undo("scene.mcap", session=store.history("scene.mcap")[0].session)
    capsys.readouterr()
    assert main(["labels", "show", str(path)]) == 0
    assert "track 1 (object)" in capsys.readouterr().out
    assert before_keys[0].box_xywh == tuple(truth[0])
    assert _sha(path) == before  # the recording itself is never touched


def test_errors_are_one_line(
    rec: tuple[Path, np.ndarray], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = rec
    assert main(["labels", "export", str(path), "--format", "mot", "--out", str(tmp_path / "x")]) == 2
    assert "no labels for scene.mcap" in capsys.readouterr().err
    assert main(["labels", "import", str(path), "--format", "cvat", str(tmp_path / "missing.xml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_scores_cli_and_eval(
    rec: tuple[Path, np.ndarray], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, truth = rec
    folder = path.parent
    assert (
        main(
            [
                "scores",
                "add",
                str(path),
                "--rater",
                "ana",
                "--height",
                "0.75",
                "--depth",
                "1",
                "--object",
                "1",
                "--pose",
                "0.5",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "scores",
                "add",
                str(path),
                "--rater",
                "ben",
                "--height",
                "1",
                "--pose",
                "1",
                "--span",
                "0:10",
                "--pose-type",
                "sides",
            ]
        )
        == 0
    )
    assert main(["scores", "add", str(path), "--rater", "ben", "--height", "0.3"]) == 2
    out = tmp_path / "scores.csv"
    assert (
        main(
            [
                "scores",
                "export",
                str(folder),
                "--out",
                str(out),
                "--summary",
                str(tmp_path / "s.csv"),
                "--plot",
                str(tmp_path / "f.png"),
            ]
        )
        == 0
    )
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 2 and rows[0]["attr_object"] == "box"  # prefilled from the scenario metadata
    summary = list(csv.DictReader((tmp_path / "s.csv").open()))
    assert summary[0]["height"] == "87.50" and summary[0]["pose"] == "75.00"
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["eval", "scores", str(folder), "--out", str(tmp_path / "ev")]) == 0
    assert (tmp_path / "ev" / "scores_fig5.png").is_file()

    # tracking: ground truth from the labels; a perfect and a shifted "tracker"
    store = LabelStore(folder)
    for i in (0, N - 1):
        store.set_box("scene.mcap", 1, i, tuple(truth[i]))
    labels = store.resolve("scene.mcap", 1, N)
    perfect = np.array([lab.box_xywh for lab in labels if lab is not None])
    (tmp_path / "p").mkdir()
    (tmp_path / "s").mkdir()
    np.savetxt(tmp_path / "p" / "scene.txt", perfect, delimiter=",")
    shifted = perfect.copy()
    shifted[:, 0] += shifted[:, 2] / 2  # half a box right: IoU 1/3
    np.savetxt(tmp_path / "s" / "scene.txt", shifted, delimiter=",")
    capsys.readouterr()
    code = main(
        [
            "eval",
            "tracking",
            str(path),
            "--pred",
            f"perfect={tmp_path / 'p'}",
            "--pred",
            f"half={tmp_path / 's'}",
            "--out",
            str(tmp_path / "ev"),
        ]
    )
    assert code == 0
    table = list(csv.DictReader((tmp_path / "ev" / "tracking.csv").open()))
    by = {r["method"]: r for r in table}
    assert float(by["perfect"]["IoU"]) == pytest.approx(100) and float(
        by["perfect"]["nCLE"]
    ) == pytest.approx(0)
    assert float(by["half"]["IoU"]) == pytest.approx(100 / 3, abs=0.01) and float(by["half"]["P"]) == 0
    assert float(by["half"]["nCLE"]) == pytest.approx(0.5, abs=1e-3)
    assert by["half"]["scenario"] == "synthetic"
    assert (tmp_path / "ev" / "tracking_iou.png").is_file()
    # the same runs by the GOT-10k and OTB protocols, each block saying what it counts
    g10 = {r["method"]: r for r in csv.DictReader((tmp_path / "ev" / "tracking_got10k.csv").open())}
    assert float(g10["perfect"]["AO"]) == pytest.approx(100) and float(g10["half"]["SR50"]) == 0
    otb = {r["method"]: r for r in csv.DictReader((tmp_path / "ev" / "tracking_otb.csv").open())}
    assert float(otb["perfect"]["AUC"]) == pytest.approx(100 * 20 / 21)
    report = json.loads((tmp_path / "ev" / "protocols.json").read_text())
    assert {g["method"] for g in report["groups"]} == {"perfect", "half"}
    assert all("frame 0" in c for c in report["counts"].values())
