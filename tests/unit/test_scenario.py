"""Scenario validation and seeded initial draws."""

import numpy as np
import pytest

from etoc_plant_sim.errors import GraphError, ModelError, ScenarioError
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict


def test_paper_example_loads(root):
    sc = load_scenario(root / "scenarios" / "paper_example.yaml")
    assert [a.id for a in sc.agents] == [1, 2, 3, 4]
    assert sc.params.n_ticks == 3000 and sc.params.h == 0.01
    assert sc.y_star == pytest.approx(0.6920630678382466, abs=1e-12)
    assert sc.in_weights(3) == {2: 1.0, 4: 1.0}


def test_printed_agent3_rejected(root):
    with pytest.raises(
        ModelError, match=r"paper_printed_agent3\.yaml: agent 3: regulator equations"
    ):
        load_scenario(root / "tests" / "data" / "paper_printed_agent3.yaml")


def test_draw_order_file_order_x0_z0_v0(paper_dict):
    sc = scenario_from_dict(paper_dict, "p")
    rng = np.random.default_rng(1)
    for a in sc.agents:  # file order == id order here
        np.testing.assert_array_equal(a.x0, rng.uniform(-5, 5, size=a.plant.order))
        assert a.z0 == rng.uniform(-5, 5)
        assert a.v0 == rng.uniform(-5, 5)


def test_given_values_consume_no_draws(paper_dict):
    paper_dict["agents"][0]["z0"] = 0.25
    sc = scenario_from_dict(paper_dict, "p")
    rng = np.random.default_rng(1)
    x0 = rng.uniform(-5, 5, size=1)
    v0 = rng.uniform(-5, 5)
    a1 = sc.agent(1)
    assert a1.z0 == 0.25 and a1.x0[0] == x0[0] and a1.v0 == v0


def test_edge_list_form_and_k1_given(two_agent):
    d = two_agent()
    d["graph"]["edges"] = [[1, 2, 0.5], [2, 1, 0.5]]
    d["agents"][0]["K1"] = [-2.0]
    sc = scenario_from_dict(d)
    assert sc.in_weights(2) == {1: 0.5}
    assert sc.agent(1).gains.K1[0] == -2.0 and not sc.agent(1).gains.K1_from_lqr


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (
            lambda d: d.update(parms={}),
            "<top level>: expected only keys .* got 'unknown key parms'",
        ),
        (lambda d: d["params"].update(alhpa=1), "params: expected only keys"),
        (lambda d: d["agents"][0].update(k1=[1]), r"agents\[0\]: expected only keys"),
        (lambda d: d["params"].pop("h"), "params: expected key 'h', got 'missing'"),
        (lambda d: d["params"].update(h=-1), "params.h: expected a number > 0"),
        (lambda d: d["params"].update(alpha="1"), "params.alpha: expected a finite number"),
        (lambda d: d["params"]["modes"].update(control="sometimes"), "params.modes.control"),
        (lambda d: d["agents"][0].update(id=0), r"agents\[0\].id: expected a positive integer"),
        (lambda d: d["agents"][1].update(id=1), "unique id"),
        (lambda d: d["agents"][0].update(A=[[1, 2]]), "square"),
        (lambda d: d["agents"][0].update(B=[1, 2]), r"agents\[0\].B: expected 1 entries"),
        (lambda d: d["agents"][0].update(cost="os.system('x')"), "not allowed"),
        (lambda d: d["graph"].update(edges=["1 => 2"]), r"graph.edges\[0\]: expected 'j -> i'"),
        (lambda d: d.update(initial={"seed": -1}), "initial.seed"),
        (lambda d: d.update(agents=[]), "agents: expected a non-empty list"),
    ],
)
def test_invalid_scenarios(mutate, match, two_agent):
    d = two_agent()
    mutate(d)
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(d, "s.yaml")


def test_graph_errors(two_agent):
    d = two_agent()
    d["graph"]["edges"] = ["1 -> 2"]
    with pytest.raises(GraphError, match="strongly connected"):
        scenario_from_dict(d)


def test_yaml_error_names_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("agents: [\n")
    with pytest.raises(ScenarioError, match=r"bad\.yaml: not valid YAML"):
        load_scenario(p)
