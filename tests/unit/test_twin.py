"""In-process twin: convergence, invariants, event bookkeeping, vectorised variant."""

import numpy as np
import pytest

from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict
from etoc_plant_sim.twin import run_twin, run_twin_vectorised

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


def _event_ticks(r) -> dict[tuple[int, str], list[int]]:
    out: dict[tuple[int, str], list[int]] = {}
    for e in r.events:
        out.setdefault((e["agent"], e["kind"]), []).append(e["tick"])
    return out


def _first_divergent_tick(a, b) -> int | None:
    """The first tick at which some agent's comm or control ticks differ (None: never)."""
    ta, tb = _event_ticks(a), _event_ticks(b)
    first = None
    for key in ta.keys() | tb.keys():
        la, lb = ta.get(key, []), tb.get(key, [])
        diff = [min(x, y) for x, y in zip(la, lb, strict=False) if x != y]
        if not diff and len(la) != len(lb):
            diff = [max(la, lb, key=len)[min(len(la), len(lb))]]
        if diff:
            first = diff[0] if first is None else min(first, diff[0])
    return first


def _max_state_gap(a, b, before: int | None = None) -> float:
    """Largest |difference| in x, y, z, v, u over the trajectory samples (before a tick)."""
    gap = 0.0
    for ra, rb in zip(a.trajectory, b.trajectory, strict=True):
        assert (ra["tick"], ra["agent"]) == (rb["tick"], rb["agent"])
        if before is not None and ra["tick"] >= before:
            break
        gap = max(gap, *(abs(ra[f] - rb[f]) for f in "yzvu"))
        gap = max(gap, *(abs(p - q) for p, q in zip(ra["x"], rb["x"], strict=True)))
    return gap


def _agreement_case(name, paper_dict, root):
    if name == "paper":
        return scenario_from_dict(paper_dict, "p"), 30.0
    if name == "fast_consensus":
        return load_scenario(root / "tests" / "data" / "fast_consensus.yaml"), 40.0
    return scenario_from_dict(random_scenario_dict(16, seed=0, duration=10.0)), 10.0


AGREEMENT_CASES = ("paper", "fast_consensus", "random16")


@pytest.mark.parametrize("name", AGREEMENT_CASES)
def test_vectorised_is_the_reference_bit_for_bit_without_exact_quadratics(name, paper_dict, root):
    """Same formulas, same order: every event, every sample equal to the last bit."""
    sc, duration = _agreement_case(name, paper_dict, root)
    ref = run_twin(sc, duration=duration)
    vec = run_twin_vectorised(sc, duration=duration, exact_quadratic=False)
    assert vec.events == ref.events
    assert vec.trajectory == ref.trajectory
    assert vec.summary() == ref.summary()


# Measured (this machine, h = 10 ms) with the exact linear z update of the quadratic costs,
# against the reference's Dormand-Prince to rtol = atol = 1e-10 per step: that is the one
# float-level difference left, and it grows through the closed loop until a trigger test
# falls the other way (docs/design.md#per-agent-event-counts-are-chaotic). Measured: first
# divergent event tick; largest gap in x, y, z, v, u before it; over the whole run.
# - paper, 30 s: none; 8.0e-7 (a 120 s run first diverges at tick 4923, 49 s).
# - fast_consensus, 40 s: tick 2655 (26.6 s); 3.8e-7; 1.7e-4 (u held from different
#   ticks); totals 508 vs 507 broadcasts, 117 vs 117 control updates; final gap 9.1e-8.
# - random16 (seed 0), 10 s: none; 1.0e-9 (a 60 s run first diverges at tick 2944).
AGREEMENT_BOUNDS = {  # name: (no divergence before tick, gap before it, gap over the run)
    "paper": (3000, 5e-6, 5e-6),
    "fast_consensus": (2000, 3e-6, 2e-3),
    "random16": (1000, 1e-8, 1e-8),
}


@pytest.mark.parametrize("name", AGREEMENT_CASES)
def test_vectorised_agrees_with_the_reference(name, paper_dict, root):
    sc, duration = _agreement_case(name, paper_dict, root)
    ref = run_twin(sc, duration=duration)
    vec = run_twin_vectorised(sc, duration=duration)
    no_divergence_before, gap_before, gap_all = AGREEMENT_BOUNDS[name]
    first = _first_divergent_tick(ref, vec)
    assert first is None or first >= no_divergence_before, first
    if first is None:  # identical tick lists: so are the per-agent counts
        assert vec.comm_counts == ref.comm_counts and vec.control_counts == ref.control_counts
    for counts in ("comm_counts", "control_counts"):
        tr, tv = sum(getattr(ref, counts).values()), sum(getattr(vec, counts).values())
        assert abs(tr - tv) <= 0.03 * tr, (counts, tr, tv)
    assert _max_state_gap(ref, vec, before=first) <= gap_before
    assert _max_state_gap(ref, vec) <= gap_all
    assert vec.max_abs_error == pytest.approx(ref.max_abs_error, abs=gap_before)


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
