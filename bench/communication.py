"""Broadcasts and control updates per agent needed to reach a tolerance, per trigger mode.

For each scenario and each of >= 10 random initial conditions, the twin runs in three
modes with the same initial values: event/event, periodic communication with event
control (Corollary 1), and periodic/periodic (the time-scheduled baseline at the same h).
Events are counted up to the first tick from which ``max_i |y_i - y*|`` stays below the
tolerance (1e-2 and 1e-3) until the end of the run (``etoc_plant_sim.convergence``).
Per-agent counts are chaotic (docs/design.md#per-agent-event-counts-are-chaotic), so every
figure is reported as the median and range over the initial conditions. Writes JSON.

    python bench/communication.py [--out bench/results/communication.json] [--smoke]
                                  [--case NAME ...]   # rerun these cases, keep the others

Scenarios:
- ``paper_example_theorem.yaml`` (h = 1 ms, 60 s, non-quadratic costs). It runs on the
  reference twin (``run_twin``), whose per-agent step is what the agent nodes run. The
  vectorised twin, which now integrates each non-quadratic agent's z with its own adaptive
  step as the reference does, measured 0.10 s of wall time per simulated second here,
  against 0.12 s for the reference (2.9 s before, with a common-step solver).
- ``paper_example_tuned.yaml`` (h = 10 ms, 30 s): the printed example with the parameters
  ``etoc tune`` found (command in its header), on 10 initial conditions (seeds 101-110)
  that tuning never saw.
- random 16- and 64-agent scenarios from ``random_scenario_dict`` (graph seed 0, ring plus
  cycles with unit weights, so weight-balanced and strongly connected; plants of order 1 to
  3; quadratic costs), on the vectorised twin (its exact linear z update).
  Parameters: ``RANDOM_PARAMS`` below, h = 10 ms, 60 s. The generator's defaults
  (gamma = 0.1, gamma~ = 0.2, c1 = c~1 = 1) do not reach 1e-3 within 60 s in event
  modes: measured 2.0e-3 and 1.5e-3 at 60 s for N = 16.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from results_io import machine, write_json  # noqa: E402

from etoc_plant_sim.convergence import events_to_tolerance  # noqa: E402
from etoc_plant_sim.generate import random_scenario_dict  # noqa: E402
from etoc_plant_sim.scenario import (  # noqa: E402
    Scenario,
    scenario_from_dict,
    with_initial_draw,
)
from etoc_plant_sim.twin import run_twin, run_twin_vectorised  # noqa: E402

__all__ = [
    "MODES",
    "RANDOM_PARAMS",
    "TOLERANCES",
    "case_seeds",
    "main",
    "scenario_cases",
    "summarise",
]

TOLERANCES = (1e-2, 1e-3)
MODES = (("event", "event"), ("periodic", "event"), ("periodic", "periodic"))
RANDOM_PARAMS = {
    "alpha": 1.0,
    "beta": 5.0,
    "c0": 0.0,
    "c1": 0.5,
    "gamma": 0.2,
    "c0_comm": 0.0,
    "c1_comm": 0.5,
    "gamma_comm": 0.3,
}
PAPER = ROOT / "scenarios" / "paper_example_theorem.yaml"
TUNED = ROOT / "scenarios" / "paper_example_tuned.yaml"
# The tuned file was tuned on its own initial values (seed 1) and seeds 10001-10004
# (etoc_plant_sim.tune.DRAW_SEED_BASE); it is judged on seeds 101-110, which it never saw.
UNSEEN_SEED_OFFSET = 100


def _paper_dict(path: Path = PAPER) -> dict:
    return yaml.safe_load(path.read_text(encoding="utf-8"))


def case_seeds(case: dict, seeds: list[int]) -> list[int]:
    """The initial-condition seeds of one case (shifted for tuned cases)."""
    return [s + case.get("seed_offset", 0) for s in seeds]


def scenario_cases(smoke: bool) -> list[dict]:
    """Scenario data per case: name, dict builder, twin, duration, h, and why that twin."""
    if smoke:
        return [
            {
                "name": "paper_example_theorem",
                "data": _paper_dict(),
                "twin": "reference",
                "duration": 0.05,
            },
            {
                "name": "paper_example_tuned",
                "data": _paper_dict(TUNED),
                "twin": "reference",
                "duration": 0.05,
                "seed_offset": UNSEEN_SEED_OFFSET,
            },
            {
                "name": "random_n4",
                "data": random_scenario_dict(
                    4, seed=0, h=0.01, duration=2.0, orders=(1, 3), params=RANDOM_PARAMS
                ),
                "twin": "vectorised",
                "duration": 2.0,
            },
        ]
    cases = [
        {"name": "paper_example_theorem", "data": _paper_dict(), "twin": "reference"},
        {
            "name": "paper_example_tuned",
            "data": _paper_dict(TUNED),
            "twin": "reference",
            "seed_offset": UNSEEN_SEED_OFFSET,
        },
    ]
    for n in (16, 64):
        cases.append(
            {
                "name": f"random_n{n}",
                "data": random_scenario_dict(
                    n, seed=0, h=0.01, duration=60.0, orders=(1, 3), params=RANDOM_PARAMS
                ),
                "twin": "vectorised",
            }
        )
    for c in cases:
        c.setdefault("duration", float(c["data"]["params"]["duration"]))
    return cases


def with_initial_seed(data: dict, seed: int, source: str) -> Scenario:
    """The scenario with its initial values drawn from ``seed`` (same plants, costs, graph)."""
    return scenario_from_dict(with_initial_draw(data, seed), source)


def _spread(values: list[float | None]) -> dict:
    """Median and range over initial conditions; ``None`` entries are runs that never settled."""
    ok = [float(v) for v in values if v is not None]
    return {
        "median": float(np.median(ok)) if ok else None,
        "min": min(ok) if ok else None,
        "max": max(ok) if ok else None,
        "settled_runs": len(ok),
        "runs": len(values),
    }


def summarise(runs: list[dict], n_agents: int) -> dict:
    """Per tolerance: per-agent mean and max counts, settling time, as median and range."""
    out = {}
    for tol in TOLERANCES:
        key = f"{tol:g}"
        rows = [r["to_tol"][key] for r in runs]

        def per_run(field, how, rows=rows):
            return [None if r[field] is None else how(list(r[field].values())) for r in rows]

        out[key] = {
            "t_settle": _spread([r["t"] for r in rows]),
            "broadcasts_per_agent_mean": _spread(
                per_run("broadcasts", lambda v: sum(v) / n_agents)
            ),
            "broadcasts_per_agent_max": _spread(per_run("broadcasts", max)),
            "control_updates_per_agent_mean": _spread(
                per_run("control_updates", lambda v: sum(v) / n_agents)
            ),
            "control_updates_per_agent_max": _spread(per_run("control_updates", max)),
        }
    return out


def run_case(case: dict, seeds: list[int], log=print) -> dict:
    """Every mode and initial condition of one case; raw per-agent counts and summaries."""
    twin = run_twin if case["twin"] == "reference" else run_twin_vectorised
    seeds = case_seeds(case, seeds)
    modes = []
    for comm, control in MODES:
        runs = []
        for seed in seeds:
            sc = with_initial_seed(case["data"], seed, case["name"]).with_params(
                comm_mode=comm, control_mode=control, duration=case["duration"]
            )
            t0 = time.perf_counter()
            res = twin(sc, sample_every=1, record_events=True)
            wall = time.perf_counter() - t0
            to_tol = {f"{tol:g}": events_to_tolerance(res, tol) for tol in TOLERANCES}
            runs.append(
                {
                    "initial_seed": seed,
                    "final_error": res.max_abs_error,
                    "wall_s": wall,
                    "to_tol": {
                        k: {
                            "t": v["t"],
                            "broadcasts": None
                            if v["broadcasts"] is None
                            else {str(i): n for i, n in v["broadcasts"].items()},
                            "control_updates": None
                            if v["control_updates"] is None
                            else {str(i): n for i, n in v["control_updates"].items()},
                        }
                        for k, v in to_tol.items()
                    },
                }
            )
            t3 = to_tol["0.001"]["t"]
            log(
                f"{case['name']:22s} {comm}/{control:8s} seed {seed:2d}: "
                f"final err {res.max_abs_error:.2e}, settles to 1e-3 at "
                f"{'never' if t3 is None else f'{t3:.3f} s'} ({wall:.1f} s wall)"
            )
            del res
        modes.append(
            {
                "communication": comm,
                "control": control,
                "summary": summarise(runs, len(sc.agents)),
                "runs": runs,
            }
        )
    p = sc.params
    return {
        "name": case["name"],
        "agents": len(sc.agents),
        "twin": case["twin"],
        "h": p.h,
        "duration": case["duration"],
        "y_star": sc.y_star,
        "params": {
            k: getattr(p, k)
            for k in ("alpha", "beta", "c0", "c1", "gamma", "c0_comm", "c1_comm", "gamma_comm")
        },
        "edges": len(case["data"]["graph"]["edges"]),
        "initial_seeds": seeds,
        "initial_range": list(sc.init_range),
        "modes": modes,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON file."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "communication.json"
    )
    ap.add_argument("--smoke", action="store_true", help="tiny N, few ticks, 2 initial conditions")
    ap.add_argument("--runs", type=int, default=10, help="initial conditions per case (>= 10)")
    ap.add_argument(
        "--case", action="append", help="rerun only this case (repeatable); the others are kept"
    )
    args = ap.parse_args(argv)
    seeds = [1, 2] if args.smoke else list(range(1, max(10, args.runs) + 1))
    t0 = time.perf_counter()
    chosen = [c for c in scenario_cases(args.smoke) if not args.case or c["name"] in args.case]
    cases = [run_case(c, seeds) for c in chosen]
    if args.case:  # replace those cases in the existing file, in place
        import json

        old = json.loads(args.out.read_text())
        fresh = {c["name"]: c for c in cases}
        cases = [fresh.pop(c["name"], c) for c in old["cases"]] + list(fresh.values())
    doc = {
        "benchmark": "communication",
        "smoke": args.smoke,
        **machine(),
        "tolerances": list(TOLERANCES),
        "rule": "events at ticks <= the first tick from which max_i |y_i - y*| <= tol holds "
        "to the end of the run; the t = 0 events count",
        "wall_s": time.perf_counter() - t0,
        "cases": cases,
    }
    write_json(doc, args.out, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
