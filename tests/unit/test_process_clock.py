"""A process's agents ticking together (``process_clock.py``) publish what each agent's own
``on_clock`` publishes, to the last bit: the same events, rows, batches and reports."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from etoc_agent.runtime.process_clock import STACKS_KEPT, ProcessClock
from etoc_agent.runtime.protocol import Batch, Row
from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.plan import RunPlan, make_step, plan_from_scenario
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict
from etoc_plant_sim.step import StepOutput
from tests.support.deploy import PAPER
from tests.support.marks import fast_first
from tests.unit.test_protocol import Wire, _agents

START = 1000.0


def _plan(case: str) -> RunPlan:
    if case == "paper":  # non-quadratic costs: integrate_z lanes
        sc = load_scenario(PAPER).with_params(duration=3.0)
    else:  # orders 1-4, quadratic: several stacks of one order each
        sc = scenario_from_dict(random_scenario_dict(12, seed=7, orders=(1, 4), duration=3.0))
    return RunPlan.from_json(plan_from_scenario(sc).to_json())


def _flat(value):
    """A published record as comparable data (a row's compute time is its own)."""
    if isinstance(value, StepOutput):
        return tuple(
            (k, v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(value).items()
        )
    if isinstance(value, Row):
        return tuple(
            _flat(v) for f, v in zip(Row._fields, value, strict=True) if f != "compute_seconds"
        )
    if isinstance(value, Batch):
        return (tuple(_flat(r) for r in value.rows), value.clock_now)
    if dataclasses.is_dataclass(value):  # a report, its links
        return tuple(_flat(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, dict):
        return tuple((k, _flat(v)) for k, v in value.items())
    if isinstance(value, tuple | list):
        return tuple(_flat(v) for v in value)
    return value


def _run(plan: RunPlan, fault: str, together: bool, walls: list[float]) -> Wire:
    agents = _agents(plan, "realtime", fault)
    wire = Wire(agents)
    for i, a in agents.items():
        wire.send(i, a.start(0.0))
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(0, start_unix=START), 0.0, START - 0.1))
    clock = ProcessClock(min_lanes=2)  # every tick with two lanes or more as a stack
    for wall in walls:
        wire.wall = wall
        if together:
            ids = list(agents)
            for i, out in zip(
                ids, clock.on_clock([agents[i] for i in ids], 0.0, wall), strict=True
            ):
                wire.send(i, out)
        else:  # one after the other; delivered after the wake (the local bus's queue)
            for i, out in [(i, a.on_clock(0.0, wall)) for i, a in agents.items()]:
                wire.send(i, out)
    stop = wire.tick(plan.params.n_ticks, stop=True)
    for i, a in agents.items():
        wire.send(i, a.on_tick(stop, 0.0, walls[-1]))
    assert len(clock._stacks) <= STACKS_KEPT
    return wire


@pytest.mark.parametrize("case", fast_first(["orders1to4", "paper"]))
@pytest.mark.parametrize("fault", fast_first(["", "skew:2:-0.05", "drop", "delay"], keep=2))
def test_ticking_together_publishes_what_each_agent_publishes(case, fault):
    plan = _plan(case)
    i = plan.ids[1]
    j = min(make_step(plan, i).in_neighbours)
    fault = {"drop": f"drop:{j}->{i}:0.3", "delay": f"delay:{j}->{i}:3"}.get(fault, fault)
    h = plan.params.h
    # Every h, with a late wake (a catch-up of 25 ticks) and a wake between due times.
    walls = [START + n * h for n in range(1, 120)] + [START + 1.45, START + 1.455]
    walls += [START + 1.5 + n * h for n in range(200)]
    ref = _run(plan, fault, False, walls)
    new = _run(plan, fault, True, walls)
    want = [[(k, _flat(d)) for s, k, d in ref.published if s == i] for i in plan.ids]
    got = [[(k, _flat(d)) for s, k, d in new.published if s == i] for i in plan.ids]
    for i, w, g in zip(plan.ids, want, got, strict=True):
        assert g == w, f"agent {i}"
    assert sum(k == "state" for s, k, _ in new.published) > len(plan.ids)  # events came
    assert all(
        len([1 for s, k, _ in new.published if s == i and k == "batch"]) >= 3 for i in plan.ids
    )


class _Ticking:
    """A wall clock that moves on by ``step`` each time it is read (a slow machine)."""

    def __init__(self, start: float, step: float) -> None:
        self.now, self.step = start, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


def test_a_long_catch_up_is_cut_into_wakes_whose_batches_go_out_in_between():
    plan = _plan("orders1to4")
    agents = _agents(plan, "realtime", "")
    wire = Wire(agents)
    for i, a in agents.items():
        wire.send(i, a.start(0.0))
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(0, start_unix=START), 0.0, START - 0.1))
    clock, wall = ProcessClock(min_lanes=2), START + 2.0  # 200 ticks due at once
    ids = list(agents)
    wakes: list[dict[int, int]] = []  # per wake, each agent's batches
    while any(a.step.tick < 200 for a in agents.values()) and len(wakes) < 100:
        outs = clock.on_clock([agents[i] for i in ids], 0.0, wall, _Ticking(wall, 0.002))
        wakes.append(
            {i: [p.kind for p in out].count("batch") for i, out in zip(ids, outs, strict=True)}
        )
        assert len({a.step.tick for a in agents.values()}) == 1  # the lanes keep together
    assert {a.step.tick for a in agents.values()} == {200}
    assert 4 <= len(wakes) < 100  # the budget ended each wake after about 25 ticks
    for i in ids:  # every agent's batches went out in several wakes, not all at the end
        assert sum(1 for w in wakes if w[i]) >= 2, [w[i] for w in wakes]


def test_a_respawned_agents_catch_up_is_one_wake_and_one_batch():
    plan = _plan("orders1to4")
    agents = _agents(plan, "realtime", "")
    wire = Wire(agents)
    for i, a in agents.items():
        a.incarnation = 1
        wire.send(i, a.resume(0.0, None))  # no checkpoint: joins at the current tick
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(0, start_unix=START), 0.0, START - 0.1))
    for a in agents.values():  # it joined at tick 0; now 2 s have passed
        a._fresh_join = False
    assert all(a.resuming for a in agents.values())
    ids = list(agents)
    outs = ProcessClock(min_lanes=2).on_clock(
        [agents[i] for i in ids], 0.0, START + 2.0, _Ticking(START, 0.01)
    )
    assert {a.step.tick for a in agents.values()} == {200}
    assert all([p.kind for p in out].count("batch") == 1 for out in outs)
    assert not any(a.resuming for a in agents.values())
