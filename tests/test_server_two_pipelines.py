"""Playing with two pipelines on: every pipeline works on the frame the tab asked for until all its results
are in, so complete frames come at the slower pipeline's rate (before, each worker took whatever frame
was newest when it freed up, and the two rarely finished the same frame)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from app.server.panels.pipelines import set_pipeline
from app.server.workers import PipelineSpec
from pipelines.common.types import Frame
from tests.server_support import dashboard_playing_pipelines


@dataclass(frozen=True)
class SlowConfig:
    delay_s: float = 0.2


@dataclass(frozen=True)
class QuickConfig:
    delay_s: float = 0.15


@dataclass(frozen=True)
class Result:
    index: int
    latency_ms: dict


class Sleeper:
    """Sleeps ``delay_s`` a frame, with a little jitter: a stand-in workload of known duration."""

    def __init__(self, config: SlowConfig | QuickConfig = SlowConfig()) -> None:
        self.config = config

    def step(self, frame: Frame) -> Result:
        time.sleep(self.config.delay_s * (0.8 + 0.4 * ((frame.index * 7) % 5) / 4))
        return Result(frame.index, {"sleep": self.config.delay_s * 1e3})


SPECS = {  # as the real ones: the pose pipeline stateless, the tracker stateful
    name: PipelineSpec(
        name=name, title=name, runner="tests.test_server_two_pipelines:Sleeper", config=cfg, stateful=stateful
    )
    for name, cfg, stateful in (
        ("pose", "tests.test_server_two_pipelines:SlowConfig", False),
        ("tracker", "tests.test_server_two_pipelines:QuickConfig", True),
    )
}


def test_two_pipelines_finish_the_same_frames_while_playing(tmp_path: Path) -> None:
    with dashboard_playing_pipelines(tmp_path, SPECS) as (d, c, cs):
        set_pipeline(d.app, cs, "pose", True)
        set_pipeline(d.app, cs, "tracker", True)
        ws = cs.extras["workers"]
        c.wait_for(lambda: all(w.cached(0) is not None for w in ws.values()), what="frame 0 computed")
        shown: list[int] = []
        d.app.frame_listeners.append(lambda _cs, frame: shown.append(frame.index))
        c.trigger("Play / pause")
        time.sleep(4.0)
        played = sorted(set(shown) - {0})  # before pausing: paused, a frame shows before its results
        c.trigger("Play / pause")
        assert all(all(w.cached(i) is not None for w in ws.values()) for i in played)
        # the slower pipeline alone would give 4 s / 0.2 s = 20 frames; at least half of that here (without
        # the lockstep, 2)
        assert len(played) >= 10, played
