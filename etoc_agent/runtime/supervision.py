"""The supervisor's side of the clock protocol, as a state machine with no ROS in it.

Inputs are what the agents report (decoded fields) and times; each method returns what
to publish or how the run ends, as a list of :data:`Order` values, a closed union of four
frozen records: :class:`ClockTo` (``/clock`` at t), :class:`SendTick` (the tick message,
or the stop), :class:`Running` (every agent ready) and :class:`RunEnd` (exit code and
detail). The supervisor node only wires these to rclpy and the bag, matching each kind,
so one it does not handle fails the type check (tests/unit/test_supervision.py drives
the clock without DDS).

Start: once every agent is READY and its t = 0 broadcast is seen (and the node says every
agent's subscriptions are matched), lockstep grants the first horizon, realtime announces
the wall time of t = 0. Each agent's trajectory batches must cover its ticks in order,
without gaps. Lockstep: the batches give each agent's completed tick (the supervisor
does not take the per-tick acknowledgements, which only the agents' out-neighbours
need); ``/clock`` follows the slowest agent's completed tick, and the horizon moves on
with it. Realtime: the supervisor's own clock runs from the announced start; each
batch gives the agent's skew and lags, checked against ``tolerance``. Either way a silent
or blocked agent is named after ``agent_timeout``, and the stop tick is followed by each
agent's FINAL report.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import numpy as np

from etoc_agent.runtime.contracts import (
    AGENT_PATIENCE,
    EXIT_FAULT,
    EXIT_OK,
    LOCKSTEP_LEAD_TICKS,
    REALTIME_HEARTBEAT,
    START_REPORT_S,
)
from etoc_agent.runtime.lag import Histogram, HistogramPool
from etoc_agent.runtime.overload import OverloadWatch
from etoc_agent.runtime.protocol import FINAL, READY, WAITING
from etoc_agent.runtime.watch import AgentWatch, backlog, clock_fault, diagnose_stall

__all__ = ["START_MARGIN_S", "ClockTo", "Order", "RunClock", "RunEnd", "Running", "SendTick"]

# Realtime: wall seconds between t = 0 being announced and t = 0 itself.
START_MARGIN_S = 0.2


@dataclass(frozen=True)
class ClockTo:
    """Publish ``/clock`` at ``t`` simulated seconds."""

    t: float


@dataclass(frozen=True)
class SendTick:
    """Publish the tick message (the horizon, or the realtime start); ``stop``: the stop."""

    stop: bool


@dataclass(frozen=True)
class Running:
    """Every agent is ready and the run has started."""

    detail: str


@dataclass(frozen=True)
class RunEnd:
    """The run is over: ``code`` is the exit status, ``detail`` says why."""

    code: int
    detail: str


Order: TypeAlias = ClockTo | SendTick | Running | RunEnd


def final_links(msg: Any) -> dict[int, dict[str, Any]]:
    """A FINAL report's per-link counters (Telemetry fields), by sender; a report from
    before the missing ranges were sent has none."""
    missing: dict[int, list[list[int]]] = {}
    for j, first, last in zip(
        getattr(msg, "link_missing_from", ()),
        getattr(msg, "link_missing_first", ()),
        getattr(msg, "link_missing_last", ()),
        strict=True,
    ):
        missing.setdefault(int(j), []).append([int(first), int(last)])
    last_seq = list(getattr(msg, "link_last_seq", ())) or [None] * len(msg.link_from)
    return {
        int(j): {
            "received": r,
            "gaps": g,
            "invalid": b,
            "injected": x,
            "last_seq": s,
            "missing": missing.get(int(j), []),
        }
        for j, r, g, b, x, s in zip(
            msg.link_from,
            msg.link_received,
            msg.link_gaps,
            msg.link_invalid,
            msg.link_injected,
            last_seq,
            strict=True,
        )
    }


@dataclass
class RunClock:
    """The run's clock protocol for agents ``ids``; ``ended`` once it has decided."""

    ids: Sequence[int]
    h: float
    n_ticks: int
    clock_mode: str
    agent_timeout: float
    startup_timeout: float
    tolerance: float  # realtime: simulated seconds of skew or lag allowed
    rtf: float = 1.0
    started: float = 0.0  # monotonic time the supervisor started
    agents: dict[int, AgentWatch] = field(default_factory=dict)
    tick: int = -1  # the tick in progress; -1 while starting
    horizon: int = -1  # lockstep: the last tick granted to the agents
    start_unix: float | None = None  # realtime: wall time of t = 0
    sim_now: float = 0.0
    running_since: float | None = None
    stopping_since: float | None = None
    ended: bool = False
    # Realtime, launch.sh --respawn: extra seconds a silent agent has to come back.
    respawn_grace: float = 0.0
    # Agents whose process launch.sh saw die with no restart to come (SIGUSR1): silent,
    # they are named after agent_timeout, at start-up too.
    died: set[int] = field(default_factory=set)
    # External plants (plant_watch.py): what else the start-up fault names of agents not
    # ready, and the fault of a sensor fallen silent while the run runs (or None).
    lacks: Callable[[list[int]], str] = lambda missing: ""
    sensor_fault: Callable[[RunClock, float], str | None] = lambda clock, now: None
    # One record per agent restart: agent, incarnation, ticks out, checkpoint resumed from.
    restarts: list[dict[str, Any]] = field(default_factory=list)
    overload: OverloadWatch = field(default_factory=OverloadWatch)  # realtime

    def __post_init__(self) -> None:
        # The agents' lag histograms bucket their batches together (runtime/lag.py).
        self.lag_pool = HistogramPool()
        self.agents = {
            i: AgentWatch(last_heard=self.started, lag=Histogram(pool=self.lag_pool))
            for i in self.ids
        }
        self._tick_started = self.started
        self._tick_sent = self.started  # realtime: when the last tick message went out

    @property
    def lockstep(self) -> bool:
        return self.clock_mode == "lockstep"

    def realtime_now(self, wall: float) -> float:
        """The supervisor's own simulated clock (realtime)."""
        return (wall - self.start_unix) * self.rtf if self.start_unix else 0.0

    # -- what the agents report ----------------------------------------------------------
    def on_state(
        self, agent_id: int, seq: int, now: float, wall: float, matched: bool, tick: int = -1
    ) -> list[Order]:
        watch = self.agents[agent_id]
        watch.state_seen = max(watch.state_seen, seq)
        watch.state_tick, watch.state_heard = max(watch.state_tick, tick), now
        return self.try_start(now, wall, matched) if self.tick < 0 else []

    def on_report(
        self, agent_id: int, msg: Any, now: float, wall: float, matched: bool
    ) -> list[Order]:
        """READY, WAITING or FINAL (Telemetry fields)."""
        watch = self.agents[agent_id]
        watch.last_heard = now
        if msg.tick == WAITING:
            watch.waiting_for = list(msg.waiting_for)
        elif msg.tick == FINAL:
            watch.final = final_links(msg)
            if self.stopping_since is not None and all(
                a.final is not None for a in self.agents.values()
            ):
                return self._end(EXIT_OK, "run completed")
        elif msg.tick == READY and getattr(msg, "incarnation", 0) > 0 and self.tick >= 0:
            # A respawned agent: its READY's stamp is its checkpoint's time (0: none).
            stamp = msg.stamp.sec + msg.stamp.nanosec * 1e-9
            self._restart(agent_id, int(msg.incarnation))["checkpoint_tick"] = (
                round(stamp / self.h) if stamp > 0 else None
            )
        elif msg.tick == READY:
            watch.waiting_for = []
            watch.ready = True
            watch.latest_seq = msg.latest_seq
            return self.try_start(now, wall, matched)
        return []

    def on_batch(self, agent_id: int, msg: Any, now: float, wall: float) -> list[Order]:
        """A trajectory batch: liveness and the agent's completed tick; in realtime also
        its clock readings."""
        watch = self.agents[agent_id]
        watch.last_heard = now
        if not self.lockstep:
            self.overload.member(agent_id, getattr(msg, "process_id", 0))
        if not len(msg.tick) or self.ended or self.tick < 0:
            return []
        first, last = int(msg.tick[0]), int(msg.tick[-1])
        restarted = getattr(msg, "incarnation", 0) > watch.incarnation
        if restarted and not self.lockstep:
            # A respawned agent's first batch: it resumes at its checkpoint's tick (or
            # joins at the current one) and catches up; outage = the ticks it was gone.
            due = int(msg.clock_seen[0] / self.h + 1e-9) - 1
            record = self._restart(agent_id, int(msg.incarnation))
            record.update(last_tick_before=watch.acked_tick, resumed_at_tick=first)
            record["outage_ticks"] = max(0, due - watch.acked_tick)
            watch.incarnation = int(msg.incarnation)
            watch.acked_tick = first - 1
        if first != watch.acked_tick + 1 or last - first + 1 != len(msg.tick):
            return self._fault(
                f"agent {agent_id} reported ticks {first}..{last} after tick {watch.acked_tick}"
            )
        watch.acked_tick = last
        watch.latest_seq = int(msg.latest_seq[-1])
        watch.waiting_for = []
        if self.lockstep:
            return self._follow_slowest(now)
        skew = watch.skew_estimator.add(self.realtime_now(wall) - msg.clock_now)
        watch.skew.add(skew)
        if not restarted:  # a catch-up's lags are the outage, recorded as such
            ticks = np.asarray(msg.tick, dtype=np.float64)
            lags = np.asarray(msg.clock_seen, dtype=np.float64) - (ticks + 1) * self.h
            watch.lag.add_many(lags)  # by the agent's own clock
            worst = float(lags.max())
            agent_wall = msg.clock_now / self.rtf
            pid, cpu = getattr(msg, "process_id", 0), getattr(msg, "process_cpu_s", 0.0)
            self.overload.on_batch(agent_id, pid, agent_wall, cpu, worst / self.rtf)
        # The others' median backlog only matters once this agent's skew exceeds the
        # tolerance: over every agent for every batch, it was 8 % of the supervisor's CPU
        # at N = 128 (py-spy).
        common = (
            backlog(a.skew_estimator.latest for i, a in self.agents.items() if i != agent_id)
            if skew > self.tolerance
            else 0.0
        )
        # Once the last tick is due, the clocks have done their work: a batch that comes
        # late then (a CI run, its host overloaded, at t = 47.6 s of 36) is no fault.
        ended = self.realtime_now(wall) >= self.n_ticks * self.h
        problem = None if ended else clock_fault(agent_id, watch, self.tolerance, common)
        if problem is not None:
            # The supervisor's own clock, not sim_now: its once-a-second update may be
            # behind (an N = 128 run on a slow host named a fault at "t = 0.000 s", 4.4 s in).
            return self._fault(f"{problem} (t = {self.realtime_now(wall):.3f} s)")
        return self._maybe_stop_realtime(now)

    def _restart(self, agent_id: int, incarnation: int) -> dict[str, Any]:
        """The record of agent ``agent_id``'s restart as ``incarnation`` (made once)."""
        for record in self.restarts:
            if record["agent"] == agent_id and record["incarnation"] == incarnation:
                return record
        record = {"agent": agent_id, "incarnation": incarnation, "t": self.sim_now}
        self.restarts.append(record)
        return record

    # -- the clock -----------------------------------------------------------------------
    def try_start(self, now: float, wall: float, matched: bool) -> list[Order]:
        """Start once every agent is ready and (the node says) every link is matched."""
        if self.tick >= 0 or self.ended or not matched:
            return []
        if not all(a.ready and a.state_seen >= 1 for a in self.agents.values()):
            return []
        self.running_since = now
        for watch in self.agents.values():
            watch.last_heard = now
        self.tick = 0
        out = [Running(f"{len(self.ids)} agents ready")]
        if self.lockstep:
            return out + self._grant(now)
        self.start_unix = wall + START_MARGIN_S
        self._tick_sent = now
        return [*out, SendTick(stop=False)]

    def _grant(self, now: float) -> list[Order]:
        """Lockstep: the agents may take ticks up to ``LOCKSTEP_LEAD_TICKS`` past the slowest."""
        self._tick_started = now
        self.horizon = self.tick + LOCKSTEP_LEAD_TICKS - 1
        return [SendTick(stop=False)]

    def _follow_slowest(self, now: float) -> list[Order]:
        """Lockstep: /clock to the slowest agent's completed tick; the horizon and the
        stop follow it."""
        done = min(a.acked_tick for a in self.agents.values())
        if done < self.tick or self.stopping_since is not None:
            return []
        self.tick = done + 1
        self._tick_started = now
        self.sim_now = self.tick * self.h
        out: list[Order] = [ClockTo(self.sim_now)]
        if self.tick >= self.n_ticks:
            return out + self._begin_stop(now)
        if self.tick > self.horizon - LOCKSTEP_LEAD_TICKS // 2 and self.horizon < self.n_ticks:
            out += self._grant(now)
        return out

    def on_clock_timer(self, now: float, wall: float) -> list[Order]:
        """Realtime, once per simulated second: /clock for tools, and the end of the run."""
        if self.ended or self.tick >= self.n_ticks or self.start_unix is None:
            return []
        self.tick = min(self.n_ticks, max(0, int(self.realtime_now(wall) / self.h + 1e-9)))
        self.sim_now = self.tick * self.h
        return [ClockTo(self.sim_now), *self._maybe_stop_realtime(now)]

    def _maybe_stop_realtime(self, now: float) -> list[Order]:
        last = self.n_ticks - 1
        if self.tick >= self.n_ticks and all(a.acked_tick == last for a in self.agents.values()):
            return self._begin_stop(now)
        return []

    def _begin_stop(self, now: float) -> list[Order]:
        """The last tick is done: stop the agents and wait for their final link reports."""
        if self.stopping_since is not None or self.ended:
            return []
        self.stopping_since = now
        return [SendTick(stop=True)]

    # -- watching and ending -------------------------------------------------------------
    def on_watchdog(self, now: float, wall: float, matched: bool) -> list[Order]:
        """Every 0.1 s: start-up, silence, stalls, the stop phase."""
        if self.ended:
            return []
        if self.tick < 0:
            out = self.try_start(now, wall, matched)
            if self.tick < 0 and (never := self._not_starting(now)):
                return self._fault(never)
            return out
        if silent := self.sensor_fault(self, now):
            return self._fault(silent)
        if self.stopping_since is not None:
            if now - self.stopping_since > self.agent_timeout:
                late = [i for i, a in self.agents.items() if a.final is None]
                return self._fault(f"agents {late} sent no final report after the stop tick")
            return []
        stall = diagnose_stall(
            self.agents,
            self.tick,
            now,
            self.agent_timeout + (0.0 if self.lockstep else self.respawn_grace),
            self.lockstep,
            self._tick_started,
        )
        if stall is not None:
            return self._fault(f"{stall} (tick {self.tick}, t = {self.tick * self.h:.3f} s)")
        if not self.lockstep and self.tick >= self.n_ticks:
            stale = [i for i, a in self.agents.items() if a.acked_tick != self.n_ticks - 1]
            if stale and now - max(a.last_heard for a in self.agents.values()) > 1.0:
                return self._fault(f"agents {stale} did not report the last tick")
        return self._heartbeat(now)

    def awaiting_final(self, now: float) -> list[int]:
        """Agents heard within ``agent_timeout`` that have not sent FINAL: alive, and
        perhaps without the stop tick yet (a dead agent, the fault itself, is not)."""
        return [
            i
            for i, a in self.agents.items()
            if a.final is None and now - a.last_heard < self.agent_timeout
        ]

    def _not_starting(self, now: float) -> str | None:
        """Why the run cannot start, once it cannot: the start-up timeout has passed, or
        agents that reported (every START_REPORT_S until tick 0) have been silent for as
        long as agents wait for a tick before they give up (6 x agent_timeout): they have
        left. A supervisor that waited out its longer start-up timeout for them left a
        netns run hanging, unnamed, for 90 s. (Silence for agent_timeout alone was too
        eager: a bench run at N = 64 had two agents silent for 30 s at start-up.)"""
        timed_out = now - self.started > self.startup_timeout
        patience = max(AGENT_PATIENCE * self.agent_timeout, 5 * START_REPORT_S)
        left = [  # an agent of a dead process: after agent_timeout, also one never heard
            i
            for i, a in self.agents.items()
            if (a.last_heard > self.started and now - a.last_heard > patience)
            or (i in self.died and now - a.last_heard > self.agent_timeout)
        ]
        missing = [i for i, a in self.agents.items() if not (a.ready and a.state_seen)]
        if not timed_out and not left:
            return None
        # What each says it lacks (its WAITING reports): whose first broadcast.
        named = missing if timed_out else sorted(set(missing) | set(left))
        lacking = "".join(
            f"; agent {i} has no first broadcast from {w.waiting_for}"
            for i, w in self.agents.items()
            if i in named and w.waiting_for
        )
        if timed_out and missing:
            why = f"not ready within the start-up timeout of {self.startup_timeout:.0f} s"
            return f"agents {missing} {why}{lacking}{self.lacks(missing)}"
        if timed_out:
            return "agents do not all subscribe to the tick topic"
        silent = self.agent_timeout if set(left) <= self.died else patience
        died = " (launch.sh saw their process die; its log says how)" * bool(self.died)
        return (
            f"agents {left} stopped answering during start-up: no report for "
            f"{silent:.1f} s{died}{lacking}{self.lacks(named)}"
        )

    def _heartbeat(self, now: float) -> list[Order]:
        """Realtime: the tick message again (the start time, the tick the clock is at)
        every ``REALTIME_HEARTBEAT * agent_timeout`` wall seconds. It is the agents'
        proof that the supervisor lives (they give up after 6 x ``agent_timeout`` without
        one), and it repeats the start for an agent that joins late."""
        if self.lockstep or self.start_unix is None:
            return []
        if now - self._tick_sent < REALTIME_HEARTBEAT * self.agent_timeout:
            return []
        self._tick_sent = now
        return [SendTick(stop=False)]

    def _fault(self, detail: str) -> list[Order]:
        return self._end(EXIT_FAULT, detail)

    def _end(self, code: int, detail: str) -> list[Order]:
        if self.ended:
            return []
        self.ended = True
        return [RunEnd(code, detail)]
