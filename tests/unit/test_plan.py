"""The resolved plan: exact against the scenario, safe to evaluate, and lean to import."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from etoc_plant_sim.errors import ScenarioError
from etoc_plant_sim.expr import compile_expression
from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.plan import RunPlan, make_step, plan_from_scenario
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict
from etoc_plant_sim.step import AgentStep
from tests.support.deploy import FAST, PAPER, ROOT

THEOREM = ROOT / "scenarios" / "paper_example_theorem.yaml"


def _scenarios():
    yield load_scenario(PAPER)
    yield load_scenario(THEOREM).with_params(duration=1.0)
    yield load_scenario(FAST)
    yield scenario_from_dict(random_scenario_dict(12, seed=3, h=0.01, duration=2.0))
    data = yaml.safe_load(FAST.read_text())
    data["agents"][0]["cost"] = "(s + 2)**2 / 3 + exp(s / 10) + sqrt(s**2 + 1) + s * atan(s)"
    yield scenario_from_dict(data)


@pytest.mark.parametrize("scenario", list(_scenarios()), ids=lambda s: s.name)
def test_a_step_from_the_plan_is_bit_for_bit_the_scenarios(scenario):
    plan = RunPlan.from_json(plan_from_scenario(scenario).to_json())
    ours = {a.id: make_step(plan, a.id) for a in scenario.agents}
    theirs = {
        a.id: AgentStep(a, scenario.params, scenario.in_weights(a.id)) for a in scenario.agents
    }
    for steps in (ours, theirs):
        for s in steps.values():
            s.start()
    for k in range(min(scenario.params.n_ticks, 200)):
        outs = []
        for steps in (ours, theirs):
            held = {i: s.broadcast_value for i, s in steps.items()}
            outs.append(
                {i: s.advance(k, {j: held[j] for j in s.in_neighbours}) for i, s in steps.items()}
            )
        for i in ours:
            a, b = outs[0][i], outs[1][i]
            assert (a.z, a.v, a.u, a.y, a.broadcast, a.control) == (
                b.z,
                b.v,
                b.u,
                b.y,
                b.broadcast,
                b.control,
            ), f"agent {i}, tick {k}"
            assert np.array_equal(a.x, b.x)


def test_the_gradient_text_equals_the_lambdified_gradient_everywhere():
    for scenario in _scenarios():
        plan = plan_from_scenario(scenario)
        for spec in scenario.agents:
            grad = compile_expression(plan.agent(spec.id).grad)
            for s in np.linspace(-50, 50, 1001):
                assert grad(float(s)) == spec.cost.grad(float(s))


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os').system('true')",
        "s.__class__",
        "(lambda: 1)()",
        "open('x')",
        "[s for s in ()]",
        "eval('1')",
        "x + 1",
        "s if",
    ],
)
def test_an_expression_off_the_whitelist_is_refused(text):
    with pytest.raises(ScenarioError, match="expression"):
        compile_expression(text)


def test_a_bad_plan_names_the_field():
    good = json.loads(plan_from_scenario(load_scenario(FAST)).to_json())
    with pytest.raises(ScenarioError, match="format: expected 'etoc-plan/1'"):
        RunPlan.from_json(json.dumps({**good, "format": "x"}), "/etoc/plan")
    bad = json.loads(json.dumps(good))
    del bad["agents"][1]["ad"]
    with pytest.raises(ScenarioError, match=r"/etoc/plan: agents\[1\]: not a valid plan"):
        RunPlan.from_json(json.dumps(bad), "/etoc/plan")
    bad = json.loads(json.dumps(good))
    bad["agents"][0]["grad"] = "__import__('os')"
    with pytest.raises(ScenarioError, match="not allowed"):
        RunPlan.from_json(json.dumps(bad))
    with pytest.raises(ScenarioError, match="no agent with id 99"):
        RunPlan.from_json(json.dumps(good)).agent(99)
