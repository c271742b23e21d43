"""The playback clock of one browser tab (pure: no GUI, no threads)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from app.server.errors import DashboardError

SPEED_MIN = 0.1
SPEED_MAX = 5.0


@dataclass
class Playback:
    """Where a tab is on a recording's timeline, and how it moves when playing.

    The shown frame follows a clock: while playing, the shown time is
    ``anchor_t_ns + (now - anchor_wall_s) * speed``, and the frame is the latest one at or before that
    time. A tab that renders slowly therefore skips frames rather than falling behind (frames are
    dropped, not queued). ``timeline_ns`` is the recording's colour timeline (sorted int64 ns).
    """

    timeline_ns: np.ndarray
    index: int = 0
    playing: bool = False
    speed: float = 1.0
    loop: bool = True
    anchor_wall_s: float = 0.0
    anchor_t_ns: int = 0

    def __post_init__(self) -> None:
        self.timeline_ns = np.asarray(self.timeline_ns, dtype=np.int64)
        self.index = self.clamp(self.index)

    @property
    def n_frames(self) -> int:
        return int(len(self.timeline_ns))

    @property
    def start_ns(self) -> int:
        return int(self.timeline_ns[0]) if self.n_frames else 0

    @property
    def end_ns(self) -> int:
        return int(self.timeline_ns[-1]) if self.n_frames else 0

    @property
    def t_ns(self) -> int:
        """Log time of the shown frame."""
        return int(self.timeline_ns[self.index]) if self.n_frames else 0

    @property
    def t_s(self) -> float:
        """Seconds from the first frame to the shown frame."""
        return (self.t_ns - self.start_ns) / 1e9

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def clamp(self, index: int) -> int:
        return int(min(max(int(index), 0), max(self.n_frames - 1, 0)))

    def index_at(self, t_ns: int) -> int:
        """The latest frame at or before ``t_ns`` (the first frame if ``t_ns`` is before it)."""
        i = int(np.searchsorted(self.timeline_ns, t_ns, side="right")) - 1
        return self.clamp(i)

    def _reanchor(self, now_s: float) -> None:
        self.anchor_wall_s = now_s
        self.anchor_t_ns = self.t_ns

    def play(self, now_s: float | None = None) -> None:
        now_s = time.monotonic() if now_s is None else now_s
        if self.index >= self.n_frames - 1 and self.loop:
            self.index = 0
        self.playing = True
        self._reanchor(now_s)

    def pause(self) -> None:
        self.playing = False

    def toggle(self, now_s: float | None = None) -> None:
        if self.playing:
            self.pause()
        else:
            self.play(now_s)

    def set_speed(self, speed: float, now_s: float | None = None) -> None:
        if not math.isfinite(speed):
            raise DashboardError(f"playback speed {speed!r} is not a finite number")
        self.speed = float(min(max(speed, SPEED_MIN), SPEED_MAX))
        self._reanchor(time.monotonic() if now_s is None else now_s)

    def seek(self, index: int, now_s: float | None = None) -> int:
        self.index = self.clamp(index)
        self._reanchor(time.monotonic() if now_s is None else now_s)
        return self.index

    def step(self, delta: int, now_s: float | None = None) -> int:
        """Move ``delta`` frames (pauses playback, like every video tool's frame step)."""
        self.pause()
        target = self.index + int(delta)
        if self.loop and self.n_frames and (target < 0 or target >= self.n_frames):
            target %= self.n_frames
        return self.seek(target, now_s)

    def seek_time(self, t_s: float, now_s: float | None = None) -> int:
        """Jump to ``t_s`` seconds after the first frame (the latest frame at or before it)."""
        if not math.isfinite(t_s):
            raise DashboardError(f"time {t_s!r} s is not a finite number")
        return self.seek(self.index_at(self.start_ns + int(round(t_s * 1e9))), now_s)

    def tick(self, now_s: float | None = None) -> int:
        """Advance the clock to ``now_s``; returns the frame to show."""
        if not self.playing or self.n_frames == 0:
            return self.index
        now_s = time.monotonic() if now_s is None else now_s
        t = self.anchor_t_ns + int((now_s - self.anchor_wall_s) * self.speed * 1e9)
        if t > self.end_ns:
            if self.loop and self.n_frames > 1:
                period = self.end_ns - self.start_ns + self._frame_period_ns()
                t = self.start_ns + (t - self.start_ns) % max(period, 1)
                self.index = self.index_at(t)
                self.anchor_wall_s = now_s
                self.anchor_t_ns = t
                return self.index
            self.index = self.n_frames - 1
            self.playing = False
            return self.index
        self.index = self.index_at(t)
        return self.index

    def next_due_s(self, now_s: float | None = None) -> float:
        """Seconds until the next frame is due while playing (for the player thread's sleep)."""
        now_s = time.monotonic() if now_s is None else now_s
        if not self.playing or self.index + 1 >= self.n_frames:
            return 1.0 / 30.0
        t_next = int(self.timeline_ns[self.index + 1])
        wall_next = self.anchor_wall_s + (t_next - self.anchor_t_ns) / 1e9 / self.speed
        return max(wall_next - now_s, 0.0)

    def _frame_period_ns(self) -> int:
        if self.n_frames < 2:
            return 0
        return int(np.median(np.diff(self.timeline_ns)))
