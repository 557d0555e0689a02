"""How fast and how well ``etoc tune`` tunes: the paper example, and generated scenarios.

1. ``paper``: ``etoc tune scenarios/paper_example.yaml --tol 1e-3 --horizon 30 --seeds 5
   --budget 480`` as a subprocess: wall time, CPU time of the process tree, the load
   average while it ran (the machine is shared), the reference twin's objective
   (broadcasts + 0.1 x control updates to settling) beside today's file's 112.6, and
   whether the reference re-ranked the fast evaluator's winner.
2. ``generated``: 5-agent scenarios of ``etoc_plant_sim/generate.py`` (orders 1-4,
   h = 5 ms, 40 s, tol 1e-3, one initial condition), each with
   - the scenario's own parameters (reference twin),
   - a crude 324-point grid (three levels each of alpha, beta, c~1, gamma~ and two each of
     c1, gamma, around the own values), through the fast evaluator, its best four checked
     by the reference twin exactly as the tuner checks its own,
   - ``etoc tune --budget 40 --seeds 1`` and ``--budget 100 --seeds 1``.
   Broadcasts to settling of each (reference twin), and wall times.

    python bench/tuning.py [--out bench/results/tuning.json] [--smoke] [--only paper|generated]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from results_io import machine, write_json

from etoc_plant_sim.batch import run_batch
from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.scenario import scenario_from_dict
from etoc_plant_sim.tune import (
    C0_PER_TOL,
    CONTROL_WEIGHT,
    TUNABLE,
    _fast_trials,
    evaluate,
    rounded,
    steady_until,
)

__all__ = ["main"]

ROOT = Path(__file__).resolve().parent.parent

TODAY_FILE_OBJECTIVE = 100 + CONTROL_WEIGHT * 126  # scenarios/paper_example_tuned.yaml as it was
GRID_LEVELS = {  # multiples of the scenario's own value
    "alpha": (1 / 3, 1.0, 3.0),
    "beta": (1 / 3, 1.0, 3.0),
    "c1_comm": (0.1, 0.3, 1.0),
    "gamma_comm": (0.5, 1.0, 2.0),
    "c1": (0.3, 1.0),
    "gamma": (0.5, 1.0),
}
GENERATED_SEEDS = (101, 102)  # where the grid finds 0.51x and 0.46x of the own broadcasts
# The scenarios' own parameters: sane (they settle by 40 s) but not tuned.
GENERATED_PARAMS = {"beta": 7.0, "c1": 1.0, "gamma": 0.3, "c1_comm": 0.5, "gamma_comm": 0.4}


def _etoc_tune(args: list[str]) -> tuple[dict, float, float, float]:
    """Run ``etoc tune ... --json``; (its JSON, wall s, CPU s of the tree, load average)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "etoc_agent.cli.main", "tune", *args, "--json"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        check=True,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return json.loads(proc.stdout), wall, cpu, os.getloadavg()[0]


def _summary(doc: dict) -> dict:
    best = doc["best"]
    return {
        "broadcasts": best["broadcasts"],
        "control_updates": best["control_updates"],
        "t_settle": best["t_settle"],
        "objective_to_settle": best["objective_to_settle"],
        "score": best["score"],
        "steady_broadcasts_per_s": best["steady_broadcasts_per_s"],
        "steady_control_updates_per_s": best["steady_control_updates_per_s"],
        "steady_horizon": best["steady_horizon"],
        "params": best["params"],
        "evaluations": doc["evaluations"],
        "reranked": doc["reranked"],
        "fast_rank_of_chosen": doc["fast_rank_of_chosen"],
        "reference_checks": doc["reference_checks"],
        "search_seconds": doc["search_seconds"],
        "unseen": None
        if doc["unseen"] is None
        else {k: doc["unseen"][k] for k in ("broadcasts", "control_updates", "settled_runs")},
    }


def paper(smoke: bool) -> dict:
    budget = "24" if smoke else "480"
    args = ["scenarios/paper_example.yaml", "--tol", "1e-3", "--horizon", "30"]
    args += ["--seeds", "5", "--budget", budget]
    doc, wall, cpu, load = _etoc_tune(args)
    row = {
        "command": "etoc tune " + " ".join(args),
        "wall_s": wall,
        "cpu_s": cpu,
        "load_average_1min_after": load,
        "target_wall_s": 60.0,
        "today_file_objective": TODAY_FILE_OBJECTIVE,
        **_summary(doc),
    }
    print(
        f"paper: {wall:.1f} s wall, {cpu:.1f} s CPU, objective to settle "
        f"{row['objective_to_settle']:.1f} (today's file {TODAY_FILE_OBJECTIVE:.1f}), "
        f"reranked {row['reranked']}"
    )
    return row


def _generated(seed: int, smoke: bool) -> dict:
    duration = 4.0 if smoke else 40.0
    data = random_scenario_dict(
        5, seed=seed, h=0.005, duration=duration, orders=(1, 4), params=GENERATED_PARAMS
    )
    tol = 1e-3 if not smoke else 1e-1
    sc = scenario_from_dict(data, f"generated-{seed}")
    own = {n: float(getattr(sc.params, n)) for n in (*TUNABLE, "c0", "c0_comm")}
    t0 = time.perf_counter()
    base = evaluate([sc], own, tol)
    floor = {n: max(own[n], C0_PER_TOL * tol) for n in ("c0", "c0_comm")}
    names = list(GRID_LEVELS)
    grid = [
        {**own, **{n: own[n] * f for n, f in zip(names, combo, strict=True)}, **floor}
        for combo in itertools.product(*(GRID_LEVELS[n] for n in names))
    ]
    if smoke:
        grid = grid[:24]
    n_ticks = round(duration / sc.params.h)
    trials = []
    for i in range(0, len(grid), 12):
        chunk = grid[i : i + 12]
        trials.extend(_fast_trials(run_batch([sc], chunk, tol, n_ticks), chunk, 1, tol))
    ranked = sorted((t for t in trials if t.feasible), key=lambda t: t.score)[:4]
    checked = [
        evaluate([sc], rounded(t.params), tol, steady_until(t.t_settle, duration)) for t in ranked
    ]
    grid_best = min(checked, key=lambda t: t.score) if checked else None
    grid_wall = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"generated_{seed}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        runs = {}
        for budget in ("40", "100"):
            doc, wall, cpu, load = _etoc_tune(
                [
                    str(path),
                    "--tol",
                    str(tol),
                    "--horizon",
                    str(duration),
                    "--seeds",
                    "1",
                    "--budget",
                    budget,
                ]
            )
            runs[budget] = {"wall_s": wall, "cpu_s": cpu, "load": load, **_summary(doc)}
    row = {
        "seed": seed,
        "agents": 5,
        "orders": [1, 4],
        "h": 0.005,
        "duration": duration,
        "tol": tol,
        "own": {"broadcasts": base.broadcasts, "control_updates": base.control_updates},
        "grid": {
            "points": len(grid),
            "wall_s": grid_wall,
            "broadcasts": None if grid_best is None else grid_best.broadcasts,
            "control_updates": None if grid_best is None else grid_best.control_updates,
            "score": None if grid_best is None else grid_best.score,
        },
        "tune_budget_40": runs["40"],
        "tune_budget_100": runs["100"],
    }
    b0 = base.broadcasts
    gb = row["grid"]["broadcasts"]
    print(
        f"generated {seed}: own {b0}, grid {gb} ({gb / b0 if b0 and gb else float('nan'):.2f}x), "
        f"budget 40 {runs['40']['broadcasts']}, budget 100 {runs['100']['broadcasts']}"
    )
    return row


RANDOM_NS = (16, 64)
RANDOM_TIME_LIMIT_S = {16: None, 64: 300.0}  # N = 64's reference checks take minutes
RANDOM_UNSEEN = tuple(range(1, 11))  # bench/communication.py's initial seeds: never tuned on


def _per_agent_counts(sc, tol: float) -> tuple[float | None, float | None]:
    """Mean per agent of broadcasts and control updates to ``tol`` (vectorised twin, exact
    quadratic z: what bench/communication.py measures for these cases)."""
    from etoc_plant_sim.convergence import events_to_tolerance
    from etoc_plant_sim.twin import run_twin_vectorised

    res = run_twin_vectorised(sc, sample_every=1)
    ev = events_to_tolerance(res, tol)
    if ev["tick"] is None:
        return None, None
    n = len(sc.agents)
    return sum(ev["broadcasts"].values()) / n, sum(ev["control_updates"].values()) / n


def _random(n: int, smoke: bool) -> dict:
    """Tune bench/communication.py's random case under --max-control-ratio 1, judge it on
    the initial conditions of that bench (never tuned on), beside DISROPT's messages."""
    import statistics

    from etoc_plant_sim.scenario import with_initial_draw

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from communication import RANDOM_PARAMS

    duration = 10.0 if smoke else 60.0
    tol = 1e-1 if smoke else 1e-3
    data = random_scenario_dict(
        n, seed=0, h=0.01, duration=duration, orders=(1, 3), params=RANDOM_PARAMS
    )
    data["initial"]["seed"] = 1000  # the tuning's own draws: 1000, 10001, 10002
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"random_n{n}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        args = [str(path), "--tol", str(tol), "--horizon", str(duration), "--seeds", "3"]
        args += ["--budget", "24" if smoke else "960", "--max-control-ratio", "1", "--pareto"]
        if RANDOM_TIME_LIMIT_S.get(n) and not smoke:
            args += ["--time-limit", str(RANDOM_TIME_LIMIT_S[n])]
        doc, wall, cpu, load = _etoc_tune(args)
    tuned = doc["best"]["params"]
    # The front's point with the fewest broadcasts among those within the control-update
    # constraint (the fast evaluator's counts on the tuning's own initial conditions).
    own_control = doc.get("control_cap")  # 1 x the own parameters' control updates
    front = [
        t
        for t in doc.get("pareto", [])
        if own_control is None or t["control_updates"] <= own_control
    ]
    fewest = min(front, key=lambda t: t["broadcasts"]) if front else None
    rows = {"untuned": [], "tuned": [], "front": []}
    for seed in RANDOM_UNSEEN[: 2 if smoke else None]:
        base = scenario_from_dict(with_initial_draw(data, seed), f"random_n{n}")
        rows["untuned"].append(_per_agent_counts(base, tol))
        rows["tuned"].append(_per_agent_counts(base.with_params(**tuned), tol))
        if fewest is not None:
            rows["front"].append(_per_agent_counts(base.with_params(**fewest["params"]), tol))
    peer = json.loads((Path(__file__).parent / "results" / "peer_disropt.json").read_text())
    disropt = next(
        (
            c["0.001"]["messages_per_agent"]["median"]
            for c in peer["cases"]
            if c["name"] == f"random_n{n}"
        ),
        None,
    )
    admm = next(
        (
            c.get("admm", {}).get("0.001", {}).get("messages_per_agent", {}).get("median")
            for c in peer["cases"]
            if c["name"] == f"random_n{n}"
        ),
        None,
    )

    def med(k: str, i: int) -> float | None:
        vals = [r[i] for r in rows[k] if r[i] is not None]
        return statistics.median(vals) if vals else None

    row = {
        "N": n,
        "tol": tol,
        "command": "etoc tune " + " ".join(args),
        "wall_s": wall,
        "cpu_s": cpu,
        "load": load,
        "tuned_params": tuned,
        "unseen_seeds": list(RANDOM_UNSEEN),
        "untuned": {
            "broadcasts_per_agent": med("untuned", 0),
            "control_updates_per_agent": med("untuned", 1),
            "settled": sum(r[0] is not None for r in rows["untuned"]),
        },
        "tuned": {
            "broadcasts_per_agent": med("tuned", 0),
            "control_updates_per_agent": med("tuned", 1),
            "settled": sum(r[0] is not None for r in rows["tuned"]),
        },
        "front_fewest_broadcasts": None
        if fewest is None
        else {
            "params": fewest["params"],
            "tuning_counts": {k: fewest.get(k) for k in ("broadcasts", "control_updates")},
            "t_settle": fewest.get("t_settle"),
            "broadcasts_per_agent": med("front", 0),
            "control_updates_per_agent": med("front", 1),
            "settled": sum(r[0] is not None for r in rows["front"]),
        },
        # What bounds it: the fewest broadcasts anywhere on the front, the control-update
        # cap lifted (fast evaluator, tuning's initial conditions, per agent), and the
        # settling time that point needs.
        "front_fewest_uncapped": None
        if not doc.get("pareto")
        else {
            k: (v / n if k in ("broadcasts", "control_updates") and v is not None else v)
            for k, v in min(doc["pareto"], key=lambda t: t["broadcasts"]).items()
            if k in ("broadcasts", "control_updates", "t_settle", "params")
        },
        "disropt_messages_per_agent": disropt,
        "admm_messages_per_agent": admm,
        "pareto_note": "tuned under --max-control-ratio 1 (control updates to settling <= "
        "the untuned ones on the tuning's own initial conditions)",
        "tune": _summary(doc),
    }
    tb = row["tuned"]["broadcasts_per_agent"]
    print(
        f"random N={n}: untuned {row['untuned']['broadcasts_per_agent']} / "
        f"{row['untuned']['control_updates_per_agent']}, tuned {tb} / "
        f"{row['tuned']['control_updates_per_agent']} per agent, DISROPT {disropt}"
        + (f" ({tb / disropt:.2f}x)" if tb and disropt else "")
    )
    return row


MIXED_NS = (5, 7)  # generated scenarios with non-quadratic costs (generate.py, costs="mixed")
MIXED_SEED = 1
REFERENCE_TIMED = 10  # reference runs timed one after another; the row gives 4 x for 40
AGREEMENT_SAMPLE = 24  # random points of the search box, for fast vs reference


def _agreement(sc, tol: float, n_ticks: int, sample: int) -> dict:
    """The fast evaluator against the reference twin on ``sample`` points of the search box
    (seeded) that the fast one finds settled: broadcasts within 5 %, settling within 1 s."""
    import numpy as np

    from etoc_plant_sim.tune import search_space

    space = search_space(sc)
    lo, hi = np.array(space.lower), np.array(space.upper)
    rng = np.random.default_rng(0)
    floor = {"c0": C0_PER_TOL * tol, "c0_comm": C0_PER_TOL * tol}
    points = [
        {**space.params(lo + (hi - lo) * rng.random(len(lo))), **floor} for _ in range(sample)
    ]
    fast = _fast_trials(run_batch([sc], points, tol, n_ticks), points, 1, tol)
    rows = []
    for params, f in zip(points, fast, strict=True):
        if not f.feasible:
            continue
        ref = evaluate([sc], params, tol)
        rows.append(
            {
                "fast_broadcasts": f.broadcasts,
                "reference_broadcasts": ref.broadcasts,
                "fast_t_settle": f.t_settle,
                "reference_t_settle": ref.t_settle,
            }
        )
    close = [
        r
        for r in rows
        if r["reference_broadcasts"] is not None
        and abs(r["fast_broadcasts"] - r["reference_broadcasts"])
        <= 0.05 * r["reference_broadcasts"]
        and abs(r["fast_t_settle"] - r["reference_t_settle"]) <= 1.0
    ]
    return {
        "points": sample,
        "fast_settled": len(rows),
        "within_5pc_and_1s": len(close),
        "runs": rows,
    }


def _mixed(n: int, smoke: bool) -> dict:
    """``etoc tune --budget 100 --seeds 1`` on a generated scenario with non-quadratic costs,
    beside 40 reference-twin runs of it one after another (issue 27's target: no slower)."""
    from etoc_plant_sim.twin import run_twin

    duration, tol, budget = (10.0, 1e-1, "12") if smoke else (40.0, 1e-3, "100")
    data = random_scenario_dict(n, seed=MIXED_SEED, h=0.01, duration=duration, costs="mixed")
    sc = scenario_from_dict(data, f"mixed-{n}")
    timed = 2 if smoke else REFERENCE_TIMED
    ref_wall = ref_cpu = 0.0

    def reference_runs(count: int) -> None:  # half before the tuning, half after: a ratio
        nonlocal ref_wall, ref_cpu  # in one stretch of a shared machine's time
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(count):
            run_twin(sc, sample_every=1)
        ref_wall += (time.perf_counter() - t0) / timed
        ref_cpu += (time.process_time() - c0) / timed

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"mixed_{n}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        args = [str(path), "--tol", str(tol), "--horizon", str(duration), "--seeds", "1"]
        reference_runs(timed // 2)
        doc, wall, cpu, load = _etoc_tune([*args, "--budget", budget])
        reference_runs(timed - timed // 2)
    agreement = _agreement(sc, tol, round(duration / sc.params.h), 4 if smoke else AGREEMENT_SAMPLE)
    row = {
        "agents": n,
        "seed": MIXED_SEED,
        "costs": [a["cost"] for a in data["agents"]],
        "h": 0.01,
        "duration": duration,
        "tol": tol,
        "command": "etoc tune " + " ".join(args) + f" --budget {budget}",
        "tune_wall_s": wall,
        "tune_cpu_s": cpu,
        "load": load,
        "reference_run_wall_s": ref_wall,
        "reference_run_cpu_s": ref_cpu,
        "reference_runs_timed": timed,
        "reference_40_wall_s": 40 * ref_wall,
        "tune_over_40_reference_runs": wall / (40 * ref_wall),
        "tune_cpu_s_per_evaluation": cpu / max(1, doc["evaluations"]),
        "agreement": agreement,
        **_summary(doc),
    }
    print(
        f"mixed N={n}: tune {wall:.1f} s, 40 reference runs {40 * ref_wall:.1f} s "
        f"({row['tune_over_40_reference_runs']:.2f}x); agreement "
        f"{agreement['within_5pc_and_1s']}/{agreement['fast_settled']}"
    )
    return row


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON file."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "tuning.json")
    ap.add_argument("--smoke", action="store_true", help="tiny budgets, for CI")
    ap.add_argument("--only", choices=("paper", "generated", "random", "mixed"))
    args = ap.parse_args(argv)
    doc = {"benchmark": "tuning", "smoke": args.smoke, **machine()}
    if args.out.exists():  # keep the other part when only one is rerun
        old = json.loads(args.out.read_text())
        doc.update({k: old[k] for k in ("paper", "generated", "random", "mixed") if k in old})
    if args.only in (None, "paper"):
        doc["paper"] = paper(args.smoke)
    if args.only in (None, "generated"):
        seeds = GENERATED_SEEDS[:1] if args.smoke else GENERATED_SEEDS
        doc["generated"] = [_generated(s, args.smoke) for s in seeds]
    if args.only in (None, "mixed"):
        doc["mixed"] = [_mixed(n, args.smoke) for n in (MIXED_NS[:1] if args.smoke else MIXED_NS)]
    if args.only in (None, "random"):
        doc["random"] = [_random(n, args.smoke) for n in ((4,) if args.smoke else RANDOM_NS)]
    write_json(doc, args.out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
