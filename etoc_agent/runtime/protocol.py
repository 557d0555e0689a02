"""One agent's side of the clock protocol, as a state machine with no ROS in it.

Inputs are decoded messages (anything with the fields of the ``.msg`` files) and times;
each method returns the messages to publish, as :class:`Publish` records. The agent node
only wires these to rclpy, so lockstep and realtime behaviour is tested without DDS
(tests/test_protocol.py).

Lockstep: the agent broadcasts at t = 0 and reports READY once it holds every
in-neighbour's first broadcast. The supervisor's tick 0 starts the run; from then on the
agents pace each other (a decentralised barrier): after tick k an agent publishes its
events and an acknowledgement ``(id, k, seq)``, and it advances over tick k + 1 once it
holds, from every in-neighbour j, j's acknowledgement of tick k and exactly the
broadcast with the sequence number it names (sequence 1 for tick 0). The supervisor's
tick messages grant a horizon, the last tick an agent may take, which it moves on as the
slowest agent completes ticks (``LOCKSTEP_LEAD_TICKS``).

Realtime: a tick-0 message announces the wall time of t = 0 and the real-time factor;
the agent then takes tick k at the absolute due time start + (k + 1) h / rtf on its own
clock (:meth:`AgentProtocol.next_due`) with whatever broadcasts have arrived. A
respawned agent resumes from its checkpoint instead (:meth:`AgentProtocol.resume`).

Either way the per-tick reports are collected into batches (:class:`Batch`), published
every ``LOCKSTEP_BATCH_TICKS`` ticks in lockstep (and whenever the agent reaches the
horizon or the last tick: they are how the supervisor learns each agent's completed
tick), about once per simulated second in realtime, and at least every
``agent_timeout / 4`` wall seconds so that a batch doubles as liveness. The stop message
ends the run: the agent flushes its batch, waits up to ``FINAL_WAIT_S`` for the announced
last broadcasts, and reports FINAL with its link counters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any, Literal, NamedTuple

from etoc_agent.runtime.contracts import (
    AGENT_PATIENCE,
    BATCH_SIM_S,
    FINAL_WAIT_S,
    HEARTBEAT_S,
    LOCKSTEP_BATCH_TICKS,
    START_REPORT_S,
)
from etoc_agent.runtime.faults import Fault
from etoc_agent.runtime.inbox import Inbox, LinkCounters
from etoc_agent.runtime.sensing import Sensing
from etoc_plant_sim.step import AgentStep, StepOutput, threshold

__all__ = [
    "FINAL",
    "READY",
    "WAITING",
    "AgentProtocol",
    "Batch",
    "Publish",
    "PublishKind",
    "Report",
    "Row",
]

# Report codes, as in Telemetry.msg.
READY, FINAL, WAITING = -1, -2, -3


class Row(NamedTuple):
    """One tick's report: the state after tick ``tick`` (at t_{tick+1}). A named tuple:
    made every tick, and a frozen dataclass cost 2.0 us to make against 0.43 (timeit)."""

    tick: int
    out: StepOutput
    clock_seen: float
    compute_seconds: float
    comm_events: int
    control_events: int
    # An external plant (runtime/sensing.py): the sample this tick used and what came.
    sample_age: float = math.nan
    residual: float = math.nan
    samples: int = 0
    residual_over: int = 0


@dataclass(frozen=True)
class Batch:
    rows: tuple[Row, ...]
    clock_now: float


@dataclass(frozen=True)
class Report:
    """READY, WAITING or FINAL (rare; on the telemetry topic)."""

    code: int
    out: StepOutput
    counts: tuple[int, int]
    links: dict[int, LinkCounters]
    waiting_for: tuple[int, ...] = ()


# What an agent publishes, and what ``data`` then is: "state" a StepOutput (a broadcast),
# "control" (control events so far, StepOutput), "ack" (tick, seq), "report" a Report,
# "batch" a Batch, "checkpoint" what a respawned agent resumes from (written to a file,
# not published), "dropped" a line naming an invalid message (logged, not published),
# "command" the input u (a float) for an external plant's actuator topic.
# A closed set: the agent node matches every kind, so a new one fails the type check.
PublishKind = Literal[
    "state", "control", "ack", "report", "batch", "checkpoint", "dropped", "command"
]


@dataclass(frozen=True)
class Publish:
    kind: PublishKind
    data: Any


@dataclass
class _Realtime:
    start_unix: float
    rtf: float


@dataclass
class AgentProtocol:
    """Agent ``step.id``'s protocol state; ``done`` once the run has ended for it."""

    step: AgentStep
    n_ticks: int
    clock_mode: str
    agent_timeout: float
    fault: Fault | None = None
    now: float = 0.0  # monotonic seconds of the last input
    done: bool = False
    failed: str | None = None
    comm_events: int = 0
    control_events: int = 0
    incarnation: int = 0  # 0 at the first start, one more per respawn (launch.sh --respawn)
    checkpointing: bool = False  # realtime: a checkpoint with every batch (checkpoint.py)
    sensing: Sensing | None = None  # an external plant: x from its samples (sensing.py)
    _rows: list[Row] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.id = self.step.id
        self.h = self.step.params.h
        self.neighbours = self.step.in_neighbours
        mine = self.fault if self.fault is not None and self.fault.agent == self.id else None
        self.mine = mine
        self.inbox = Inbox(
            self.neighbours, mine if mine and mine.kind in ("drop", "delay") else None
        )
        self.freeze_at = mine.at_time if mine and mine.kind == "freeze" else math.inf
        self.clock_offset = mine.offset if mine and mine.kind == "skew" else 0.0
        # Lockstep batches are what tells the supervisor how far each agent has got (it
        # does not listen to the per-tick acknowledgements), so they come often enough
        # for it to move the horizon on before anyone reaches it.
        self.batch_ticks = (
            LOCKSTEP_BATCH_TICKS
            if self.clock_mode == "lockstep"
            else max(1, round(BATCH_SIM_S / self.h))
        )
        self.batch_wall = self.agent_timeout / 4
        # Realtime: each agent flushes on ticks of its own phase, so the agents' batches
        # (and the supervisor's work on them) spread over the batch period instead of
        # all falling on the same tick. Lockstep has none: its batches pace the horizon.
        self._flush_phase = (
            None if self.clock_mode == "lockstep" else (self.id * 37) % self.batch_ticks
        )
        self.silence_timeout = self.agent_timeout * AGENT_PATIENCE
        self._horizon = -1  # lockstep: the last tick the supervisor has granted
        self._acks: dict[int, dict[int, int]] = {j: {} for j in self.neighbours}
        self._waiting_since: float | None = None
        self._stop: Any = None
        self._stop_deadline = 0.0
        self._ready_sent = False
        self._last_start_report = self.now
        self._last_heard = self.now
        self._last_flush = self.now
        self._realtime: _Realtime | None = None
        self._last_out: StepOutput | None = None
        self._fresh_join = False  # respawned without a checkpoint: join at the current tick
        self._hold_flush = False  # realtime: a catch-up in progress flushes once at its end
        self._flush_due = False
        self._batches = 0  # sent so far (a resumed agent's first one ends its catch-up)
        # An external plant gets its t = 0 input at t = 0 of the run, not when the agent
        # starts (seconds earlier, while the others start): it would run on it meanwhile.
        self._command_pending = False
        self._sensor_named = False

    @property
    def frozen(self) -> bool:
        return self.step.tick * self.h >= self.freeze_at

    def clock(self, wall: float) -> float:
        """This agent's own simulated clock at Unix time ``wall`` (realtime; else nan)."""
        rt = self._realtime
        return math.nan if rt is None else (wall - rt.start_unix) * rt.rtf + self.clock_offset

    # -- inputs ---------------------------------------------------------------------------
    def start(self, now: float) -> list[Publish]:
        """t = 0: broadcast, first control, and READY if the neighbours' firsts are in."""
        self.now = self._last_heard = self._last_flush = now
        if self.sensing is not None:
            assert self.sensing.newest is not None, "an external plant starts on its first sample"
            self.step.x = self.sensing.newest.x.copy()
            self._command_pending = True
        return self._events(self.step.start()) + self._maybe_ready()

    def resume(self, now: float, checkpoint: dict[str, Any] | None) -> list[Publish]:
        """Realtime, a respawned agent (``incarnation`` > 0), instead of :meth:`start`:
        from ``checkpoint`` (``checkpoint.read``) if there is one, else from the initial
        state, joining at the current tick once the start time is known. It broadcasts
        its generator state at once (a new incarnation: receivers take it as news) and
        reports READY, whose stamp is the checkpoint's time (0: none) for the recorder."""
        from etoc_agent.runtime.checkpoint import restore

        self.now = self._last_heard = self._last_flush = now
        self._ready_sent = True  # the run is under way: no start handshake
        s = self.step
        if self.sensing is not None:  # the plant kept running: its held input is unknown
            self.sensing.residuals.reset()
        if checkpoint is None:
            out = self._events(s.start())
            self._fresh_join = True
            for link in self.inbox.links.values():
                link.rebase = True
        else:
            s.start()
            restore(self, checkpoint)
            # What the neighbours hold of it may be newer than the checkpoint: broadcast.
            s._zt, s._vt = s.z, s.v
            s.seq += 1
            t, p = s.tick * self.h, s.params
            comm = threshold(p.c0_comm, p.c1_comm, p.gamma_comm, t)
            control = threshold(p.c0, p.c1, p.gamma, t)
            out = self._events(s._output(t, (True, False), (0.0, comm, 0.0, control)))
        return [*out, Publish("report", self._report(READY))]

    def on_state(self, sender: int, msg: Any, now: float) -> list[Publish]:
        self.now = now
        why = self.inbox.offer(
            sender,
            msg.agent_id,
            msg.seq,
            msg.tick,
            msg.z,
            msg.v,
            getattr(msg, "incarnation", 0),
        )
        out = [Publish("dropped", f"dropped a state message on agent {sender}'s topic: {why}")]
        out = out if why is not None else []
        if not self._ready_sent:
            return out + self._maybe_ready()
        if self._stop is not None:
            return out + self._try_final()
        return out + self._advance_lockstep()

    def on_ack(self, sender: int, msg: Any, now: float) -> list[Publish]:
        """Lockstep: in-neighbour ``sender`` has completed tick ``msg.tick``."""
        self.now = now
        if msg.agent_id != sender:
            why = f"agent id {msg.agent_id} on agent {sender}'s acknowledgement topic"
            return [Publish("dropped", f"dropped an acknowledgement: {why}")]
        self._acks[sender][msg.tick] = msg.seq
        return self._advance_lockstep()

    def on_tick(self, msg: Any, now: float, wall: float) -> list[Publish]:
        self.now = self._last_heard = now
        if self.frozen or self.done:
            return []
        if msg.stop:
            self._stop = msg
            self._stop_deadline = now + FINAL_WAIT_S
            return self._flush(wall) + self._try_final()
        if self.clock_mode == "realtime":
            if self._realtime is None and msg.start_unix > 0:
                self._realtime = _Realtime(msg.start_unix, msg.real_time_factor)
            return self.on_clock(now, wall)
        self._horizon = max(self._horizon, msg.tick)
        return self._advance_lockstep()

    def on_clock(self, now: float, wall: float) -> list[Publish]:
        """Realtime: take every tick that is due on this agent's own clock (the agents of
        a process take theirs together: ``process_clock.py``, through the same parts)."""
        out = self.clock_begin(now, wall)
        if out is None:
            return []
        while (due := self.due_tick(wall)) is not None:
            k, values, clock = due
            out += self.advance(k, values, clock, wall)
            self.took_tick(k)
        return out + self.clock_end(wall)

    def clock_begin(self, now: float, wall: float) -> list[Publish] | None:
        """The start of a realtime wake: None if the agent takes no ticks now."""
        self.now = now
        if self._realtime is None or self.done or self._stop is not None:
            return None
        out: list[Publish] = []
        if self._command_pending and self.clock(wall) >= 0.0:
            self._command_pending = False
            out += self._command(self.step.u, wall)
        if self._fresh_join:  # no checkpoint: skip what was missed, from the initial state
            self._fresh_join = False
            self.step.tick = min(self.n_ticks, max(0, int(self.clock(wall) / self.h + 1e-9)))
        self._hold_flush = True
        return out

    def due_tick(self, wall: float) -> tuple[int, dict[int, tuple[float, float]], float] | None:
        """The next tick if it is due by ``wall``: ``(k, the broadcasts in effect, clock)``."""
        if self.step.tick >= self.n_ticks or self.frozen:
            return None
        clock = self.clock(wall)
        k = self.step.tick
        if (k + 1) * self.h > clock + 1e-9:
            return None
        values = self.inbox.in_effect(k)  # None: respawned, a broadcast is on its way
        return None if values is None else (k, values, clock)

    def took_tick(self, k: int) -> None:
        self.inbox.prune_all(k)

    def clock_end(self, wall: float) -> list[Publish]:
        """The end of a realtime wake: the batch, once (a catch-up after a respawn ends in
        one batch whose last tick is on time; at the last tick, without waiting for the
        batch period)."""
        self._hold_flush = False
        if self._rows and (self._flush_due or self.step.tick >= self.n_ticks):
            return self._flush(wall)
        return []

    @property
    def resuming(self) -> bool:
        """A respawned agent before its first batch: its catch-up is one batch (the
        supervisor takes that batch's lags as the outage, not as lag)."""
        return self.incarnation > 0 and self._batches == 0

    def next_due(self) -> float | None:
        """Realtime: the Unix time at which this agent's next tick falls due on its own
        clock, ``start + ((k + 1) h - offset) / rtf``; None when no tick is to come. The
        process wakes at these absolute times (no free-running timer: no phase offset)."""
        rt = self._realtime
        if rt is None or self.done or self._stop is not None or self.step.tick >= self.n_ticks:
            return None
        if self.frozen:
            return None
        if self._command_pending:
            return rt.start_unix - self.clock_offset / rt.rtf
        return rt.start_unix + ((self.step.tick + 1) * self.h - self.clock_offset) / rt.rtf

    def on_heartbeat(self, now: float, wall: float) -> list[Publish]:
        """Every HEARTBEAT_S wall seconds: WAITING reports, the FINAL deadline, liveness."""
        self.now = now
        if self.frozen or self.done:
            return []
        if now - self._last_heard > self.silence_timeout:
            self.failed = (
                f"agent {self.id}: no tick from the supervisor for {self.silence_timeout:.0f} s"
            )
            self.done = True
            return []
        if self._stop is not None:
            return self._try_final()
        out = self._start_report(now) + self._sensor_silence(wall)
        if self._rows and now - self._last_flush >= self.batch_wall:
            out += self._flush(wall)
        since = self._waiting_since
        if since is not None and now - since > HEARTBEAT_S:
            out.append(Publish("report", self._report(WAITING, self._missing())))
        return out

    def _wanted(self, k: int) -> dict[int, int] | None:
        """Sequence numbers in effect on tick ``k``, once every in-neighbour has said."""
        if k == 0:
            return {j: 1 for j in self.neighbours}
        wanted = {}
        for j in self.neighbours:
            seq = self._acks[j].get(k - 1)
            if seq is None:
                return None
            wanted[j] = seq
        return wanted

    def _missing(self) -> tuple[int, ...]:
        k = self.step.tick
        acked = [j for j in self.neighbours if k == 0 or (k - 1) in self._acks[j]]
        wanted = self._wanted(k) or {}
        return tuple(
            j
            for j in self.neighbours
            if j not in acked or self.inbox.links[j].last_seq < wanted.get(j, 0)
        )

    def _start_report(self, now: float) -> list[Publish]:
        """Until the supervisor's tick 0, every ``START_REPORT_S``: READY again, or WAITING
        with the in-neighbours whose first broadcast has not come. A READY the supervisor
        never took (an N = 4 lockstep run waited for one until its agents gave up) or a
        first broadcast that never came would otherwise hold the start, unnamed, for the
        whole start-up timeout; a respawned agent joins a run under way and has no start."""
        waiting = self._horizon < 0 and self._realtime is None and self.incarnation == 0
        if not waiting or self._last_out is None or now - self._last_start_report < START_REPORT_S:
            return []
        self._last_start_report = now
        if self._ready_sent:
            return [Publish("report", self._report(READY))]
        return [Publish("report", self._report(WAITING, self.inbox.without_first()))]

    # -- stepping -------------------------------------------------------------------------
    def _maybe_ready(self) -> list[Publish]:
        if self._ready_sent or self._last_out is None or not self.inbox.has_first():
            return []
        self._ready_sent = True
        return [Publish("report", self._report(READY))]

    @staticmethod
    def _announced(tick: Any) -> dict[int, int]:
        return dict(zip(tick.agent_ids, tick.latest_seq, strict=True))

    def _advance_lockstep(self) -> list[Publish]:
        """Take every tick whose in-neighbours' acknowledgements and broadcasts are in."""
        out: list[Publish] = []
        while (
            self.step.tick <= self._horizon
            and self.clock_mode == "lockstep"
            and self.step.tick < self.n_ticks
            and not self.frozen
            and not self.done
        ):
            k = self.step.tick
            wanted = self._wanted(k)
            values = {}
            for j in self.neighbours:
                value = None if wanted is None else self.inbox.value(j, wanted[j], k)
                if value is None:  # wait for that exact broadcast; a later one must not be used
                    if self._waiting_since is None:
                        self._waiting_since = self.now
                    return out
                values[j] = value
            self._waiting_since = None
            took = self.advance(k, values, math.nan, math.nan)
            # The ack right after the broadcast it names, before the control update and
            # the batch, which only the supervisor reads: the out-neighbours' next tick
            # waits for the ack alone.
            ahead = 1 if took and took[0].kind == "state" else 0
            out += [*took[:ahead], Publish("ack", (k, self.step.seq)), *took[ahead:]]
            for j in self.neighbours:
                self.inbox.prune(j, k)
                self._acks[j].pop(k - 1, None)
        at_horizon = self.step.tick > min(self._horizon, self.n_ticks - 1)
        if self.clock_mode == "lockstep" and self._rows and at_horizon:
            out += self._flush(math.nan)  # the supervisor must know, to move the horizon on
        return out

    def advance(
        self, k: int, values: dict[int, tuple[float, float]], clock: float, wall: float
    ) -> list[Publish]:
        """Tick ``k`` with the broadcasts in effect ``values``: the step, then :meth:`stepped`."""
        began = perf_counter()
        sensed: tuple = ()
        if self.sensing is not None:
            sensed = self.sensing.take(wall)
            out = self.step.advance(k, values, sensed[0])
        else:
            out = self.step.advance(k, values)
        return self.stepped(k, out, perf_counter() - began, clock, wall, sensed)

    def stepped(
        self, k: int, out: StepOutput, took: float, clock: float, wall: float, sensed: tuple = ()
    ) -> list[Publish]:
        """After tick ``k``'s step (``took`` seconds): its events, its row, the batch."""
        events = self._events(out)
        if sensed and out.control:
            events += self._command(out.u, wall)
        row = Row(
            k,
            out,
            out.t if math.isnan(clock) else clock,
            took,
            self.comm_events,
            self.control_events,
            *sensed[1:],
        )
        self._rows.append(row)
        phase = self._flush_phase  # realtime only: lockstep batches as before
        if len(self._rows) >= self.batch_ticks or (
            phase is not None and (k + 1 + phase) % self.batch_ticks == 0
        ):
            if self._hold_flush:
                self._flush_due = True
            else:
                events += self._flush(wall)
        return events

    def _command(self, u: float, wall: float) -> list[Publish]:
        """The input for an external plant's actuator: only on a control event."""
        assert self.sensing is not None
        self.sensing.command(wall, u)
        return [Publish("command", u)]

    def _sensor_silence(self, wall: float) -> list[Publish]:
        """Logged once: the supervisor, which records the sensor too, ends the run on it."""
        s = self.sensing
        if s is None or self._sensor_named or self._realtime is None:
            return []
        silent = s.silent_for(wall)
        if silent <= s.link.sensor_timeout:
            return []
        self._sensor_named = True
        return [
            Publish(
                "dropped",
                f"agent {self.id}'s plant: no state for {silent:.2f} s on {s.link.state_topic}",
            )
        ]

    def _events(self, out: StepOutput) -> list[Publish]:
        self._last_out = out
        found = []
        if out.broadcast:
            self.comm_events += 1
            found.append(Publish("state", out))
        if out.control:
            self.control_events += 1
            found.append(Publish("control", (self.control_events, out)))
        return found

    def _flush(self, wall: float) -> list[Publish]:
        self._last_flush = self.now
        self._flush_due = False
        if not self._rows:
            return []
        self._batches += 1
        rows, self._rows = tuple(self._rows), []
        clock = self.clock(wall)
        out = [Publish("batch", Batch(rows, rows[-1].out.t if math.isnan(clock) else clock))]
        if self.checkpointing and self.clock_mode == "realtime":
            from etoc_agent.runtime.checkpoint import capture

            out.append(Publish("checkpoint", capture(self)))
        return out

    def _report(self, code: int, waiting_for: tuple[int, ...] = ()) -> Report:
        assert self._last_out is not None, "a report before the first step"
        return Report(
            code,
            self._last_out,
            (self.comm_events, self.control_events),
            self.inbox.links,
            waiting_for,
        )

    def _try_final(self) -> list[Publish]:
        """After the stop tick: once every announced last broadcast is in, report FINAL."""
        wanted = self._announced(self._stop)
        missing = self.inbox.missing({j: wanted.get(j, 0) for j in self.neighbours})
        if missing and self.now < self._stop_deadline:
            return []
        self.done = True
        return [Publish("report", self._report(FINAL, tuple(missing)))]
