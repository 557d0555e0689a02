"""What the supervisor knows of each agent, and how it names a fault; no ROS here.

An agent is *silent* when nothing at all (telemetry, a WAITING heartbeat) has come from it
for the timeout: it is dead, frozen or cut off. An agent that still sends heartbeats but
cannot finish its tick is *blocked*, waiting for a silent neighbour's broadcast or for one
lost on the way. A stalled tick is reported with both lists, so the message names the
agent that is really gone.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from etoc_agent.runtime.lag import SKEW_JUDGED_AFTER, Histogram, SkewEstimator, merge, quantiles
from etoc_agent.runtime.overload import OverloadWatch

__all__ = ["AgentWatch", "backlog", "clock_fault", "diagnose_stall", "realtime_figures"]


@dataclass
class AgentWatch:
    ready: bool = False
    latest_seq: int = 0
    acked_tick: int = -1
    last_heard: float = field(default_factory=time.monotonic)
    state_seen: int = 0
    waiting_for: list[int] = field(default_factory=list)
    final: dict[int, dict[str, int]] | None = None
    # Realtime, bounded whatever the run's length (runtime/lag.py): each tick's lag by
    # the agent's own clock, and the skew estimate after each batch.
    lag: Histogram = field(default_factory=Histogram)
    skew: Histogram = field(default_factory=Histogram)
    skew_estimator: SkewEstimator = field(default_factory=SkewEstimator)
    incarnation: int = 0  # of its latest batch (a respawned agent counts on from 1 more)
    # Its latest broadcast: the tick it was sent at, and when it came (monotonic).
    state_tick: int = -1
    state_heard: float = float("nan")


def backlog(others: Iterable[float | None]) -> float | None:
    """What the supervisor's own delay adds to every agent's skew estimate now: the median
    of the other agents' latest offsets (``SkewEstimator.latest``), when positive (delivery
    and backlog only add). A drift of one agent stands out against it; the supervisor
    falling behind moves them all. Not the others' windowed minima: while the backlog
    grew, an agent whose window began later (a respawned one, 11 batches short) had a
    larger minimum than theirs, and a starved CI host named it drifting by 2.4 s. None
    until every other agent has an offset (its first batch is in)."""
    known = list(others)
    values = [s for s in known if s is not None]
    if len(values) < len(known):
        return None
    return max(0.0, statistics.median(values)) if values else 0.0


def clock_fault(
    agent_id: int, watch: AgentWatch, tolerance: float, common: float | None = 0.0
) -> str | None:
    """Realtime: name an agent whose clock drifts from the supervisor's (the skew
    estimate less the ``common`` backlog), or whose latest tick lags its due time on its
    own clock, by more than ``tolerance`` simulated seconds. With ``common`` unknown
    (None: not every agent has reported yet) only a clock ahead of the supervisor's is
    judged, which no delay can explain; a clock behind it, once the estimate spans
    ``SKEW_JUDGED_AFTER`` batches."""
    estimator = watch.skew_estimator
    skew = estimator.estimate
    drift = None
    lasted = estimator.batches >= SKEW_JUDGED_AFTER
    if skew is not None and skew < -tolerance:  # ahead: no delay makes that
        drift, also = skew, ""
    elif skew is not None and common is not None and lasted and skew - common > tolerance:
        drift = skew - common
        also = f", less {common:.3f} s common to all agents" if common else ""
    if drift is not None:
        return (
            f"agent {agent_id}'s clock drifts: {drift:+.3f} s from the supervisor's "
            f"(estimated{also}; tolerance {tolerance:g} s)"
        )
    if watch.lag.count and watch.lag.last > tolerance:
        return (
            f"agent {agent_id} falls behind the clock: its ticks lag by {watch.lag.last:.3f} s "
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


def realtime_figures(
    agents: dict[int, AgentWatch], overload: OverloadWatch | None = None
) -> dict[str, Any]:
    """The result record's realtime fields: per agent ``lag_seconds`` and
    ``clock_skew_seconds`` ({p50, p99, max, min, mean, count}), the run's
    ``realtime: {lag_s, skew_s}`` ({p50, p99, max}) over every agent and tick, and with
    ``overload`` its ``overload`` and ``overloaded``."""
    return {
        "lag_seconds": {str(i): s for i, a in agents.items() if (s := a.lag.summary())},
        "clock_skew_seconds": {str(i): s for i, a in agents.items() if (s := a.skew.summary())},
        "realtime": {
            "lag_s": quantiles(merge(a.lag for a in agents.values())),
            "skew_s": quantiles(merge(a.skew for a in agents.values())),
        },
        **(overload.figures() if overload is not None else {}),
    }
