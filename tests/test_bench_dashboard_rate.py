"""``bench-dashboard --pipelines``' pieces that run without a browser: the recording's rate (the speed
the replay is played at comes from it) and the refusal of a bad ``--repeats``."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli import main
from app.server.bench import recording_rate
from tests.server_support import write_recording


@pytest.mark.parametrize("fps", [10.0, 30.0])
def test_the_recording_rate_is_its_frames_over_its_span(tmp_path: Path, fps: float) -> None:
    rec = write_recording(tmp_path / "r.mcap", frames=12, fps=fps, with_depth=False)
    assert recording_rate(rec) == pytest.approx(fps, rel=1e-6)


def test_repeats_below_one_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench-dashboard", "--pipelines", "--repeats", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--repeats 0: give 1 or more" in err
