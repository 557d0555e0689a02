"""Where the floor under tuned etoc's broadcasts is, beside consensus ADMM (issue 27).

On ``bench/communication.py``'s random N = 16 and N = 64 (quadratic costs, h = 10 ms,
60 s, tol 1e-3), from the tuned parameters of ``bench/results/tuning.json``, on the
unseen initial conditions 1..5 of that bench, fast evaluator (exact z for quadratic
costs), broadcasts and control updates per agent to settling (medians):

1. ``per_agent``: every agent's communication (or control) threshold scaled by its
   in-weight sum to the power kappa, normalised to mean 1: the per-agent thresholds of
   issue 27, set by one global knob;
2. ``free_per_agent`` (N = 16): a multiplier per agent on the communication threshold,
   searched (6 rounds of 40 Gaussian steps in log space) on the tuning's own initial
   conditions, then judged on the unseen ones: what any per-agent rule could reach;
3. ``full_information``: both triggers firing on every tick (periodic), the tuned alpha
   and beta: the settling time the dynamics allow, against the tuned run's, and the
   broadcasts per agent per second of settling that the tuned run spends;
4. ADMM's messages per agent (``bench/results/peer_disropt.json``) and each ratio.

    python bench/message_floor.py [--out bench/results/message_floor.json] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from communication import RANDOM_PARAMS  # noqa: E402
from results_io import machine, write_json  # noqa: E402

from etoc_plant_sim.batch import run_batch  # noqa: E402
from etoc_plant_sim.generate import random_scenario_dict  # noqa: E402
from etoc_plant_sim.scenario import scenario_from_dict, with_initial_draw  # noqa: E402

__all__ = ["main"]

RESULTS = ROOT / "bench" / "results"
UNSEEN = (1, 2, 3, 4, 5)  # bench/communication.py's initial seeds: never tuned on
TRAINING = (1000, 10001, 10002)  # the tuning's own draws (bench/tuning.py, --seeds 3)
KAPPAS = (-1.0, -0.5, 0.5, 1.0)
TOL = 1e-3


def _runs(n: int, seeds, duration: float):
    data = random_scenario_dict(
        n, seed=0, h=0.01, duration=duration, orders=(1, 3), params=RANDOM_PARAMS
    )
    return [scenario_from_dict(with_initial_draw(data, s), f"random_n{n}") for s in seeds]


def _per_agent(runs, params: list[dict], scales: list[dict], n_ticks: int) -> list[dict]:
    """Medians over ``runs`` of broadcasts / control updates per agent, one per set."""
    res = run_batch(runs, params, TOL, n_ticks, scales)
    n, k = len(runs[0].agents), len(runs)
    out = []
    for p in range(len(params)):
        lanes = range(p * k, (p + 1) * k)
        ok = [i for i in lanes if res.settle_tick[i] >= 0]
        out.append(
            {
                "settled": len(ok),
                "runs": k,
                "broadcasts_per_agent": statistics.median(res.broadcasts[i] / n for i in ok)
                if ok
                else None,
                "control_updates_per_agent": statistics.median(
                    res.control_updates[i] / n for i in ok
                )
                if ok
                else None,
                "t_settle": statistics.median(res.settle_tick[i] * res.h for i in ok)
                if ok
                else None,
            }
        )
    return out


def _in_weights(runs) -> np.ndarray:
    sc = runs[0]
    return np.array([sum(sc.in_weights(a.id).values()) for a in sc.agents])


def _free_search(runs, unseen, tuned: dict, n_ticks: int, rounds: int, size: int) -> dict:
    """Per-agent communication multipliers, a local random search on ``runs``."""
    n = len(runs[0].agents)
    rng = np.random.default_rng(0)
    best = np.zeros(n)

    def objective(row: dict) -> float:
        if row["settled"] < row["runs"]:
            return float("inf")
        return row["broadcasts_per_agent"] + 0.1 * row["control_updates_per_agent"]

    start = _per_agent(runs, [tuned], [{"comm": np.ones(n)}], n_ticks)[0]
    best_value, sigma = objective(start), 0.5
    for _ in range(rounds):
        steps = [best + rng.normal(0.0, sigma, n) for _ in range(size)]
        rows = _per_agent(runs, [tuned] * size, [{"comm": np.exp(s)} for s in steps], n_ticks)
        values = [objective(r) for r in rows]
        i = int(np.argmin(values))
        if values[i] < best_value:
            best, best_value = steps[i], values[i]
        else:
            sigma *= 0.6
    judged = _per_agent(unseen, [tuned, tuned], [{}, {"comm": np.exp(best)}], n_ticks)
    return {
        "rounds": rounds,
        "steps_per_round": size,
        "training_objective_start": objective(start),
        "training_objective_best": best_value,
        "multipliers": np.round(np.exp(best), 3).tolist(),
        "unseen_uniform": judged[0],
        "unseen_best": judged[1],
    }


def _case(n: int, tuned: dict, admm: float | None, smoke: bool) -> dict:
    duration = 60.0
    n_ticks = round(duration / 0.01)
    unseen = _runs(n, UNSEEN[: 2 if smoke else None], duration)
    w = _in_weights(unseen)
    params, scales, names = [tuned], [{}], ["uniform"]
    for kind in ("comm", "control"):
        for kappa in KAPPAS[: 1 if smoke else None]:
            s = w**kappa
            params.append(tuned)
            scales.append({kind: s / s.mean()})
            names.append(f"{kind} x in_weight^{kappa:g}")
    full = {**tuned, "c0": 0.0, "c1": 0.0, "c0_comm": 0.0, "c1_comm": 0.0}
    params.append(full)
    scales.append({})
    names.append("full information")
    t0 = time.process_time()
    rows = _per_agent(unseen, params, scales, n_ticks)
    cpu = time.process_time() - t0
    table = {name: row for name, row in zip(names, rows, strict=True)}
    uniform, full_row = table.pop("uniform"), table.pop("full information")
    for row in (uniform, *table.values()):
        b = row["broadcasts_per_agent"]
        row["over_admm"] = b / admm if b is not None and admm else None
    out = {
        "N": n,
        "tol": TOL,
        "unseen_seeds": list(UNSEEN[: 2 if smoke else None]),
        "tuned_params": tuned,
        "admm_messages_per_agent": admm,
        "target_broadcasts_per_agent": 0.7 * admm if admm else None,
        "uniform": uniform,
        "per_agent": table,
        "full_information": {
            "t_settle": full_row["t_settle"],
            "tuned_t_settle": uniform["t_settle"],
            "tuned_broadcasts_per_agent_per_s": uniform["broadcasts_per_agent"]
            / uniform["t_settle"]
            if uniform["t_settle"]
            else None,
        },
        "cpu_s": cpu,
        "cpu_s_per_lane_tick": cpu / (len(params) * len(unseen) * n_ticks),
    }
    if n == 16:
        training = _runs(n, TRAINING, duration)
        out["free_per_agent"] = _free_search(
            training, unseen, tuned, n_ticks, 1 if smoke else 6, 4 if smoke else 40
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=RESULTS / "message_floor.json")
    ap.add_argument("--smoke", action="store_true", help="N = 16 only, few variants")
    args = ap.parse_args(argv)
    tuning = json.loads((RESULTS / "tuning.json").read_text())
    peer = json.loads((RESULTS / "peer_disropt.json").read_text())
    doc = {"benchmark": "message_floor", "smoke": args.smoke, **machine(), "cases": []}
    for n in (16,) if args.smoke else (16, 64):
        tuned = next(r["tuned_params"] for r in tuning["random"] if r["N"] == n)
        admm = next(
            (
                c["admm"]["0.001"]["messages_per_agent"]["median"]
                for c in peer["cases"]
                if c["name"] == f"random_n{n}" and "admm" in c
            ),
            None,
        )
        case = _case(n, tuned, admm, args.smoke)
        doc["cases"].append(case)
        best = min(
            [case["uniform"], *case["per_agent"].values()],
            key=lambda r: r["broadcasts_per_agent"] or float("inf"),
        )
        print(
            f"N = {n}: uniform {case['uniform']['broadcasts_per_agent']} per agent, best "
            f"per-agent rule {best['broadcasts_per_agent']}, ADMM {admm}"
        )
    write_json(doc, args.out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
