"""app.atomic.Outputs: several files appear together, the one named last after the rest, or none at all."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from app import atomic
from app.atomic import Outputs


def test_commit_renames_last_after_the_others(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    renamed: list[str] = []
    real = os.replace

    def replace(src: Path, dst: Path) -> None:
        renamed.append(Path(dst).name)
        real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    rec = tmp_path / "a.mcap"
    with Outputs() as outs:
        outs.path(rec).write_bytes(b"recording")
        outs.write_text(tmp_path / "b.txt", "b")
        outs.write_text(tmp_path / "c.txt", "c")
        done = outs.commit(last=rec)
    assert renamed == ["b.txt", "c.txt", "a.mcap"]
    assert [p.name for p in done] == renamed
    assert rec.read_bytes() == b"recording" and (tmp_path / "c.txt").read_text() == "c"


def test_beside_leaves_the_folder_unmade_until_the_commit(tmp_path: Path) -> None:
    rec, gt = tmp_path / "a.mcap", tmp_path / "a.gt" / "groundtruth.txt"
    with Outputs() as outs:
        tmp = outs.path(gt, beside=rec)
        tmp.write_text("1,2,3,4\n")
        assert tmp.parent == tmp_path and not gt.parent.exists()
        outs.commit()
    assert gt.read_text() == "1,2,3,4\n"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.gt", "groundtruth.txt"]


def test_a_failed_run_leaves_nothing(tmp_path: Path) -> None:
    rec, gt = tmp_path / "a.mcap", tmp_path / "a.gt" / "groundtruth.txt"
    with pytest.raises(RuntimeError), Outputs() as outs:
        outs.path(rec).write_bytes(b"half")
        outs.path(gt, beside=rec).write_text("1,2,3,4\n")
        raise RuntimeError("the import failed")
    assert list(tmp_path.iterdir()) == []
