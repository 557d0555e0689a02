"""What a bag says of each agent's plant: internal, or external with its actuator commands,
sensor samples, sample ages and model residuals (``etoc inspect``, ``etoc report``).

Older bags (and internal plants) read as ``{"mode": "internal", ...}`` with no samples.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from etoc_agent.records.reader import Recording
from etoc_msgs_schema import PLAN_TOPIC, TICK_TOPIC
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.external import state_from_joints
from etoc_plant_sim.plan import RunPlan

__all__ = ["plant_lines", "plant_series", "plant_summary"]


def _quantiles(values: list[float]) -> dict[str, float] | None:
    finite = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if finite.size == 0:
        return None
    return {
        "p50": float(np.percentile(finite, 50)),
        "p99": float(np.percentile(finite, 99)),
        "max": float(finite.max()),
    }


def plant_summary(rec: Recording) -> dict[int, dict[str, Any]]:
    """Per agent id: ``{mode, commands, samples, sample_age_s, residual, ...}``."""
    plants = (rec.result or {}).get("plants") or {}
    batches = rec.per_agent("trajectory")
    out: dict[int, dict[str, Any]] = {}
    for i in rec.run["agent_ids"]:
        p = plants.get(str(i))
        if p is None:
            out[i] = {
                "mode": "internal",
                "commands": 0,
                "samples": 0,
                "sample_age_s": None,
                "residual": None,
            }
            continue
        ages = [a for b in batches.get(i, []) for a in getattr(b, "sample_age", ())]
        residuals = [r for b in batches.get(i, []) for r in getattr(b, "residual", ())]
        r = p.get("residual") or {}
        out[i] = {
            "mode": "external",
            "state_topic": p["state_topic"],
            "command_topic": p["command_topic"],
            "commands": len(rec.messages.get(p["command_topic"], [])),
            "samples": len(rec.messages.get(p["state_topic"], [])),
            "sample_age_s": _quantiles(ages),
            "residual": {
                "bound": r.get("bound"),
                "samples": r.get("samples"),
                "over_bound": r.get("over_bound"),
                "max": r.get("max"),
                "p99_per_tick": (_quantiles(residuals) or {}).get("p99"),
            },
        }
    return out


def plant_lines(plants: dict[int, dict[str, Any]], controls: dict[int, int]) -> list[str]:
    """``etoc inspect``'s plant table (nothing when every plant is internal)."""
    if all(p["mode"] == "internal" for p in plants.values()):
        return []

    def ms(q: dict[str, float] | None) -> str:
        return "-" if not q else "/".join(f"{q[k] * 1e3:.1f}" for k in ("p50", "p99", "max"))

    lines = [
        f"{'agent':>5} {'plant':>8} {'commands':>8} {'controls':>8} {'samples':>7} "
        f"{'age p50/p99/max ms':>19} {'residual max':>12} {'over bound':>10}"
    ]
    for i, p in plants.items():
        if p["mode"] == "internal":
            lines.append(f"{i:>5} {'internal':>8}")
            continue
        r = p["residual"]
        worst = "-" if r["max"] is None else f"{r['max']:.3g}"
        lines.append(
            f"{i:>5} {'external':>8} {p['commands']:>8} {controls.get(i, 0):>8} "
            f"{p['samples']:>7} {ms(p['sample_age_s']):>19} {worst:>12} "
            f"{r['over_bound'] or 0:>10}"
        )
    return lines


def plant_series(rec: Recording) -> dict[int, dict[str, np.ndarray]]:
    """Per external plant: the measured output ``y = C x`` of every recorded sample against
    the run's time (``t``, ``y``), and the commanded input (``t_u``, ``u``: one per command,
    at its control event's tick). Empty for internal plants and older bags."""
    plans = rec.messages.get(PLAN_TOPIC) or []
    starts = [m.start_unix for m in rec.messages.get(TICK_TOPIC, []) if m.start_unix > 0]
    if not plans or not starts:
        return {}
    try:
        plan = RunPlan.from_json(plans[0].plan, PLAN_TOPIC)
    except EtocError:
        return {}
    controls = rec.per_agent("control")
    series = {}
    for a in plan.agents:
        link = a.link
        if not link.external:
            continue
        c = np.asarray(a.c, dtype=float).reshape(-1)
        t, y = [], []
        for m in rec.messages.get(link.state_topic, []):
            x, _ = state_from_joints(
                list(m.name), list(m.position), list(m.velocity), link.joints, len(a.x0)
            )
            if x is not None:
                t.append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - starts[0])
                y.append(float(c @ x))
        ctl = controls.get(a.id, [])
        series[a.id] = {
            "t": np.array(t),
            "y": np.array(y),
            "t_u": np.array([m.tick * plan.params.h for m in ctl]),
            "u": np.array([m.u for m in ctl]),
        }
    return series
