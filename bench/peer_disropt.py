"""The distributed-optimisation peers: DISROPT's GradientTracking and consensus ADMM.

For each case of ``bench/communication.py`` (same costs ``f_i``, same digraph, the same
initial conditions: ``x_i^0 = z_i(0)`` of each initial seed), DISROPT 0.1.9's
``disropt.algorithms.GradientTracking`` solves ``min sum_i f_i`` and we count the messages
each agent sends until every local estimate is, and stays, within 1e-2 / 1e-3 of ``y*``.

Not like for like: DISROPT solves the optimisation only (no plant, no control updates);
it runs in synchronous rounds, and a "message" is one iteration's broadcast to all
out-neighbours (DISROPT sends x_i and the tracker d_i as two MPI sends per out-neighbour,
which is also reported).

Weights: ``GradientTracking`` needs a doubly-stochastic W. The graphs are weight-balanced,
so ``W = I - L / (1 + d_max)`` is doubly stochastic on exactly the same edges (checked).
The stepsize is tuned per case on a grid (the one with the fewest median iterations to
1e-3) with the single-process implementation below, then used by DISROPT.

How it runs: N = 4 and 16 under MPI as DISROPT's users run it
(``mpirun -n N python bench/peer_disropt.py --worker SPEC``, mpirun from the ``mpich``
wheel), one process per agent. N = 64 uses the faithful single-process implementation
(``gradient_tracking`` below: the same update, vectorised), because 64 MPI processes on a
2-core machine shared with test suites are too slow. Where MPI runs, the JSON also records
the largest difference between DISROPT's iterates and that implementation's.

Each case's ``admm`` entry is the second peer, DISROPT's ``ADMM`` with its penalty from a
grid, run the same way (MPI up to N = 16): how it differs is in ``bench/peer_admm.py``.

    python bench/peer_disropt.py [--out bench/results/peer_disropt.json] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from peer_admm import PENALTIES, consensus_admm, stacked_hessian, undirected  # noqa: E402
from results_io import machine, write_json  # noqa: E402

__all__ = ["doubly_stochastic", "gradient_tracking", "main"]

STEPSIZES = (0.005, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5)
MPI_MAX_N = 16


def doubly_stochastic(lap: np.ndarray) -> np.ndarray:
    """``W = I - L / (1 + d_max)``: doubly stochastic when the digraph is weight-balanced."""
    lap = np.asarray(lap, dtype=float)
    w = np.eye(lap.shape[0]) - lap / (1.0 + float(np.max(np.diag(lap))))
    if np.any(w < -1e-15):
        raise ValueError("W has a negative entry")
    if not (np.allclose(w.sum(axis=1), 1.0) and np.allclose(w.sum(axis=0), 1.0)):
        raise ValueError("W is not doubly stochastic: the graph is not weight-balanced")
    return w


def gradient_tracking(w, grad, x0, stepsize: float, iterations: int) -> np.ndarray:
    """DISROPT's GradientTracking update for all agents at once; rows: x after k iterations.

    ``x+ = W x - s d``, ``d+ = W d + grad(x+) - grad(x)``, ``d_0 = grad(x_0)``; row 0 is
    ``x_0``.
    """
    x = np.asarray(x0, dtype=float).copy()
    d = grad(x)
    g = d.copy()
    out = np.empty((iterations + 1, x.size))
    out[0] = x
    for k in range(iterations):
        xn = w @ x - stepsize * d
        gn = grad(xn)
        d = w @ d + gn - g
        x, g = xn, gn
        out[k + 1] = x
        if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > 1e12:
            out[k + 1 :] = np.nan  # diverged (a stepsize too large): never settles
            break
    return out


def _case_problem(case: dict, seeds: list[int]):
    from communication import with_initial_seed

    sc = with_initial_seed(case["data"], seeds[0], case["name"])
    x0 = [[a.z0 for a in with_initial_seed(case["data"], s, case["name"]).agents] for s in seeds]
    return sc, np.array(x0)


def _tune(w, grad, x0s, y_star, iterations):
    from etoc_plant_sim.convergence import iterations_to_tolerance

    best = None
    trials = {}
    for s in STEPSIZES:
        ks = []
        for x0 in x0s:
            try:
                with np.errstate(all="ignore"):
                    est = gradient_tracking(w, grad, x0, s, iterations)
            except (OverflowError, ValueError):  # diverged inside a cost's gradient
                ks.append(None)
                continue
            ks.append(iterations_to_tolerance(est, y_star, 1e-3))
        med = None if any(k is None for k in ks) else float(np.median(ks))
        trials[str(s)] = med
        if med is not None and (best is None or med < best[1]):
            best = (s, med)
    if best is None:
        raise RuntimeError(f"no stepsize in {STEPSIZES} converges within {iterations} iterations")
    return best[0], trials


def _worker(spec_path: str) -> int:
    """One MPI rank = one DISROPT agent; rank 0 writes every initial condition's iterates."""
    from disropt.agents import Agent
    from disropt.algorithms import GradientTracking
    from disropt.functions import AbstractFunction
    from disropt.problems import Problem
    from mpi4py import MPI
    from peer_admm import disropt_admm_class

    from etoc_plant_sim.cost import parse_cost

    spec = json.loads(Path(spec_path).read_text())
    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    n = spec["n"]
    if comm.Get_size() != n:
        raise SystemExit(f"peer worker: expected {n} MPI processes, got {comm.Get_size()}")
    cost = parse_cost(spec["costs"][rank], f"agent {rank + 1} cost")
    w = np.array(spec["W"])

    class EtocCost(AbstractFunction):
        """``f_i`` of the scenario, its gradient from the project's sympy derivative."""

        input_shape = (1, 1)
        output_shape = (1, 1)
        differentiable = True

        def eval(self, x):  # safe: the method DISROPT's AbstractFunction interface calls
            return np.array([[cost.f(float(np.ravel(x)[0]))]])

        def subgradient(self, x, **kwargs):
            return np.array([[cost.grad(float(np.ravel(x)[0]))]])

    if spec["algorithm"] == "admm":
        adj = np.array(spec["adjacency"])
        nbrs = [j for j in range(n) if adj[rank, j] > 0]
        agent = Agent(in_neighbors=nbrs, out_neighbors=list(nbrs))
    else:
        in_nb = [j for j in range(n) if j != rank and w[rank, j] > 0]
        out_nb = [i for i in range(n) if i != rank and w[i, rank] > 0]
        agent = Agent(
            in_neighbors=in_nb, out_neighbors=out_nb, in_weights=list(w[rank]), auto_local=False
        )
    agent.set_problem(Problem(EtocCost()))
    seqs, walls = [], []
    for x0s in spec["x0"]:
        x0 = np.array([[x0s[rank]]])
        if spec["algorithm"] == "admm":
            lambdas = {j: np.zeros((1, 1)) for j in [*agent.in_neighbors, rank]}
            alg = disropt_admm_class()(
                agent, lambdas, x0, cost.grad_np, cost.hess_np, enable_log=True
            )
            run = {"penalty": float(spec["penalty"])}
        else:
            alg = GradientTracking(agent, x0, enable_log=True)
            run = {"stepsize": float(spec["stepsize"])}
        comm.Barrier()
        t0 = time.perf_counter()
        seq = alg.run(iterations=spec["iterations"], **run)
        walls.append(time.perf_counter() - t0)
        seq = seq[0] if isinstance(seq, tuple) else seq  # ADMM: (x, lambda, z) sequences
        seqs.append(np.concatenate([[x0s[rank]], np.ravel(seq)]))
    gathered = comm.gather(np.array(seqs), root=0)
    wall = comm.gather(walls, root=0)
    if rank == 0:
        est = np.stack(gathered, axis=-1)  # (ic, k, agent)
        np.savez(spec["result"], estimates=est, wall=np.array(wall))
    return 0


def _mpirun() -> str | None:
    here = Path(sys.executable).parent / "mpirun"
    return str(here) if here.exists() else shutil.which("mpirun")


def _run_mpi(mpirun, n, spec, log) -> tuple[np.ndarray, float, np.ndarray]:
    with tempfile.TemporaryDirectory() as tmp:
        spec = {**spec, "result": str(Path(tmp) / "result.npz")}
        sp = Path(tmp) / "spec.json"
        sp.write_text(json.dumps(spec))
        cmd = [mpirun, "-n", str(n), sys.executable, str(Path(__file__).resolve()), "--worker"]
        cmd.append(str(sp))
        log(f"  {' '.join(cmd[:3])} python peer_disropt.py --worker ...")
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(
                f"mpirun -n {n} failed with status {proc.returncode}:\n"
                + (proc.stderr or proc.stdout)[-3000:]
            )
        data = np.load(spec["result"])
        return data["estimates"], wall, data["wall"]


def _versions() -> dict:
    out = {}
    for mod in ("disropt", "mpi4py", "mpich"):
        try:
            out[mod] = version(mod)
        except PackageNotFoundError:
            out[mod] = None
    return out


def _settling(est, y_star: float, messages, sends, log, label: str) -> dict:
    """Per tolerance: iterations to settle per initial condition, and the messages (and
    point-to-point sends) per agent that took, as ``messages(k)`` / ``sends(k)``."""
    from etoc_plant_sim.convergence import iterations_to_tolerance

    out = {}
    for tol in (1e-2, 1e-3):
        ks = [iterations_to_tolerance(e, y_star, tol) for e in est]

        def spread(values):
            ok = [v for v in values if v is not None]
            return {
                "median": float(np.median(ok)) if ok else None,
                "min": min(ok) if ok else None,
                "max": max(ok) if ok else None,
            }

        per_agent = spread([None if k is None else messages(k) for k in ks])
        per_agent.update(settled_runs=sum(k is not None for k in ks), runs=len(ks))
        out[f"{tol:g}"] = {
            "iterations_per_ic": ks,
            "messages_per_agent": per_agent,
            "mpi_sends_per_agent_mean": spread([None if k is None else sends(k) for k in ks]),
        }
        log(f"  {label}: to {tol:g}: messages per agent median {per_agent['median']}")
    return out


def _over_mpi(row, ref, ref_k, iterations, spec, use_mpi, mpirun, name, log):
    """Run ``spec`` under MPI a margin past the slowest settling of the single-process
    run, or say why not; returns the iterates to count."""
    n = spec["n"]
    if use_mpi and mpirun is not None and all(k is not None for k in ref_k):
        # The same update; oversubscribed MPI ranks are slow per round, so not 5000 of them.
        iterations = min(iterations, int(1.5 * max(ref_k)) + 20)
        ref = ref[:, : iterations + 1]
        est, wall, per_rank = _run_mpi(mpirun, n, {**spec, "iterations": iterations}, log)
        row.update(
            runner=f"DISROPT {name} over MPI (mpirun -n {n})",
            mpi_iterations=iterations,
            mpi_wall_s=wall,
            mpi_run_wall_s_per_ic=[float(v) for v in np.max(per_rank, axis=0)],
            max_diff_vs_single_process=float(np.max(np.abs(est - ref))),
        )
        return est
    why = (
        ("mpirun not found" if mpirun is None else "not converged in the tuning run")
        if use_mpi
        else f"N = {n} > {MPI_MAX_N}: too many MPI processes for 2 shared cores"
    )
    if use_mpi:
        log(f"  peer: {why}; falling back to the single-process {name}")
    row.update(runner=f"single-process {name} (same update; {why})")
    return ref


def run_case(
    case: dict, seeds, iterations, use_mpi, mpirun, log=print, smoke: bool = False
) -> dict:
    """Tune the stepsize, run DISROPT (or the faithful implementation), count messages."""
    from etoc_plant_sim.convergence import iterations_to_tolerance
    from etoc_plant_sim.cost import stacked_gradient

    sc, x0s = _case_problem(case, seeds)
    n = len(sc.agents)
    lap = np.asarray(sc.graph.L, dtype=float)
    w = doubly_stochastic(lap)
    costs = [a.cost for a in sc.agents]
    grad = stacked_gradient(costs)
    step, trials = _tune(w, grad, x0s, sc.y_star, iterations)
    ref = np.stack([gradient_tracking(w, grad, x0, step, iterations) for x0 in x0s])
    row = {
        "name": case["name"],
        "agents": n,
        "y_star": sc.y_star,
        "stepsize": step,
        "stepsize_trials": trials,
        "iterations_run": iterations,
        "initial_seeds": list(seeds),
        "out_degree": [int(v) for v in (w > 0).sum(axis=0) - 1],
    }
    ref_k = [iterations_to_tolerance(e, sc.y_star, 1e-3) for e in ref]
    spec = {"algorithm": "gt", "n": n, "W": w.tolist(), "costs": [c.text for c in costs]}
    spec.update(x0=x0s.tolist(), stepsize=step)
    est = _over_mpi(row, ref, ref_k, iterations, spec, use_mpi, mpirun, "GradientTracking", log)
    outdeg = float(np.mean(row["out_degree"]))
    # DISROPT sends x_i and d_i as two MPI messages per out-neighbour per iteration.
    row.update(
        _settling(est, sc.y_star, lambda k: float(k), lambda k: 2 * k * outdeg, log, row["name"])
    )
    row["admm"] = admm_case(sc, costs, grad, x0s, use_mpi, mpirun, log, smoke)
    return row


def admm_case(sc, costs, grad, x0s, use_mpi, mpirun, log, smoke: bool = False) -> dict:
    """Consensus ADMM on the same costs and initial values, the graph taken undirected;
    the penalty is the grid's best median iterations to 1e-3 on the first 3 conditions.
    ``smoke``: three penalties tried for 100 iterations, then 200 (the grid took 54 of
    the smoke's 61 s, each trial running its 400 iterations to the end)."""
    from etoc_plant_sim.convergence import iterations_to_tolerance

    penalties, trial_iterations, iterations = (
        ((0.5, 1.5, 5.0), 100, 200) if smoke else (PENALTIES, 400, 1000)
    )

    adj = undirected(sc.graph.L)
    hess = stacked_hessian(costs)

    def run(x0, rho, k):
        with np.errstate(all="ignore"):
            return consensus_admm(adj, grad, hess, x0, rho, k)

    trials = {}
    for rho in penalties:
        ks = [
            iterations_to_tolerance(run(x0, rho, trial_iterations), sc.y_star, 1e-3)
            for x0 in x0s[:3]
        ]
        trials[str(rho)] = None if None in ks else float(np.median(ks))
    ok = {r: k for r, k in trials.items() if k is not None}
    if not ok:
        raise RuntimeError(
            f"no ADMM penalty in {penalties} converges within {trial_iterations} iterations"
        )
    rho = float(min(ok, key=ok.get))
    ref = np.stack([run(x0, rho, iterations) for x0 in x0s])
    ref_k = [iterations_to_tolerance(e, sc.y_star, 1e-3) for e in ref]
    n = len(costs)
    row = {"penalty": rho, "penalty_trials": trials, "iterations_run": iterations}
    row["degree"] = [int(v) for v in adj.sum(axis=1)]
    spec = {"algorithm": "admm", "n": n, "W": np.eye(n).tolist(), "adjacency": adj.tolist()}
    spec.update(costs=[c.text for c in costs], x0=x0s.tolist(), penalty=rho)
    est = _over_mpi(row, ref, ref_k, iterations, spec, use_mpi, mpirun, "ADMM", log)
    deg = float(adj.sum(axis=1).mean())
    # Two dependent rounds per iteration plus the first z; three MPI exchanges per
    # neighbour per iteration (x, lambda, z) plus the first z.
    row.update(
        _settling(est, sc.y_star, lambda k: 2.0 * k + 1, lambda k: (3 * k + 1) * deg, log, "ADMM")
    )
    return row


def main(argv: list[str] | None = None) -> int:
    """Run the peer benchmark (or, with ``--worker``, one MPI rank) and write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "peer_disropt.json"
    )
    ap.add_argument("--smoke", action="store_true", help="N = 4, few iterations, 2 conditions")
    ap.add_argument("--worker", metavar="SPEC", help=argparse.SUPPRESS)
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args(argv)
    if args.worker:
        return _worker(args.worker)
    from communication import case_seeds, scenario_cases

    mpirun = _mpirun()
    if mpirun is None:
        print("peer: mpirun not found (pip install mpich); using the single-process version")
    seeds = [1, 2] if args.smoke else list(range(1, max(10, args.runs) + 1))
    cases = scenario_cases(args.smoke)[:1] if args.smoke else scenario_cases(False)
    iterations = 60 if args.smoke else 5000
    t0 = time.perf_counter()
    rows = []
    for case in cases:
        n = len(case["data"]["agents"])
        print(f"peer: {case['name']} (N = {n})", flush=True)
        seeds_of = case_seeds(case, seeds)
        rows.append(run_case(case, seeds_of, iterations, n <= MPI_MAX_N, mpirun, smoke=args.smoke))
    doc = {
        "benchmark": "peer_disropt",
        "smoke": args.smoke,
        **machine(),
        "versions": _versions(),
        "mpirun": mpirun,
        "algorithm": "disropt.algorithms.GradientTracking, W = I - L / (1 + d_max)",
        "message": "one iteration's broadcast of (x_i, d_i) to all out-neighbours",
        "admm": "disropt.algorithms.admm.ADMM on the graph taken undirected, penalty from a "
        "grid; a message is one round's send to all neighbours, 2 per iteration + 1 "
        "(bench/peer_admm.py)",
        "rule": "iterations from the first from which max_i |x_i - y*| <= tol holds to the end",
        "wall_s": time.perf_counter() - t0,
        "cases": rows,
    }
    write_json(doc, args.out, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
