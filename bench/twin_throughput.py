"""Agent-steps per second of the reference twin and the vectorised twin.

Random ring-plus-cycles digraphs with unit weights (weight-balanced, strongly connected),
mixed 2nd/3rd-order controllable plants, quadratic costs, event modes. Writes JSON.

    python bench/twin_throughput.py [--out bench/results/twin_throughput.json] [--smoke]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from results_io import machine, write_json

from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.scenario import scenario_from_dict
from etoc_plant_sim.twin import run_twin, run_twin_vectorised

__all__ = ["main", "make_scenario"]


def make_scenario(n: int, seed: int = 0, h: float = 0.01):
    """A random benchmark scenario with ``n`` agents and 2nd/3rd-order plants."""
    return scenario_from_dict(
        random_scenario_dict(n, seed=seed, h=h, duration=1.0, orders=(2, 3)), f"bench-N{n}"
    )


def _time(fn, sc, ticks: int) -> dict:
    duration = ticks * sc.params.h
    t0 = time.perf_counter()
    r = fn(sc, duration=duration, sample_every=0, record_events=False)
    wall = time.perf_counter() - t0
    steps = ticks * len(sc.agents)
    return {
        "ticks": ticks,
        "agent_steps": steps,
        "wall_s": wall,
        "agent_steps_per_s": steps / wall,
        "comm_events": sum(r.comm_counts.values()),
        "control_events": sum(r.control_counts.values()),
        "max_abs_error": r.max_abs_error,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON file."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "twin_throughput.json"
    )
    ap.add_argument("--smoke", action="store_true", help="tiny N and few ticks, for CI")
    args = ap.parse_args(argv)
    sizes = [(4, 20, 20)] if args.smoke else [(4, 2000, 20000), (64, 300, 5000), (1000, 20, 2000)]
    results = []
    for n, ref_ticks, vec_ticks in sizes:
        sc = make_scenario(n)
        row = {
            "N": n,
            "reference": _time(run_twin, sc, ref_ticks),
            "vectorised": _time(run_twin_vectorised, sc, vec_ticks),
        }
        results.append(row)
        print(
            f"N={n:5d}  reference {row['reference']['agent_steps_per_s']:12.0f} agent-steps/s   "
            f"vectorised {row['vectorised']['agent_steps_per_s']:12.0f} agent-steps/s"
        )
    doc = {
        "benchmark": "twin_throughput",
        "smoke": args.smoke,
        **machine(),
        "h": 0.01,
        "modes": "event/event",
        "results": results,
    }
    write_json(doc, args.out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
