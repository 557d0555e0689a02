"""Events until the error stays below a tolerance: hand-checked tiny cases."""

from __future__ import annotations

import numpy as np
import pytest

from etoc_plant_sim.convergence import (
    events_to_tolerance,
    iterations_to_tolerance,
    max_error_series,
    settling_index,
)
from etoc_plant_sim.twin import TwinResult


def _result(ys: dict[int, list[float]], events: list[tuple[int, int, str]]) -> TwinResult:
    """Two agents, y* = 0, h = 0.5; ``ys[i][k]`` is agent i's output at tick k."""
    n_ticks = len(next(iter(ys.values()))) - 1
    res = TwinResult("tiny", 0.0, 0.5, n_ticks, tuple(sorted(ys)))
    for k in range(n_ticks + 1):
        for i in sorted(ys):
            res.trajectory.append({"tick": k, "t": 0.5 * k, "agent": i, "y": ys[i][k]})
    res.events = [
        {"tick": k, "t": 0.5 * k, "agent": i, "kind": kind, "z": 0, "v": 0, "u": 0}
        for k, i, kind in events
    ]
    return res


def test_settling_index_reach_and_stay():
    # enters the band at 1, leaves at 2, re-enters for good at 3
    assert settling_index([1.0, 0.01, 0.5, 0.01, 0.001], 0.1) == 3
    assert settling_index([0.01, 0.01], 0.1) == 0
    assert settling_index([0.01, 0.5], 0.1) is None
    assert settling_index([], 0.1) is None
    assert settling_index([1.0, np.nan, 0.0], 0.1) == 2


def test_max_error_series_takes_the_worst_agent():
    res = _result({1: [1.0, 0.0, 0.0], 2: [0.2, -0.3, 0.05]}, [])
    ticks, err = max_error_series(res)
    assert ticks.tolist() == [0, 1, 2]
    assert err.tolist() == pytest.approx([1.0, 0.3, 0.05])


def test_events_counted_up_to_the_settling_tick():
    # max error per tick: 1.0, 0.3, 0.05, 0.2, 0.05, 0.01 -> stays <= 0.1 from tick 4
    res = _result(
        {1: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2: [0.2, -0.3, 0.05, -0.2, 0.05, 0.01]},
        [
            (0, 1, "comm"),
            (0, 2, "comm"),
            (0, 1, "control"),
            (0, 2, "control"),
            (3, 2, "comm"),
            (4, 1, "comm"),  # at the settling tick: counts
            (5, 2, "comm"),  # after it: does not
            (5, 1, "control"),
        ],
    )
    out = events_to_tolerance(res, 0.1)
    assert out["tick"] == 4
    assert out["t"] == pytest.approx(2.0)
    assert out["broadcasts"] == {1: 2, 2: 2}
    assert out["control_updates"] == {1: 1, 2: 1}
    # a looser band is held from tick 1 on
    assert events_to_tolerance(res, 0.3)["broadcasts"] == {1: 1, 2: 1}


def test_events_to_tolerance_never_settled_and_gaps():
    res = _result({1: [1.0, 1.0], 2: [0.0, 0.0]}, [(0, 1, "comm")])
    assert events_to_tolerance(res, 0.1) == {
        "tick": None,
        "t": None,
        "broadcasts": None,
        "control_updates": None,
    }
    res.trajectory = [r for r in res.trajectory if r["tick"] != 1] + [
        {"tick": 2, "t": 1.0, "agent": i, "y": 0.0} for i in (1, 2)
    ]
    with pytest.raises(ValueError, match="sampled at every tick"):
        events_to_tolerance(res, 0.1)


def test_iterations_to_tolerance():
    est = np.array([[1.0, -1.0], [0.5, 0.05], [0.05, 0.2], [0.01, 0.02], [0.0, 0.0]]) + 2.0
    assert iterations_to_tolerance(est, 2.0, 0.1) == 3
    assert iterations_to_tolerance(est, 2.0, 0.5) == 1
    assert iterations_to_tolerance(est, 3.0, 0.1) is None
    with pytest.raises(ValueError, match="2-D"):
        iterations_to_tolerance(np.zeros(3), 0.0, 0.1)
