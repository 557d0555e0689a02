"""Random scenarios for benchmarks and tests, as plain scenario data (what a YAML file holds).

Graphs are a directed ring plus extra directed cycles, all with unit weight: every
cycle adds one to a node's in- and out-degree alike, so the graph is weight-balanced,
and the ring makes it strongly connected. Plants are controllable companion forms of
order 1 to 3 with output ``y = x_1`` (no transmission zero at the origin); costs are
strongly convex quadratics, or with ``costs="mixed"`` a cycle of the grammar's non-quadratic
kinds (pseudo-Huber, logistic, quartic, cosh, each plus a quadratic so every one stays
strongly convex) beside quadratics: the tuner's slow path (issue 27) had no bench row.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["COST_KINDS", "random_cost", "random_edges", "random_plant", "random_scenario_dict"]


def random_edges(n: int, rng: np.random.Generator) -> list[list]:
    """``[j, i, 1.0]`` edges of a ring plus about ``n / 4`` extra cycles."""
    edges = {(k + 1, (k + 1) % n + 1) for k in range(n)}
    for _ in range(max(1, n // 4)):
        m = int(rng.integers(3, min(n, 6) + 1)) if n >= 3 else 2
        cycle = [int(v) + 1 for v in rng.choice(n, size=m, replace=False)]
        new = {(cycle[k], cycle[(k + 1) % m]) for k in range(m)}
        if not new & edges:
            edges |= new
    return [[j, i, 1.0] for j, i in sorted(edges)]


def random_plant(rng: np.random.Generator, orders: tuple[int, int] = (1, 3)) -> dict[str, Any]:
    """A companion-form SISO plant of random order in ``orders`` (inclusive)."""
    n = int(rng.integers(orders[0], orders[1] + 1))
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = rng.uniform(-1, 1, size=n)
    c = np.zeros(n)
    c[0] = 1.0
    return {"A": a.tolist(), "B": [0.0] * (n - 1) + [1.0], "C": c.tolist()}


# Non-quadratic kinds (s - b written d), each f'' >= q > 0; "quadratic" is q / 2 d**2 alone.
COST_KINDS: dict[str, str] = {
    "quadratic": "{q} / 2 * ({d})**2",
    "pseudo_huber": "sqrt(1 + ({d})**2) - 1 + {q} / 4 * ({d})**2",
    "logistic": "log(1 + exp({d})) + {q} / 4 * ({d})**2",
    "quartic": "({d})**4 / 12 + {q} / 2 * ({d})**2",
    "cosh": "{q} / 2 * cosh({d}) + {q} / 4 * ({d})**2",
}
_MIXED = ("pseudo_huber", "logistic", "quartic", "cosh", "quadratic")


def random_cost(rng: np.random.Generator, kind: str) -> str:
    """A cost expression of ``kind`` (COST_KINDS) with a random curvature and minimiser."""
    q, b = rng.uniform(0.5, 2.0), rng.uniform(-3, 3)
    return COST_KINDS[kind].format(q=f"{q:.6f}", d=f"s - ({b:.6f})")


def random_scenario_dict(
    n: int,
    seed: int = 0,
    h: float = 0.01,
    duration: float = 1.0,
    orders: tuple[int, int] = (1, 3),
    params: dict[str, Any] | None = None,
    costs: str = "quadratic",
) -> dict[str, Any]:
    """Scenario data with ``n`` agents; ``params`` overrides the default parameters;
    ``costs`` is "quadratic" (every agent) or "mixed" (agent k of kind _MIXED[k % 5])."""
    if costs not in ("quadratic", "mixed"):
        raise ValueError(f"costs: expected 'quadratic' or 'mixed', got {costs!r}")
    rng = np.random.default_rng(seed)
    agents = []
    for k in range(n):
        kind = _MIXED[k % len(_MIXED)] if costs == "mixed" else "quadratic"
        agents.append({"id": k + 1, "cost": random_cost(rng, kind), **random_plant(rng, orders)})
    base = {
        "alpha": 1.0,
        "beta": 5.0,
        "c0": 0.0,
        "c1": 1.0,
        "gamma": 0.1,
        "c0_comm": 0.0,
        "c1_comm": 1.0,
        "gamma_comm": 0.2,
        "h": h,
        "duration": duration,
        "modes": {"communication": "event", "control": "event"},
    }
    base.update(params or {})
    return {
        "name": f"random_n{n}_seed{seed}" + ("_mixed" if costs == "mixed" else ""),
        "agents": agents,
        "graph": {"edges": random_edges(n, rng)},
        "params": base,
        "initial": {"seed": seed, "range": [-5.0, 5.0]},
    }
