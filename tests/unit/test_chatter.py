"""No numerical chatter: long runs keep every agent's event rate low once settled.

The floor of ``step.NOISE_FLOOR`` stops rounding noise and the z solver's tolerance from
firing events once ``c1 exp(-gamma t)`` has decayed below them; a ``c0 > 0`` (the tuner
writes ``c0 = c0_comm = tol / 10``, Corollary 1 b) bounds the error and the event rate.
"""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
import pytest

from etoc_plant_sim.convergence import events_to_tolerance, max_error_series
from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict
from etoc_plant_sim.step import NOISE_FLOOR, floored
from etoc_plant_sim.twin import TwinResult, run_twin, run_twin_vectorised

ROOT = Path(__file__).resolve().parents[2]
TUNED = ROOT / "scenarios" / "paper_example_tuned.yaml"
WINDOW_S = 30.0
MAX_SHARE = 0.05  # of an agent's ticks in any window, per kind of event
TOL = 1e-3


def window_shares(res: TwinResult, start_s: float = 0.0) -> dict[str, float]:
    """Largest share of ticks with an event of each kind, over agents and 30 s windows."""
    w = round(WINDOW_S / res.h)
    first = round(start_s / res.h) // w
    n_windows = -(-res.n_ticks // w)
    worst = {}
    for kind in ("comm", "control"):
        cnt = collections.Counter(
            (e["agent"], e["tick"] // w) for e in res.events if e["kind"] == kind
        )
        worst[kind] = max(cnt[(i, k)] / w for i in res.agent_ids for k in range(first, n_windows))
    return worst


def test_the_floor_is_relative_for_large_values_and_absolute_near_zero():
    assert floored(0.0, 0.0) == NOISE_FLOOR
    assert floored(0.0, 1e6) == pytest.approx(NOISE_FLOOR * (1 + 1e6))
    assert floored(0.5, 1.0) == 0.5
    assert np.array_equal(
        floored(np.zeros(3), np.array([0.0, 1.0, 3.0])), NOISE_FLOOR * np.array([1.0, 2.0, 4.0])
    )


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_rounding_noise_fires_nothing_once_the_thresholds_have_decayed():
    # c0 = c0_comm = 0: from about 60 s the paper's thresholds are below 1e-13 and, without
    # the floor, 59 % of agent 3's ticks in 60-90 s were control updates fired by noise.
    sc = load_scenario(TUNED).with_params(c0=0.0, c0_comm=0.0)
    res = run_twin(sc, duration=150.0, sample_every=0, record_events=True)
    worst = window_shares(res, start_s=60.0)
    assert worst["comm"] <= MAX_SHARE and worst["control"] <= MAX_SHARE, worst


@pytest.mark.slow  # left out of the fast subset (README: Tests)
@pytest.mark.parametrize("seed", [1, 3])
def test_generated_scenarios_stay_calm_and_within_tolerance_for_600_s(seed):
    data = random_scenario_dict(5, seed=seed, h=0.01, duration=600.0)
    data["params"].update(c0=TOL / 10, c0_comm=TOL / 10)
    sc = scenario_from_dict(data, f"generated seed {seed}")
    res = run_twin_vectorised(sc)  # the reference run, bit for bit
    worst = window_shares(res)
    assert worst["comm"] <= MAX_SHARE and worst["control"] <= MAX_SHARE, worst
    settled = events_to_tolerance(res, TOL)
    assert settled["tick"] is not None and settled["t"] < 100.0
    _, err = max_error_series(res)
    assert err[settled["tick"] :].max() <= TOL


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_the_tuned_demo_file_stays_calm_and_within_tolerance_for_600_s():
    sc = load_scenario(TUNED)
    assert sc.params.c0 > 0 and sc.params.c0_comm > 0  # the tuner's tol / 10
    res = run_twin(sc, duration=600.0, sample_every=1, record_events=True)
    worst = window_shares(res)
    assert worst["comm"] <= MAX_SHARE and worst["control"] <= MAX_SHARE, worst
    settled = events_to_tolerance(res, TOL)
    assert settled["tick"] is not None
    _, err = max_error_series(res)
    assert err[settled["tick"] :].max() <= TOL
