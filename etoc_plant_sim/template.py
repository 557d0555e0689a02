"""``etoc new N``: a commented N-agent starter scenario that loads, validates and settles.

The text is built here (a pure function), so the tests check exactly what the command
writes: it loads with the strict reader, validates against ``schema.SCENARIO_SCHEMA`` and
settles to 1e-3 within its own duration in the twin.
"""

from __future__ import annotations

import math

__all__ = ["MAX_TEMPLATE_AGENTS", "starter_scenario"]

MAX_TEMPLATE_AGENTS = 16  # measured to settle within their duration up to here


def _duration(n: int) -> float:
    """Long enough to settle (measured for n = 2 .. 16 in tests/unit/test_schema.py)."""
    return float(40 + 10 * math.ceil(n / 8))


def starter_scenario(n: int) -> str:
    """The YAML text of an ``n``-agent scenario (2 <= n <= MAX_TEMPLATE_AGENTS)."""
    if not 2 <= n <= MAX_TEMPLATE_AGENTS:
        raise ValueError(f"expected 2 <= N <= {MAX_TEMPLATE_AGENTS}, got {n}")
    lines = [
        f"# A starter scenario with {n} agents, written by `etoc new {n}`.",
        "# Format: docs/scenario-format.md; schema: `etoc schema` (JSON Schema).",
        "# Check it with `etoc audit FILE`, run it with `etoc simulate FILE`, tune its",
        "# triggers with `etoc tune FILE --tol 1e-3 --horizon <duration>`.",
        f"name: starter_n{n}",
        "description: >-",
        f"  {n} agents on a two-way ring (with chords from 6 agents); odd agents are",
        "  integrators, even ones double integrators; each has its own cost, together",
        "  they minimise the sum.",
        "agents:",
    ]
    for k in range(1, n + 1):
        target = round(-2.0 + 4.0 * (k - 1) / max(n - 1, 1), 3)
        cost = f"(s - ({target}))**2 / 2"
        if k == 1:
            cost += " + log(cosh(s))"  # any convex, twice-differentiable f(s) will do
        lines.append(f"  - id: {k}")
        if k % 2:
            lines += [
                "    A: [[0]]          # x' = A x + B u, y = C x (here: an integrator)",
                "    B: [1]",
                "    C: [1]",
            ]
        else:
            lines += [
                "    A: [[0, 1], [0, 0]]   # a double integrator: position and velocity",
                "    B: [0, 1]",
                "    C: [1, 0]",
            ]
        lines.append(f'    cost: "{cost}"')
        if k == 1:
            lines += [
                "    # K1: [..]        # optional state-feedback gain (default: LQR, Q = I, R = 1)",
                "    # x0: [..]        # optional initial values (default: drawn, see initial)",
            ]
    edges = []
    for k in range(1, n + 1):
        j = k % n + 1
        edges.append(f'"{k} -> {j}"')
        if n > 2:
            edges.append(f'"{j} -> {k}"')
    d = n // 2
    if n >= 6:  # two-way chords across the ring keep consensus fast as n grows
        for k in range(1, (d if n % 2 == 0 else n) + 1):
            j = (k - 1 + d) % n + 1
            edges += [f'"{k} -> {j}"', f'"{j} -> {k}"']
    lines += [
        "graph:",
        "  # 'j -> i' means agent i receives agent j (weight 1), or [j, i, weight].",
        "  # The graph must be strongly connected and weight-balanced.",
        "  edges: [" + ", ".join(edges) + "]",
        "params:",
        "  alpha: 1.0        # generator gain",
        "  beta: 5.0         # coupling gain (keep beta * lambda_max(L) * h well below 2)",
        "  c0: 1.0e-4        # control threshold c0 + c1 exp(-gamma t); c0 > 0 bounds the",
        "  c1: 1.0           #   error floor and keeps events rare once settled",
        "  gamma: 0.3",
        "  c0_comm: 1.0e-4   # communication threshold c~0 + c~1 exp(-gamma~ t)",
        "  c1_comm: 1.0",
        "  gamma_comm: 0.4",
        "  h: 0.01           # event-check period (s)",
        f"  duration: {_duration(n):g}    # simulated time (s)",
        "  modes: {communication: event, control: event}   # or periodic",
        "initial:",
        "  seed: 0           # missing x0, z0, v0 are drawn uniformly from range",
        "  range: [-5, 5]",
    ]
    return "\n".join(lines) + "\n"
