"""Generated scenarios with non-quadratic costs, and the fast evaluator on them (issue 27)."""

from __future__ import annotations

import numpy as np
import pytest

from etoc_plant_sim import batch
from etoc_plant_sim.generate import COST_KINDS, random_scenario_dict
from etoc_plant_sim.scenario import scenario_from_dict
from etoc_plant_sim.tune import _fast_trials, evaluate, search_space

# Sane, untuned parameters (bench/tuning.py's GENERATED_PARAMS): they settle by 30 s.
SETTLING = {"beta": 7.0, "c1": 1.0, "gamma": 0.3, "c1_comm": 0.5, "gamma_comm": 0.4}


def _mixed(duration: float = 30.0):
    data = random_scenario_dict(
        5, seed=1, h=0.01, duration=duration, costs="mixed", params=SETTLING
    )
    return scenario_from_dict(data)


def test_mixed_costs_cycle_the_kinds_and_stay_strongly_convex():
    data = random_scenario_dict(10, seed=4, costs="mixed")
    sc = scenario_from_dict(data)
    quadratic = [a.cost.quadratic is not None for a in sc.agents]
    assert quadratic == [False, False, False, False, True] * 2
    s = np.linspace(-20, 20, 2001)
    for a in sc.agents:
        assert np.min(a.cost.hess_np(s)) >= 0.12  # q / 2 >= 0.25 / 2 at the least q
    assert np.isfinite(sc.y_star)


def test_quadratic_costs_are_the_default_and_a_bad_kind_is_named():
    sc = scenario_from_dict(random_scenario_dict(6, seed=4))
    assert all(a.cost.quadratic is not None for a in sc.agents)
    with pytest.raises(ValueError, match="costs: expected 'quadratic' or 'mixed'"):
        random_scenario_dict(3, costs="huber")
    assert set(COST_KINDS) >= {"pseudo_huber", "logistic", "quartic", "cosh"}


def test_substeps_follow_the_curvature_now_not_the_worst_of_the_range():
    sc = scenario_from_dict(random_scenario_dict(5, seed=1, costs="mixed"))
    hessians = [batch._raw_grad(a.cost.hess_expr) for a in sc.agents[:4]]
    alpha = np.array([[1.0], [1.0]])
    near = np.zeros((2, 4))
    far = np.full((2, 4), 8.0)
    assert batch._substeps(near, alpha, hessians, 0.01) == 1
    assert batch._substeps(far, alpha, hessians, 0.01) > 4
    lost = np.vstack([near[0], np.full(4, np.nan)])  # a lane that blew up counts for nothing
    assert batch._substeps(lost, alpha, hessians, 0.01) == 1


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_a_lane_that_runs_away_is_lost_and_the_others_are_unchanged():
    sc = _mixed(20.0)
    own = {n: float(getattr(sc.params, n)) for n in batch._PARAMS}
    wild = {**own, "alpha": 20.0, "beta": 50.0, "c1_comm": 10.0, "gamma_comm": 0.01}
    alone = batch.run_batch([sc], [own], 1e-2, 2000)
    both = batch.run_batch([sc], [own, wild], 1e-2, 2000)
    assert both.settle_tick[1] == -1 and both.final_error[1] == np.inf
    # The batch shares one substep count, which the wild lane raised until it was lost:
    # the other lane's figures move by rounding, not more.
    assert alone.settle_tick[0] >= 0 and abs(both.settle_tick[0] - alone.settle_tick[0]) <= 5
    assert abs(both.broadcasts[0] - alone.broadcasts[0]) <= 0.01 * alone.broadcasts[0]


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_fast_evaluator_agrees_with_the_reference_on_mixed_costs():
    """On random points of the search box that the fast evaluator finds settled, most
    agree with the reference: broadcasts within 5 %, settling within 1 s. Counts are
    chaotic in the z solver's error, so some points do not (docs/tuning.md)."""
    sc = _mixed()
    space = search_space(sc)
    lo, hi = np.array(space.lower), np.array(space.upper)
    rng = np.random.default_rng(0)
    floor = {"c0": 1e-3, "c0_comm": 1e-3}  # the tuner's, tol / 10
    points = [{**space.params(lo + (hi - lo) * rng.random(len(lo))), **floor} for _ in range(48)]
    fast = _fast_trials(batch.run_batch([sc], points, 1e-2, 3000), points, 1, 1e-2)
    agree = settled = 0
    for params, f in zip(points, fast, strict=True):
        if not f.feasible:
            continue
        settled += 1
        ref = evaluate([sc], params, 1e-2)
        agree += bool(
            ref.feasible
            and abs(f.broadcasts - ref.broadcasts) <= 0.05 * ref.broadcasts
            and abs(f.t_settle - ref.t_settle) <= 1.0
        )
    # Measured: 8 of 10 here, and 9 of 11 with the evaluator before issue 27 (substeps
    # from the worst curvature of the whole range, about 10x the CPU on these costs).
    assert settled >= 8 and agree >= 0.7 * settled, (agree, settled)


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_per_agent_threshold_scales_of_one_change_nothing_and_others_do():
    """bench/message_floor.py's instrument: a multiplier per agent on each threshold."""
    sc = scenario_from_dict(random_scenario_dict(6, seed=2, h=0.01, params=SETTLING))
    own = {n: float(getattr(sc.params, n)) for n in batch._PARAMS}
    plain = batch.run_batch([sc], [own, own], 1e-2, 1500)
    ones = batch.run_batch([sc], [own, own], 1e-2, 1500, [{"comm": np.ones(6)}, {}])
    assert np.array_equal(plain.broadcasts_run, ones.broadcasts_run)
    coarse = batch.run_batch([sc], [own, own], 1e-2, 1500, [{"comm": np.full(6, 4.0)}, {}])
    assert coarse.broadcasts_run[0] < coarse.broadcasts_run[1] == plain.broadcasts_run[1]
    with pytest.raises(ValueError, match="scales: 1 entries for 2 parameter sets"):
        batch.run_batch([sc], [own, own], 1e-2, 10, [{"comm": np.ones(6)}])
