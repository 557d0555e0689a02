"""Where an agent process's CPU goes: its loop's phases on the main thread, and its threads.

The bench asks what is left of an agent-tick's CPU and what floor it implies (issue 25).
py-spy at 100-250 Hz put most samples on ``spin_once``'s C code without telling the wait
from the callbacks, so the loop keeps its own books: ``time.thread_time`` at each phase's
end (0.3 us a call, five a wake), and the threads' CPU by name from ``/proc`` once, at the
end. The process's last log line gives both (``render``); ``bench/deployment.py`` reads
them back (``parse``).
"""

from __future__ import annotations

import os
import re
from time import thread_time

__all__ = ["PHASES", "CpuSplit", "NoBooks", "parse", "thread_seconds"]

#: The main thread's phases, in loop order. ``receive``: DDS's wait and every callback it
#: runs (messages taken in, checked, given to the protocols); ``bus``: co-located agents'
#: deliveries; ``due``: finding who is due; ``stack``: the stacked step alone; ``protocol``:
#: the rest of the ticks (inbox, events, rows, batches, scalar steps); ``send``:
#: serialising, tagging and publishing; ``heartbeat``: reports and liveness.
PHASES = ("receive", "bus", "due", "stack", "protocol", "send", "heartbeat")
_LINE = re.compile(r"CPU split \(s\): ([a-z_]+ [\d.]+(?:, [a-z_]+ [\d.]+)*)")


class CpuSplit:
    """The main thread's CPU seconds by phase from now on (:meth:`mark` ends the phase
    running now), and the threads' from now on (:meth:`render`)."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PHASES, 0.0)
        self._threads = thread_seconds()  # the threads' CPU before, taken off at the end
        self._last = thread_time()

    def mark(self, phase: str) -> None:
        now = thread_time()
        self.seconds[phase] += now - self._last
        self._last = now

    def add(self, phase: str, seconds: float, within: str) -> None:
        """``seconds`` of the phase ``within`` belong to ``phase`` (the stack in a tick)."""
        self.seconds[phase] += seconds
        self.seconds[within] -= seconds

    def render(self) -> str:
        threads = {k: s - self._threads.get(k, 0.0) for k, s in thread_seconds().items()}
        parts = [f"{p} {s:.3f}" for p, s in self.seconds.items()]
        parts += [f"{name}_threads {s:.3f}" for name, s in threads.items()]
        return "CPU split (s): " + ", ".join(parts)


class NoBooks(CpuSplit):
    """Books that keep nothing. Lockstep's loop turns once per message and its work is all
    callbacks: five ``thread_time`` calls a turn (1.6 us each here) would be its cost."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PHASES, 0.0)

    def mark(self, phase: str) -> None:
        pass

    def add(self, phase: str, seconds: float, within: str) -> None:
        pass


def thread_seconds() -> dict[str, float]:
    """CPU seconds so far of this process's threads: ``main``, ``dds`` (Fast DDS's own,
    named ``dds.*``) and ``other`` (the checkpoint writer, rclpy's). {} off Linux."""
    out = {"main": 0.0, "dds": 0.0, "other": 0.0}
    tick = os.sysconf("SC_CLK_TCK")
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return {}
    for tid in tasks:
        try:
            with open(f"/proc/self/task/{tid}/stat") as stat:
                text = stat.read()
        except OSError:  # a thread that ended meanwhile
            continue
        name = text[text.index("(") + 1 : text.rindex(")")]
        fields = text[text.rindex(")") + 2 :].split()
        seconds = (int(fields[11]) + int(fields[12])) / tick  # utime + stime
        kind = "main" if int(tid) == os.getpid() else "dds" if name.startswith("dds.") else "other"
        out[kind] += seconds
    return out


def parse(log: str) -> dict[str, float] | None:
    """The last CPU split an agent process logged, by name (seconds); None if it has none."""
    found = _LINE.findall(log)
    if not found:
        return None
    pairs = (part.rsplit(" ", 1) for part in found[-1].split(", "))
    return {name: float(value) for name, value in pairs}
