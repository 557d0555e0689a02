"""The stacked step (``etoc_plant_sim/stack.py``) is each agent's scalar step, bit for bit."""

import math

import numpy as np
import pytest

from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict
from etoc_plant_sim.stack import StepStack
from etoc_plant_sim.step import AgentStep
from tests.support.marks import fast_first

FIELDS = ("tick", "t", "y", "z", "v", "u", "broadcast", "seq", "control")
FIELDS += ("comm_error", "comm_threshold", "control_error", "control_threshold")


def _cases(root):
    yield "paper", load_scenario(root / "scenarios" / "paper_example.yaml")  # non-quadratic
    yield "theorem", load_scenario(root / "scenarios" / "paper_example_theorem.yaml")
    yield "random24", scenario_from_dict(random_scenario_dict(24, seed=3, orders=(1, 4)))
    periodic = random_scenario_dict(8, seed=5)
    periodic["params"]["modes"] = {"communication": "periodic", "control": "event"}
    yield "periodic", scenario_from_dict(periodic)


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("case", fast_first(["random24", "paper", "theorem", "periodic"]))
def test_a_stack_of_some_agents_is_their_scalar_steps(case, root):
    """Both runs tick every agent, each from the broadcasts in effect; the stack holds
    every other agent (the rest take scalar ticks, as the agents of another process):
    every output field and the state the steps keep are equal to the last bit."""
    sc = dict(_cases(root))[case]
    p = sc.params
    ticks = min(p.n_ticks, 400)
    ref = [AgentStep(a, p, sc.in_weights(a.id)) for a in sc.agents]
    new = [AgentStep(a, p, sc.in_weights(a.id)) for a in sc.agents]
    for s in ref + new:
        s.start()
    lanes = new[::2]
    stack = StepStack(lanes)
    outs_seen = 0
    for k in range(ticks):
        held_ref = {s.id: s.broadcast_value for s in ref}
        held_new = {s.id: s.broadcast_value for s in new}
        assert held_ref == held_new
        want = {s.id: s.advance(k, {j: held_ref[j] for j in s.in_neighbours}) for s in ref}
        got = dict(
            zip(
                (s.id for s in lanes),
                stack.advance(k, [{j: held_new[j] for j in s.in_neighbours} for s in lanes]),
                strict=True,
            )
        )
        for s in new[1::2]:
            got[s.id] = s.advance(k, {j: held_new[j] for j in s.in_neighbours})
        for i, w in want.items():
            g = got[i]
            assert all(_same(getattr(g, f), getattr(w, f)) for f in FIELDS), (case, k, i)
            assert np.array_equal(g.x, w.x)
            outs_seen += 1
    for a, b in zip(ref, new, strict=True):
        assert (a.z, a.v, a.u, a._zt, a._vt, a.seq, a.tick, a._dt) == (
            b.z, b.v, b.u, b._zt, b._vt, b.seq, b.tick, b._dt
        )  # fmt: skip
        assert np.array_equal(a.x, b.x)
    assert outs_seen == ticks * len(sc.agents)
    assert sum(o.broadcast for o in want.values()) >= 0  # the run got this far


def test_a_scalar_tick_between_stacked_ones_is_taken_in(root):
    """The steps stay the state's home: a lane ticked on its own is read back next time."""
    sc = scenario_from_dict(random_scenario_dict(6, seed=1))
    p = sc.params
    ref = [AgentStep(a, p, sc.in_weights(a.id)) for a in sc.agents]
    new = [AgentStep(a, p, sc.in_weights(a.id)) for a in sc.agents]
    for s in ref + new:
        s.start()
    stack = StepStack(new)
    for k in range(60):
        held = {s.id: s.broadcast_value for s in ref}
        values = [{j: held[j] for j in s.in_neighbours} for s in new]
        want = [s.advance(k, v) for s, v in zip(ref, values, strict=True)]
        if k % 7 == 3:
            got = [s.advance(k, v) for s, v in zip(new, values, strict=True)]
        else:
            got = stack.advance(k, values)
        assert [(o.z, o.v, o.u, o.seq) for o in got] == [(o.z, o.v, o.u, o.seq) for o in want]


def test_a_lane_at_another_tick_is_refused(root):
    sc = scenario_from_dict(random_scenario_dict(3, seed=2))
    steps = [AgentStep(a, sc.params, sc.in_weights(a.id)) for a in sc.agents]
    for s in steps:
        s.start()
    held = {s.id: s.broadcast_value for s in steps}
    steps[0].advance(0, {j: held[j] for j in steps[0].in_neighbours})
    with pytest.raises(ValueError, match="at tick 1, the stack at 0"):
        StepStack(steps).advance(0, [{j: held[j] for j in s.in_neighbours} for s in steps])


def test_lanes_without_in_neighbours_stack_too():
    """No slot at all (D = 0): the coupling sums are 0.0, as the scalar step's."""
    sc = scenario_from_dict(random_scenario_dict(3, seed=4))
    ref = [AgentStep(a, sc.params, {}) for a in sc.agents]
    new = [AgentStep(a, sc.params, {}) for a in sc.agents]
    for s in ref + new:
        s.start()
    stack = StepStack(new)
    for k in range(30):
        want = [s.advance(k, {}) for s in ref]
        got = stack.advance(k, [{} for _ in new])
        assert [(o.z, o.v, o.u, o.y) for o in got] == [(o.z, o.v, o.u, o.y) for o in want]
