"""The clock protocol as a state machine, driven without DDS: lockstep equals the twin,
realtime steps on the agent's own clock, and the supervisor's checks name the agent."""

from __future__ import annotations

import math
from collections import deque
from types import SimpleNamespace

import numpy as np
import pytest

from etoc_agent.runtime.contracts import BATCH_SIM_S, LOCKSTEP_BATCH_TICKS, START_REPORT_S
from etoc_agent.runtime.faults import parse_fault
from etoc_agent.runtime.protocol import FINAL, READY, WAITING, AgentProtocol
from etoc_agent.runtime.watch import AgentWatch, clock_fault
from etoc_plant_sim.plan import RunPlan, make_step, plan_from_scenario
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.twin import run_twin
from tests.support.deploy import FAST, PAPER

DURATION = 2.0


def _plan(path, duration=DURATION) -> RunPlan:
    plan = plan_from_scenario(load_scenario(path).with_params(duration=duration))
    return RunPlan.from_json(plan.to_json())  # what an agent gets over the wire


def _agents(plan: RunPlan, mode: str = "lockstep", fault: str = "") -> dict[int, AgentProtocol]:
    f = parse_fault(fault, set(plan.ids))
    return {
        i: AgentProtocol(make_step(plan, i), plan.params.n_ticks, mode, 5.0, f) for i in plan.ids
    }


class Wire:
    """Delivers what the agents publish, in publication order, as a DDS bus would."""

    def __init__(self, agents: dict[int, AgentProtocol]) -> None:
        self.agents = agents
        self.published: list[tuple[int, str, object]] = []
        self.latest = {i: 0 for i in agents}
        self.acks: dict[int, int] = {}
        self.wall = 0.0  # the wall time now, for what the supervisor measures on receipt
        self.received_at: list[float] = []
        self._queue: deque = deque()
        self._busy = False

    def send(self, sender: int, outs) -> None:
        self._queue.extend((sender, out) for out in outs)
        if self._busy:
            return
        self._busy = True
        while self._queue:
            self._deliver(*self._queue.popleft())
        self._busy = False

    def _deliver(self, sender: int, out) -> None:
        self.published.append((sender, out.kind, out.data))
        self.received_at.append(self.wall)
        receivers = [(i, a) for i, a in self.agents.items() if sender in a.neighbours]
        if out.kind == "state":
            d = out.data
            msg = SimpleNamespace(agent_id=sender, seq=d.seq, tick=d.tick, z=d.z, v=d.v)
            for i, a in receivers:
                self.send(i, a.on_state(sender, msg, 0.0))
        elif out.kind == "ack":
            self.acks[sender] = out.data[0]
            self.latest[sender] = out.data[1]
            msg = SimpleNamespace(agent_id=sender, tick=out.data[0], seq=out.data[1])
            for i, a in receivers:
                self.send(i, a.on_ack(sender, msg, 0.0))
        elif out.kind == "report" and out.data.code == READY:
            self.latest[sender] = out.data.out.seq

    def tick(self, k: int, stop: bool = False, start_unix: float = 0.0) -> SimpleNamespace:
        ids = sorted(self.agents)
        return SimpleNamespace(
            tick=k,
            agent_ids=ids,
            latest_seq=[self.latest[i] for i in ids],
            stop=stop,
            start_unix=start_unix,
            real_time_factor=1.0 if start_unix else 0.0,
        )

    def kinds(self, kind: str) -> list[tuple[int, object]]:
        return [(s, d) for s, k, d in self.published if k == kind]


def _run_lockstep(plan: RunPlan) -> Wire:
    agents = _agents(plan)
    wire = Wire(agents)
    for i, a in agents.items():
        wire.send(i, a.start(0.0))
    assert len(wire.kinds("report")) == len(agents)  # everyone READY
    go = wire.tick(plan.params.n_ticks)
    for i, a in agents.items():  # the run starts; the agents pace each other
        wire.send(i, a.on_tick(go, 0.0, 0.0))
    last = plan.params.n_ticks - 1
    assert wire.acks == {i: last for i in agents}
    assert len(wire.kinds("ack")) == len(agents) * plan.params.n_ticks
    stop = wire.tick(plan.params.n_ticks, stop=True)
    for i, a in agents.items():
        wire.send(i, a.on_tick(stop, 0.0, 0.0))
    assert all(a.done and a.failed is None for a in agents.values())
    return wire


@pytest.mark.parametrize("path", [PAPER, FAST])
def test_lockstep_equals_the_twin_event_for_event(path):
    plan = _plan(path)
    wire = _run_lockstep(plan)
    twin = run_twin(load_scenario(path), duration=DURATION)
    for i in plan.ids:
        comm = [o.tick for s, o in wire.kinds("state") if s == i]
        ctrl = [o.tick for s, (_, o) in wire.kinds("control") if s == i]
        assert comm == [e["tick"] for e in twin.events if e["agent"] == i and e["kind"] == "comm"]
        assert ctrl == [
            e["tick"] for e in twin.events if e["agent"] == i and e["kind"] == "control"
        ]
        rows = [r for s, b in wire.kinds("batch") if s == i for r in b.rows]
        assert [r.tick for r in rows] == list(range(plan.params.n_ticks))
        assert rows[-1].out.z == twin.final[i]["z"]
    finals = [r for _, r in wire.kinds("report") if r.code == FINAL]
    assert len(finals) == len(plan.ids) and all(not r.waiting_for for r in finals)


def test_batches_come_every_16_ticks_in_lockstep_and_once_per_simulated_second_in_realtime():
    plan = _plan(FAST)
    wire = _run_lockstep(plan)
    per_agent = len(wire.kinds("batch")) / len(plan.ids)
    assert per_agent == math.ceil(plan.params.n_ticks / LOCKSTEP_BATCH_TICKS)

    plan, agents, wire = _realtime()
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(0, start_unix=1000.0), 0.0, 999.9))
    for wall in np.arange(1000.0, 1000.0 + DURATION + 0.5, 0.01):  # the agents' timer
        for i, a in agents.items():
            wire.send(i, a.on_clock(0.0, wall))
    per_agent = len(wire.kinds("batch")) / len(plan.ids)
    assert per_agent == pytest.approx(DURATION / BATCH_SIM_S, abs=1)


def test_a_tick_waits_for_the_acknowledged_broadcast_and_reports_waiting():
    plan = _plan(PAPER)
    a = _agents(plan)[2]  # hears agent 1 only
    a.start(0.0)
    outs = a.on_state(1, SimpleNamespace(agent_id=1, seq=1, tick=0, z=0.0, v=0.0), 0.0)
    assert [o.data.code for o in outs] == [READY]
    go = SimpleNamespace(tick=10**6, stop=False, start_unix=0.0, real_time_factor=0.0)
    outs = a.on_tick(go, 0.0, 0.0)
    assert ("ack", (0, a.step.seq)) in [(o.kind, o.data) for o in outs]
    assert a.step.tick == 1
    # Tick 1 needs agent 1's acknowledgement of tick 0, then the broadcast it names.
    assert a.on_ack(1, SimpleNamespace(agent_id=1, tick=0, seq=2), 0.1) == []
    outs = a.on_heartbeat(1.0, 0.0)
    assert [(o.data.code, o.data.waiting_for) for o in outs if o.kind == "report"] == [
        (WAITING, (1,))
    ]
    outs = a.on_state(1, SimpleNamespace(agent_id=1, seq=2, tick=1, z=0.5, v=0.0), 1.2)
    assert ("ack", (1, a.step.seq)) in [(o.kind, o.data) for o in outs]
    assert a.step.tick == 2


def test_until_tick_0_an_agent_repeats_ready_or_names_the_first_broadcast_it_lacks():
    """A READY the supervisor never took held an N = 4 lockstep start until the agents
    gave up: before tick 0 an agent says again, every START_REPORT_S, where it stands."""
    plan = _plan(PAPER)
    a = _agents(plan)[2]  # hears agent 1 only
    a.start(0.0)

    def reports(now: float) -> list[tuple[int, tuple[int, ...]]]:
        outs = a.on_heartbeat(now, 0.0)
        return [(o.data.code, o.data.waiting_for) for o in outs if o.kind == "report"]

    assert reports(START_REPORT_S / 2) == []
    assert reports(START_REPORT_S) == [(WAITING, (1,))]
    first = SimpleNamespace(agent_id=1, seq=1, tick=0, z=0.0, v=0.0)
    assert [o.data.code for o in a.on_state(1, first, 1.1)] == [READY]
    assert reports(1.5) == []
    assert reports(2.0) == [(READY, ())]
    go = SimpleNamespace(tick=10**6, stop=False, start_unix=0.0, real_time_factor=0.0)
    a.on_tick(go, 2.1, 0.0)
    assert all(code != READY for code, _ in reports(3.5))  # started: no more READY


def test_a_later_broadcast_that_is_already_in_is_not_used_early():
    plan = _plan(PAPER)
    go = SimpleNamespace(tick=10**6, stop=False, start_unix=0.0, real_time_factor=0.0)
    first = SimpleNamespace(agent_id=1, seq=1, tick=0, z=0.0, v=0.0)
    second = SimpleNamespace(agent_id=1, seq=2, tick=1, z=0.5, v=0.0)
    third = SimpleNamespace(agent_id=1, seq=3, tick=2, z=9.0, v=9.0)
    ack = SimpleNamespace(agent_id=1, tick=0, seq=2)
    zs = []
    for states in ([first, second], [first, second, third]):
        a = _agents(plan)[2]
        a.start(0.0)
        for m in states:
            a.on_state(1, m, 0.0)
        a.on_tick(go, 0.0, 0.0)
        outs = a.on_ack(1, ack, 0.0)
        zs.append([o.data.z for o in outs if o.kind == "state"] or [a.step.z])
    assert zs[0] == zs[1]


def test_an_acknowledgement_with_a_wrong_id_is_dropped():
    a = _agents(_plan(PAPER))[2]
    a.start(0.0)
    outs = a.on_ack(1, SimpleNamespace(agent_id=9, tick=0, seq=2), 0.0)
    assert [o.kind for o in outs] == ["dropped"] and "agent id 9" in outs[0].data


def _realtime(fault: str = "") -> tuple[RunPlan, dict[int, AgentProtocol], Wire]:
    plan = _plan(FAST)
    agents = _agents(plan, "realtime", fault)
    wire = Wire(agents)
    for i, a in agents.items():
        wire.send(i, a.start(0.0))
    return plan, agents, wire


def test_realtime_steps_on_the_agents_own_clock_from_the_announced_start():
    plan, agents, wire = _realtime()
    start = 1000.0
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(0, start_unix=start), 0.0, start - 0.1))
    assert all(a.step.tick == 0 for a in agents.values())  # t = 0 is still ahead
    for i, a in agents.items():
        wire.send(i, a.on_clock(0.0, start + 0.5049))
    assert all(a.step.tick == 50 for a in agents.values())
    for i, a in agents.items():
        wire.send(i, a.on_clock(0.0, start + 100.0))  # far later: stops at the last tick
    assert all(a.step.tick == plan.params.n_ticks for a in agents.values())
    assert not wire.kinds("ack")  # no per-tick acknowledgements in realtime
    batches = wire.kinds("batch")
    assert {r.tick for _, b in batches for r in b.rows} == set(range(plan.params.n_ticks))
    assert all(b.clock_now == pytest.approx(100.0) for _, b in batches[-len(agents) :])


def test_a_skewed_agent_clock_is_named_by_the_supervisor_check():
    plan, agents, wire = _realtime("skew:2:-3")
    start = 1000.0
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(0, start_unix=start), 0.0, start))
    for n in range(1, 501):  # 5 s, the timer firing every h of wall time
        for i, a in agents.items():
            wire.wall = start + n * plan.params.h
            wire.send(i, a.on_clock(0.0, wire.wall))
    watches = {i: AgentWatch() for i in agents}
    received = [
        t for (_, k, _), t in zip(wire.published, wire.received_at, strict=True) if k == "batch"
    ]
    for (i, batch), wall in zip(wire.kinds("batch"), received, strict=True):
        skew = (wall - start) - batch.clock_now  # the supervisor's clock minus the agent's
        watches[i].skew.add(watches[i].skew_estimator.add(skew))
        h = plan.params.h
        for r in batch.rows:
            watches[i].lag.add(r.clock_seen - (r.tick + 1) * h)
    assert clock_fault(1, watches[1], 1.0) is None and clock_fault(3, watches[3], 1.0) is None
    assert "agent 2's clock drifts: +3.000 s" in clock_fault(2, watches[2], 1.0)


def test_a_lagging_agent_is_named():
    watch = AgentWatch()
    watch.skew_estimator.add(0.01)
    for lag in (0.02, 2.5):
        watch.lag.add(lag)
    assert "agent 7 falls behind the clock" in clock_fault(7, watch, 1.0)


def test_no_agent_runs_past_the_granted_horizon():
    plan = _plan(FAST)
    agents = _agents(plan)
    wire = Wire(agents)
    for i, a in agents.items():
        wire.send(i, a.start(0.0))
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(31), 0.0, 0.0))
    assert all(a.step.tick == 32 for a in agents.values())  # ticks 0..31 taken
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(40), 0.0, 0.0))
    assert all(a.step.tick == 41 for a in agents.values())


def test_realtime_agents_wake_at_the_announced_due_times_whenever_they_came_up():
    """t = 0 is the announced start, not when the agent's plan or tick came: the next due
    time is start + (k + 1) h / rtf on the agent's own clock (skewed agents included)."""
    plan, agents, wire = _realtime("skew:2:-3")
    h, start = plan.params.h, 1000.0
    assert all(a.next_due() is None for a in agents.values())  # no start announced yet
    for i, a in agents.items():  # agent 3 hears of the start late: no matter
        wire.send(
            i, a.on_tick(wire.tick(0, start_unix=start), 0.0, start + (0.3 if i == 3 else -0.1))
        )
    assert agents[1].next_due() == pytest.approx(start + h)
    assert agents[2].next_due() == pytest.approx(start + h + 3.0)  # its clock runs 3 s behind
    assert agents[3].step.tick == 30 and agents[3].next_due() == pytest.approx(start + 0.31)
    wire.send(1, agents[1].on_clock(0.0, start + 0.5049))
    assert agents[1].step.tick == 50 and agents[1].next_due() == pytest.approx(start + 0.51)
    wire.send(1, agents[1].on_clock(0.0, start + 100.0))
    assert agents[1].next_due() is None  # the last tick is taken
