"""Audit of Assumptions 1-3 and the Lemma 1 / Theorem 1 conditions."""

import pytest

from etoc_plant_sim.audit import audit, audit_interval, hessian_bounds
from etoc_plant_sim.cost import parse_cost
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict


def _by_prefix(report, prefix):
    found = [c for c in report.conditions if c.name.startswith(prefix)]
    assert found, prefix
    return found


def test_paper_example_fails_lemma1_and_gamma(root):
    r = audit(load_scenario(root / "scenarios" / "paper_example.yaml"))
    failing = r.failing()
    assert any(n.startswith("Lemma 1: alpha") for n in failing)
    assert any(n.startswith("Lemma 1: beta >= 104.6") for n in failing)
    assert any(n.startswith("Theorem 1: 0 < gamma < 0.0908") for n in failing)
    assert all(c.holds for c in _by_prefix(r, "A2")) and all(c.holds for c in _by_prefix(r, "A3"))
    a1 = _by_prefix(r, "A1 agent 2")[0]
    assert a1.values["unbounded"] and "holds only on this interval" in a1.detail
    assert not _by_prefix(r, "A1 agent 1")[0].values["unbounded"]
    assert (
        r.interval
        == (-15.0, 15.0)
        == audit_interval(load_scenario(root / "scenarios" / "paper_example.yaml"))
    )


def test_theorem_scenario_only_beta_fails(root):
    r = audit(load_scenario(root / "scenarios" / "paper_example_theorem.yaml"))
    assert r.interval == (-0.5, 2.0)
    assert [n.split(" >=")[0] for n in r.failing()] == ["Lemma 1: beta"]


def test_hessian_bounds_bounded_cost():
    lo, hi, grows = hessian_bounds(parse_cost("log(exp(-0.1*s)+exp(0.3*s))+s**2"), (-10, 10))
    assert 2.0 < lo <= hi <= 2.04 + 1e-12 and not grows


def test_periodic_comm_uses_corollary(two_agent):
    d = two_agent(modes={"communication": "periodic", "control": "event"}, eta=0.5)
    r = audit(scenario_from_dict(d))
    names = [c.name for c in r.conditions]
    assert not any("gamma_comm" in n for n in names)
    g = _by_prefix(r, "Theorem 1: 0 < gamma <")[0]
    assert "Corollary 1" in g.detail
    assert r.to_dict()["conditions"][0]["name"] == names[0]


@pytest.mark.parametrize("eta", [None, 0.5])
def test_eta_reporting(two_agent, eta):
    d = two_agent()
    if eta is not None:
        d["params"]["eta"] = eta
    r = audit(scenario_from_dict(d))
    alpha = _by_prefix(r, "Lemma 1: alpha")[0]
    assert ("(given)" in alpha.detail) == (eta is not None)
