"""Numbers that judge a run: time to tolerance, inter-event times, the periodic baseline.

The judging numbers of ``etoc report`` (over a recorded or twin run) and ``etoc compare``
(the twin in all four trigger modes); the counts and intervals they start from are
:mod:`etoc_plant_sim.summary`'s. Plain functions over arrays; no ROS, no I/O.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .scenario import MODES, Scenario
from .summary import inter_event_times, interval_stats
from .twin import TwinResult, run_twin

__all__ = [
    "TOLERANCES",
    "baseline_count",
    "compare_modes",
    "inter_event_times",
    "interval_stats",
    "time_to_tolerance",
    "twin_time_to_tolerance",
]

TOLERANCES = (1e-2, 1e-3)


def time_to_tolerance(
    t: Sequence[float], y: Sequence[float], y_star: float, tol: float
) -> float | None:
    """First sample time from which ``|y - y*| <= tol`` holds at every later sample.

    ``None`` if the last sample is outside the band (not reached, or left again), or if
    there are no samples. Samples must be in time order.
    """
    t = np.asarray(t, dtype=float)
    err = np.abs(np.asarray(y, dtype=float) - y_star)
    if err.size == 0:
        return None
    outside = np.flatnonzero(~(err <= tol))  # NaN counts as outside
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    return None if last == err.size - 1 else float(t[last + 1])


def baseline_count(n_ticks: int) -> int:
    """Events per agent of the time-scheduled baseline over ``n_ticks`` ticks.

    Both modes periodic at the same ``h``: one event at t = 0 and one at every tick,
    ``duration / h + 1``.
    """
    return int(n_ticks) + 1


def twin_time_to_tolerance(result: TwinResult, tol: float) -> dict[int, float | None]:
    """Per agent time to reach and stay within ``tol`` of ``y*`` (needs every tick sampled)."""
    rows: dict[int, tuple[list[float], list[float]]] = {i: ([], []) for i in result.agent_ids}
    for r in result.trajectory:
        ts, ys = rows[r["agent"]]
        ts.append(r["t"])
        ys.append(r["y"])
    return {i: time_to_tolerance(ts, ys, result.y_star, tol) for i, (ts, ys) in rows.items()}


def _worst(values: Sequence[float | None]) -> float | None:
    return None if any(v is None for v in values) else max(values)


def compare_modes(
    scenario: Scenario,
    duration: float | None = None,
    h: float | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, Any]:
    """The reference twin in all four trigger modes, same initial values; one JSON object.

    Modes are (communication, control) in ``event``/``periodic``; periodic/periodic is the
    time-scheduled baseline. Each row holds per-agent broadcasts and control updates, the
    final error ``max_i |y_i - y*|`` and, per tolerance, the time by which every agent has
    reached and stays within it (``None``: not reached).
    """
    base = scenario.with_overrides(duration, h)
    p = base.params
    rows = []
    for comm in MODES:
        for control in MODES:
            sc = base.with_params(comm_mode=comm, control_mode=control)
            label = f"{comm}/{control}"
            step = (lambda k, n, lab=label: progress(lab, k, n)) if progress else None
            res = run_twin(sc, progress=step, sample_every=1, record_events=False)
            to_tol = {tol: twin_time_to_tolerance(res, tol) for tol in TOLERANCES}
            rows.append(
                {
                    "communication": comm,
                    "control": control,
                    "agents": [
                        {
                            "id": i,
                            "broadcasts": res.comm_counts[i],
                            "control_updates": res.control_counts[i],
                            "final_error": abs(res.final[i]["y"] - res.y_star),
                            **{f"time_to_{tol:g}": to_tol[tol][i] for tol in TOLERANCES},
                        }
                        for i in res.agent_ids
                    ],
                    "broadcasts_total": sum(res.comm_counts.values()),
                    "control_updates_total": sum(res.control_counts.values()),
                    "max_abs_error": res.max_abs_error,
                    **{
                        f"time_to_{tol:g}": _worst(list(to_tol[tol].values())) for tol in TOLERANCES
                    },
                }
            )
    return {
        "scenario": base.name,
        "y_star": base.y_star,
        "h": p.h,
        "duration": p.duration,
        "n_ticks": p.n_ticks,
        "baseline_per_agent": baseline_count(p.n_ticks),
        "agent_ids": [a.id for a in base.agents],
        "modes": rows,
    }
