"""What the supervisor knows of each agent, and how it names a fault; no ROS here.

An agent is *silent* when nothing at all (telemetry, a WAITING heartbeat) has come from it
for the timeout: it is dead, frozen or cut off. An agent that still sends heartbeats but
cannot finish its tick is *blocked*, waiting for a silent neighbour's broadcast or for one
lost on the way. A stalled tick is reported with both lists, so the message names the
agent that is really gone.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

__all__ = ["AgentWatch", "clock_fault", "diagnose_stall"]


@dataclass
class AgentWatch:
    ready: bool = False
    latest_seq: int = 0
    acked_tick: int = -1
    last_heard: float = field(default_factory=time.monotonic)
    state_seen: int = 0
    waiting_for: list[int] = field(default_factory=list)
    final: dict[int, dict[str, int]] | None = None
    lags: list[float] = field(default_factory=list)
    skews: list[float] = field(default_factory=list)


def clock_fault(agent_id: int, watch: AgentWatch, tolerance: float) -> str | None:
    """Realtime: name an agent whose clock drifts from the supervisor's, or that falls
    behind it, by more than ``tolerance`` simulated seconds (latest measurements)."""
    if watch.skews and abs(watch.skews[-1]) > tolerance:
        return (
            f"agent {agent_id}'s clock drifts: {watch.skews[-1]:+.3f} s from the supervisor's "
            f"(tolerance {tolerance:g} s)"
        )
    if watch.lags and watch.lags[-1] > tolerance:
        return (
            f"agent {agent_id} falls behind the clock: its ticks lag by {watch.lags[-1]:.3f} s "
            f"(tolerance {tolerance:g} s)"
        )
    return None


def diagnose_stall(
    agents: dict[int, AgentWatch],
    tick: int,
    now: float,
    timeout: float,
    lockstep: bool,
    tick_started: float,
) -> str | None:
    """The fault message when agents have been silent or blocked for ``timeout``; else None."""
    behind = {i: a for i, a in agents.items() if not lockstep or a.acked_tick < tick}
    silent = sorted(i for i, a in behind.items() if now - a.last_heard > timeout)
    if silent:
        names = ", ".join(f"agent {i}" for i in silent)
        blocked = sorted(i for i, a in behind.items() if i not in silent and a.waiting_for)
        also = f"; blocked waiting for them: agents {blocked}" if blocked else ""
        return f"{names} stopped answering: no telemetry for {timeout:.1f} s{also}"
    if lockstep and behind and now - tick_started > timeout:
        waits = "; ".join(
            f"agent {i} waits for agents {a.waiting_for}" for i, a in sorted(behind.items())
        )
        return f"tick {tick} stalled for {timeout:.1f} s: {waits} (a broadcast was lost)"
    return None
