"""The supervisor's progress file: one line for launch.sh to show on a terminal (tick,
simulated time, speed), rewritten at most four times a second, atomically.

ROS-free: it reads the :class:`RunClock` and writes a file, nothing else.
"""

from __future__ import annotations

from etoc_agent.atomic import write_atomic
from etoc_agent.runtime.supervision import RunClock

__all__ = ["Progress", "progress_line"]


def progress_line(tick: int, n_ticks: int, t: float, wall: float) -> str:
    """``tick k/n  t = ... s  real-time factor ...`` (wall: seconds since the start)."""
    rtf = t / wall if wall > 0 else 0.0
    return f"tick {tick}/{n_ticks}  t = {t:.2f} s  real-time factor {rtf:.2f}"


class Progress:
    """Writes ``path`` (nothing when empty) from the clock, once the run has begun."""

    def __init__(self, path: str, clock: RunClock, h: float, n_ticks: int) -> None:
        self.path, self.clock, self.h, self.n_ticks = path, clock, h, n_ticks
        self._last = 0.0

    def update(self, now: float, wall_unix: float, final: bool = False) -> None:
        """``now``: monotonic seconds; ``wall_unix``: for the realtime clock's reading."""
        c = self.clock
        if not self.path or c.tick < 0:
            return
        if now - self._last < 0.25 and not final:
            return
        self._last = now
        wall = now - (c.running_since or now)
        t = c.tick * self.h if c.clock_mode == "lockstep" else c.realtime_now(wall_unix)
        write_atomic(self.path, progress_line(c.tick, self.n_ticks, t, wall) + "\n")
