"""A run's per-agent numbers: its event counts, last output and shortest gaps.

``etoc simulate --json`` (the twin), ``etoc inspect`` (a bag) and ``etoc report`` (either)
all build their per-agent numbers with :func:`agent_summary` (``etoc report`` adds the
median and the baseline through the same :func:`interval_stats`) and the run's with
:func:`run_summary`, so the three never disagree on what a count or an interval is.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "agent_summary",
    "event_rate",
    "inter_event_times",
    "interval_stats",
    "min_interval",
    "run_summary",
]


def inter_event_times(ticks: Sequence[int], h: float) -> np.ndarray:
    """Gaps between consecutive events, in seconds (ticks sorted first)."""
    ticks = np.sort(np.asarray(ticks, dtype=np.int64))
    return np.diff(ticks).astype(float) * h


def interval_stats(ticks: Sequence[int], h: float) -> dict[str, float | None]:
    """``{"min": ..., "median": ...}`` of the inter-event times (``None`` with < 2 events)."""
    gaps = inter_event_times(ticks, h)
    if gaps.size == 0:
        return {"min": None, "median": None}
    return {"min": float(gaps.min()), "median": float(np.median(gaps))}


def min_interval(ticks: Sequence[int], h: float) -> float | None:
    """Shortest time between two events (``None`` with fewer than two)."""
    return interval_stats(ticks, h)["min"]


def agent_summary(
    agent_id: int,
    comm_events: int,
    control_events: int,
    y: float | None,
    z: float | None,
    min_comm_interval: float | None,
    min_control_interval: float | None,
) -> dict[str, Any]:
    """One agent's entry of the simulate shape."""
    return {
        "id": agent_id,
        "comm_events": comm_events,
        "control_events": control_events,
        "y": y,
        "z": z,
        "min_comm_interval": min_comm_interval,
        "min_control_interval": min_control_interval,
    }


def run_summary(
    scenario: str, y_star: float, t_final: float, agents: list[dict[str, Any]]
) -> dict[str, Any]:
    """The JSON object of ``etoc simulate --json``; ``max_abs_error`` over agents with a y."""
    errors = [abs(a["y"] - y_star) for a in agents if a["y"] is not None]
    return {
        "scenario": scenario,
        "y_star": y_star,
        "t_final": t_final,
        "max_abs_error": max(errors) if errors else None,
        "agents": agents,
    }


_NICE_WINDOWS_S = (0.1, 0.2, 0.5, 1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 1800, 3600)


def event_rate(
    comm: dict[int, Sequence[int]], control: dict[int, Sequence[int]], h: float, last_tick: int
) -> dict[str, Any]:
    """Events per window of time, so the steady state shows (``etoc inspect``, ``report``).

    ``comm`` / ``control`` map each agent to the ticks of its broadcasts / control updates.
    The window is the smallest of 0.1, 0.2, 0.5, 1, 2, 5, 10, 15, 30 s ... giving at most
    10 windows. Per window: team-wide counts, and the largest share of one agent's ticks
    with an event of each kind (the chatter figure of docs/tuning.md).
    """
    t_final = last_tick * h
    window = next((w for w in _NICE_WINDOWS_S if w * 10 >= t_final), _NICE_WINDOWS_S[-1])
    per = max(1, round(window / h))
    n_windows = max(1, -(-(last_tick + 1) // per))
    rows = []
    for k in range(n_windows):
        lo, hi = k * per, min((k + 1) * per, last_tick + 1)  # ticks [lo, hi)
        row = {"t0": lo * h, "t1": hi * h, "ticks": hi - lo}
        for name, events in (("broadcasts", comm), ("control_updates", control)):
            counts = [
                int(np.count_nonzero((np.asarray(t) >= lo) & (np.asarray(t) < hi)))
                for t in events.values()
            ]
            row[name] = sum(counts)
            row[f"{name}_max_share"] = max(counts, default=0) / max(hi - lo, 1)
        rows.append(row)
    return {"window_s": per * h, "windows": rows}
