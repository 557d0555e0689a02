"""The one summary of a run: per agent its event counts, last output and shortest gaps.

``etoc simulate --json`` (the twin), ``etoc inspect`` (a bag) and ``etoc report`` (either)
all build their per-agent numbers with :func:`agent_summary` and the run's with
:func:`run_summary`, so the three never disagree on what a count or an interval is.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from typing import Any

__all__ = ["agent_summary", "min_interval", "run_summary"]


def min_interval(ticks: Sequence[int], h: float) -> float | None:
    """Shortest time between two events (``None`` with fewer than two)."""
    ticks = sorted(ticks)
    gaps = [b - a for a, b in pairwise(ticks)]
    return min(gaps) * h if gaps else None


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
