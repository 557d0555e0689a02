"""Events needed to reach a tolerance: counts up to the time after which the error stays small.

Benchmarks compare trigger modes (and a distributed-optimisation peer) by the number of
broadcasts and control updates each agent needs before ``max_i |y_i - y*|`` enters the
band ``tol`` and never leaves it again. The "reach and stay" rule is
:func:`etoc_plant_sim.metrics.time_to_tolerance`; this module applies it to the worst
agent's error per tick and counts events up to that tick. Plain functions; no ROS, no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .metrics import time_to_tolerance
from .twin import TwinResult

__all__ = [
    "events_to_tolerance",
    "iterations_to_tolerance",
    "max_error_series",
    "settling_index",
]


def settling_index(err: Sequence[float], tol: float) -> int | None:
    """First index from which ``err <= tol`` holds at every later index (``None``: never).

    NaN counts as outside the band.
    """
    err = np.asarray(err, dtype=float)
    k = time_to_tolerance(np.arange(err.size, dtype=float), err, 0.0, tol)
    return None if k is None else int(k)


def max_error_series(result: TwinResult) -> tuple[np.ndarray, np.ndarray]:
    """``(ticks, max_i |y_i - y*|)`` at every sampled tick of ``result.trajectory``.

    Every agent must be sampled at every listed tick (``sample_every=1`` gives all ticks).
    """
    ids = {i: r for r, i in enumerate(result.agent_ids)}
    rows: dict[int, np.ndarray] = {}
    for s in result.trajectory:
        row = rows.setdefault(s["tick"], np.full(len(ids), np.nan))
        row[ids[s["agent"]]] = abs(s["y"] - result.y_star)
    ticks = np.array(sorted(rows), dtype=np.int64)
    err = np.array([np.max(rows[k]) if not np.isnan(rows[k]).any() else np.nan for k in ticks])
    return ticks, err


def events_to_tolerance(result: TwinResult, tol: float) -> dict:
    """Per agent broadcasts and control updates at ticks ``<=`` the settling tick.

    The settling tick is the first sampled tick from which ``max_i |y_i - y*| <= tol``
    holds up to the end of the run; the events at t = 0 count. Needs ``result.events``
    (``record_events=True``) and a trajectory sampled at every tick. Returns
    ``{"tick", "t", "broadcasts": {id: n}, "control_updates": {id: n}}``; ``tick`` is
    ``None`` (and the counts are ``None``) if the run never settles within ``tol``.
    """
    ticks, err = max_error_series(result)
    if ticks.size and np.any(np.diff(ticks) != 1):
        raise ValueError(
            "events_to_tolerance needs a trajectory sampled at every tick; "
            f"got gaps up to {int(np.diff(ticks).max())} ticks"
        )
    k = settling_index(err, tol)
    if k is None:
        return {"tick": None, "t": None, "broadcasts": None, "control_updates": None}
    tick = int(ticks[k])
    bc = {i: 0 for i in result.agent_ids}
    ctl = {i: 0 for i in result.agent_ids}
    for e in result.events:
        if e["tick"] <= tick:
            (bc if e["kind"] == "comm" else ctl)[e["agent"]] += 1
    return {"tick": tick, "t": tick * result.h, "broadcasts": bc, "control_updates": ctl}


def iterations_to_tolerance(estimates: np.ndarray, y_star: float, tol: float) -> int | None:
    """Iterations until every local estimate is, and stays, within ``tol`` of ``y*``.

    ``estimates[k, i]`` is agent i's estimate after k iterations (row 0: the initial
    values). With one broadcast per agent and iteration, the result is also the number of
    messages each agent sends. ``None`` if the last row is outside the band.
    """
    est = np.asarray(estimates, dtype=float)
    if est.ndim != 2:
        raise ValueError(f"estimates must be 2-D (iterations x agents); got shape {est.shape}")
    return settling_index(np.max(np.abs(est - y_star), axis=1), tol)
