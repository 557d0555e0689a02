"""Overload, named: which agent processes fell behind their due times, and their CPU.

A realtime agent takes each tick at its due time on its own clock; a tick taken more than
``OVERLOAD_LAG_S`` late means its process could not keep up (or the machine paused it).
Each trajectory batch carries its process's id and CPU seconds (Trajectory.msg), so the
supervisor can say which process, how far behind, and how much of a core it was using:

    overloaded: agents 49-64 (process 4) fell 480 ms behind; that process used 0.95 of a core

Plain Python, no ROS: the supervisor's clock (``supervision.py``) feeds it one batch at a
time and the result record quotes :meth:`OverloadWatch.sentence`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

__all__ = ["CPU_WINDOW_S", "OVERLOAD_LAG_S", "OverloadWatch", "agent_ranges", "parse_groups"]

OVERLOAD_LAG_S = 0.1  # a tick taken this long after its due time (10 ticks of 10 ms)
CPU_WINDOW_S = 2.0  # wall seconds a process's CPU rate is taken over


def agent_ranges(ids: list[int]) -> str:
    """``[49, 50, ..., 64, 70]`` as ``"49-64, 70"``."""
    runs: list[list[int]] = []
    for i in sorted(ids):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs)


def parse_groups(text: str, ids: list[int]) -> dict[int, tuple[int, ...]]:
    """``"1,2;3,4"`` (launch.sh's ``agent_processes``) as ``{1: (1, 2), 2: (1, 2), ...}``;
    ids that are not the run's are left out, and "" gives {}."""
    known = set(ids)
    groups: dict[int, tuple[int, ...]] = {}
    for part in text.split(";"):
        group = tuple(i for i in (int(x) for x in part.split(",") if x.strip()) if i in known)
        groups.update({i: group for i in group})
    return groups


@dataclass
class _Process:
    agents: set[int] = field(default_factory=set)
    samples: deque = field(default_factory=deque)  # (wall seconds, CPU seconds)
    worst_lag: float = 0.0  # the largest lag beyond the bound, seconds
    cpu_at_worst: float | None = None  # cores, over CPU_WINDOW_S before it

    def cores(self) -> float | None:
        if len(self.samples) < 2:
            return None
        (t0, c0), (t1, c1) = self.samples[0], self.samples[-1]
        return (c1 - c0) / (t1 - t0) if t1 - t0 > 0.1 else None


@dataclass
class OverloadWatch:
    """Per agent process (its pid): its agents, its recent CPU rate, its worst lag."""

    bound: float = OVERLOAD_LAG_S
    # Agent id -> the ids of its process, as launched (launch.sh's ``agent_processes``).
    groups: dict[int, tuple[int, ...]] = field(default_factory=dict)
    _processes: dict[int, _Process] = field(default_factory=dict)

    def member(self, agent_id: int, pid: int) -> None:
        """Agent ``agent_id`` runs in process ``pid``, and so does the rest of its launch
        group; also from a batch that comes after the run ended. Agents of an overloaded
        process whose batches came after the fault, or never, were left out of its name
        ("agents 2-4 (process 1)", "agents 4 (process 1)": two test_overload runs)."""
        if pid:
            agents = self._processes.setdefault(pid, _Process()).agents
            agents.update(self.groups.get(agent_id, (agent_id,)))

    def on_batch(self, agent_id: int, pid: int, wall: float, cpu: float, lag: float) -> None:
        """One batch: its agent, process, the wall time and process CPU it was made at
        (0 CPU: an agent from before the field, not counted), and its largest tick lag."""
        if not pid:
            return
        self.member(agent_id, pid)
        p = self._processes[pid]
        if cpu > 0 and (not p.samples or wall > p.samples[-1][0]):
            p.samples.append((wall, cpu))
            while len(p.samples) > 2 and wall - p.samples[1][0] >= CPU_WINDOW_S:
                p.samples.popleft()
        if lag > self.bound and lag > p.worst_lag:
            p.worst_lag, p.cpu_at_worst = lag, p.cores()

    def _numbered(self) -> list[tuple[int, int, _Process]]:
        """(process number, pid, process), numbered by their lowest agent id from 1."""
        order = sorted(self._processes.items(), key=lambda kv: min(kv[1].agents))
        return [(n, pid, p) for n, (pid, p) in enumerate(order, start=1)]

    def episodes(self) -> list[dict[str, Any]]:
        """The processes that fell behind by more than the bound (the result record's)."""
        return [
            {
                "process": n,
                "pid": pid,
                "agents": sorted(p.agents),
                "max_lag_s": p.worst_lag,
                # At its worst lag; a process that fell behind at its first batches (no
                # rate yet) is given its rate over its last CPU_WINDOW_S.
                "cpu_cores": p.cpu_at_worst if p.cpu_at_worst is not None else p.cores(),
            }
            for n, pid, p in self._numbered()
            if p.worst_lag > 0
        ]

    def figures(self) -> dict[str, Any]:
        """The result record's ``overload`` (episodes) and ``overloaded`` (the words)."""
        return {"overload": self.episodes(), "overloaded": self.sentence()}

    def sentence(self) -> str | None:
        """``overloaded: agents 49-64 (process 4) fell 480 ms behind; ...``, or None."""
        parts = []
        for e in self.episodes():
            cpu = e["cpu_cores"]
            used = f"; that process used {cpu:.2f} of a core" if cpu is not None else ""
            parts.append(
                f"agents {agent_ranges(e['agents'])} (process {e['process']}) fell "
                f"{e['max_lag_s'] * 1e3:.0f} ms behind{used}"
            )
        return f"overloaded: {'; '.join(parts)}" if parts else None
