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
