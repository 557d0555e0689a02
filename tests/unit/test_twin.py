"""In-process twin: convergence, invariants, event bookkeeping, vectorised variant."""

import numpy as np
import pytest

from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict
from etoc_plant_sim.twin import run_twin, run_twin_vectorised
from tests.support.marks import fast_first

PERIODIC = {"communication": "periodic", "control": "periodic"}


def test_periodic_generator_converges_to_y_star(paper_dict):
    paper_dict["params"]["modes"] = PERIODIC
    sc = scenario_from_dict(paper_dict, "p")
    r = run_twin(sc, duration=60, sample_every=0, record_events=False)
    assert r.max_abs_error < 1e-9
    for i in r.agent_ids:
        assert r.final[i]["z"] == pytest.approx(sc.y_star, abs=1e-9)
        assert r.comm_counts[i] == r.control_counts[i] == 6001  # n_ticks + 1


def test_sum_v_conserved_under_event_comm(paper_dict):
    sc = scenario_from_dict(paper_dict, "p")
    r = run_twin(sc, duration=10, sample_every=1)
    v0 = sum(a.v0 for a in sc.agents)
    by_tick = {}
    for row in r.trajectory:
        by_tick.setdefault(row["tick"], 0.0)
        by_tick[row["tick"]] += row["v"]
    assert max(abs(s - v0) for s in by_tick.values()) < 1e-11
    assert sum(r.comm_counts.values()) < 0.5 * 4 * 1001  # events, not every tick


@pytest.mark.parametrize("twin", [run_twin, run_twin_vectorised])
def test_events_match_counts_and_intervals(paper_dict, twin):
    sc = scenario_from_dict(paper_dict, "p")
    r = twin(sc, duration=5)
    assert len(r.trajectory) == 4 * 501
    for i in r.agent_ids:
        for kind, counts, gaps in (
            ("comm", r.comm_counts, r.min_comm_interval),
            ("control", r.control_counts, r.min_control_interval),
        ):
            ticks = [e["tick"] for e in r.events if e["agent"] == i and e["kind"] == kind]
            assert ticks[0] == 0 and len(ticks) == counts[i]
            assert gaps[i] == pytest.approx(min(np.diff(ticks)) * sc.params.h)


def test_twin_is_deterministic(paper_dict):
    sc = scenario_from_dict(paper_dict, "p")
    a = run_twin(sc, duration=3)
    b = run_twin(sc, duration=3)
    assert a.events == b.events and a.trajectory == b.trajectory


def _agreement_case(name, paper_dict, root):
    if name == "paper":
        return scenario_from_dict(paper_dict, "p"), 30.0
    if name == "fast_consensus":
        return load_scenario(root / "tests" / "data" / "fast_consensus.yaml"), 40.0
    if name == "orders1to4":  # mixed orders up to 4: stacked by order (stack.py), not padded
        return scenario_from_dict(random_scenario_dict(24, seed=3, orders=(1, 4))), 4.0
    return scenario_from_dict(random_scenario_dict(16, seed=0, duration=10.0)), 10.0


AGREEMENT_CASES = ("orders1to4", "paper", "fast_consensus", "random16")


@pytest.mark.parametrize("name", fast_first(AGREEMENT_CASES))
def test_vectorised_is_the_reference_bit_for_bit(name, paper_dict, root):
    """Same formulas, same order, the same exact update for the quadratic costs: every
    event, every sample equal to the last bit."""
    sc, duration = _agreement_case(name, paper_dict, root)
    ref = run_twin(sc, duration=duration)
    vec = run_twin_vectorised(sc, duration=duration)
    assert vec.events == ref.events
    assert vec.trajectory == ref.trajectory
    assert vec.summary() == ref.summary()


def test_vectorised_periodic_matches_closely(paper_dict):
    paper_dict["params"]["modes"] = PERIODIC
    sc = scenario_from_dict(paper_dict, "p")
    ref = run_twin(sc, duration=5, sample_every=50, record_events=False)
    vec = run_twin_vectorised(sc, duration=5, sample_every=50, record_events=False)
    for a, b in zip(ref.trajectory, vec.trajectory, strict=True):
        np.testing.assert_allclose(a["x"], b["x"], atol=1e-8)
        assert a["z"] == pytest.approx(b["z"], abs=1e-8)
    assert ref.comm_counts == vec.comm_counts


def test_vectorised_quadratic_exact_path(two_agent):
    sc = scenario_from_dict(two_agent(duration=5.0, modes=PERIODIC))
    ref = run_twin(sc, sample_every=0, record_events=False)
    vec = run_twin_vectorised(sc, sample_every=0, record_events=False)
    for i in ref.agent_ids:
        assert ref.final[i]["z"] == pytest.approx(vec.final[i]["z"], abs=1e-9)
    assert ref.comm_counts == vec.comm_counts and ref.control_counts == vec.control_counts


def test_overrides(paper_dict):
    sc = scenario_from_dict(paper_dict, "p")
    r = run_twin(sc, duration=0.5, h=0.05, sample_every=0, record_events=False)
    assert r.n_ticks == 10 and r.t_final == pytest.approx(0.5)
