"""Trigger design: the parameters that need the fewest broadcasts to reach a tolerance.

The theorem's bounds say which parameters are safe, not which are economical, and the
economical ones are found by simulation: each trial runs the twin over several initial
conditions and counts events up to the settling tick (the rule of
:func:`etoc_plant_sim.convergence.events_to_tolerance`, which the benchmarks use too).

The optimiser is scipy's ``differential_evolution``: already a dependency, seeded (the same
seed gives the same result; with ``vectorized=True`` a generation is evaluated as one batch
and the update is deferred, so the result does not depend on how many processes evaluate
it), global and derivative-free, which the objective needs: event counts are integers and
chaotic in the parameters (docs/design.md#per-agent-event-counts-are-chaotic), so there
is no gradient to follow. A batch is spread over a ``fork`` process pool. Plain functions
and data; no ROS, no file I/O.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from .convergence import events_to_tolerance
from .errors import EtocError, StepError
from .scenario import Scenario
from .twin import run_twin, run_twin_vectorised

__all__ = [
    "CONTROL_WEIGHT",
    "DEFAULT_BOUNDS",
    "DRAW_SEED_BASE",
    "TUNABLE",
    "SearchSpace",
    "Trial",
    "TuneError",
    "TuneResult",
    "evaluate",
    "search_space",
    "tune",
]

TUNABLE = ("alpha", "beta", "c1", "gamma", "c1_comm", "gamma_comm")
# Log-uniform search bounds. beta * lambda_N * h must stay well below 2 for the held
# coupling to be stable (lambda_N = 2.78 for the paper's graph: beta <= 50 at h = 10 ms
# gives 1.4); alpha above 20 makes the paper's stiff costs need many z substeps per tick.
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "alpha": (0.1, 20.0),
    "beta": (0.5, 50.0),
    "c1": (1e-3, 10.0),
    "gamma": (1e-2, 2.0),
    "c1_comm": (1e-3, 10.0),
    "gamma_comm": (1e-2, 2.0),
}
CONTROL_WEIGHT = 0.1  # objective = broadcasts + CONTROL_WEIGHT * control updates (medians)
DRAW_SEED_BASE = 10_000  # initial conditions 2..K are draws with seeds 10001, 10002, ...
INFEASIBLE = 1e9  # objective of a trial with an unsettled run (plus how far from settling)
THEOREM_MARGIN = 0.999  # strict inequalities of Theorem 1: stay this fraction below the bound
POPULATION_PER_PARAMETER = 8  # differential evolution's population, per free parameter


class TuneError(EtocError, ValueError):
    """Tuning input that cannot work (unknown parameter, bad bound, nothing ever settles)."""


@dataclass(frozen=True)
class Trial:
    """One parameter set over all initial conditions; counts are medians over them."""

    params: dict[str, float]
    broadcasts: float | None
    control_updates: float | None
    t_settle: float | None
    settled_runs: int
    runs: int
    final_error: float
    score: float
    broadcasts_run: float | None = None  # medians over the whole horizon, not just to settling
    control_updates_run: float | None = None

    @property
    def feasible(self) -> bool:
        """Every initial condition reached and stayed within the tolerance by the horizon."""
        return self.settled_runs == self.runs

    def to_dict(self) -> dict[str, Any]:
        """The ``baseline`` / ``best`` objects of ``etoc tune --json``."""
        return {
            "params": dict(self.params),
            "broadcasts": self.broadcasts,
            "control_updates": self.control_updates,
            "t_settle": self.t_settle,
            "settled_runs": self.settled_runs,
            "runs": self.runs,
            "final_error": self.final_error,
            "score": self.score,
            "broadcasts_run": self.broadcasts_run,
            "control_updates_run": self.control_updates_run,
        }


@dataclass(frozen=True)
class SearchSpace:
    """Free parameters, their log10 bounds, and the Theorem 1 caps when asked for.

    With ``gamma_cap`` set, the coordinate of ``gamma`` is ``log10(gamma / bound)`` where
    ``bound = min(gamma_cap, gamma_comm)``: every point of the box then meets
    ``gamma < min(1, 1/(2 max lambda_max(P_i)), gamma~)`` however gamma~ moves.
    """

    free: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    fixed: dict[str, float]
    gamma_cap: float | None = None

    def params(self, x: Sequence[float]) -> dict[str, float]:
        """The parameter set at point ``x`` of the box (free ones decoded, fixed ones kept)."""
        p = dict(self.fixed)
        for name, value in zip(self.free, x, strict=True):
            p[name] = float(10.0 ** float(value))
        if self.gamma_cap is not None and "gamma" in self.free:
            p["gamma"] = p["gamma"] * min(self.gamma_cap, p["gamma_comm"])
        return p

    def point(self, params: dict[str, float]) -> np.ndarray | None:
        """Inverse of :meth:`params`; ``None`` if ``params`` lies outside the box."""
        q = dict(params)
        if self.gamma_cap is not None and "gamma" in self.free:
            q["gamma"] = q["gamma"] / min(self.gamma_cap, q["gamma_comm"])
        if any(not q[n] > 0 for n in self.free):
            return None
        x = np.array([math.log10(q[n]) for n in self.free])
        inside = np.all(x >= self.lower) and np.all(x <= self.upper)
        return x if inside else None


def search_space(
    scenario: Scenario,
    free: Sequence[str] = TUNABLE,
    theorem: bool = False,
    bounds: dict[str, tuple[float, float]] | None = None,
) -> SearchSpace:
    """The box to search: ``free`` parameters log-uniform, the rest as in ``scenario``.

    ``theorem=True`` keeps only points meeting the Theorem 1 conditions that can be met:
    ``gamma~ < min(1, eta/2)`` (``min(1, .)`` without a given eta, which is then free to
    exceed 2 gamma~), ``gamma < min(1, 1/(2 max lambda_max(P_i)), gamma~)``; ``c0 = c~0 = 0``
    already meets ``c0 >= c~0``. A fixed parameter that breaks them is an error.
    """
    unknown = [n for n in free if n not in TUNABLE]
    if unknown or not free:
        what = ", ".join(unknown) if unknown else "nothing"
        raise TuneError(f"--free: unknown parameter {what}; choose from {','.join(TUNABLE)}")
    free = tuple(n for n in TUNABLE if n in free)  # canonical order, no repeats
    box = dict(DEFAULT_BOUNDS, **(bounds or {}))
    p = scenario.params
    fixed = {n: float(getattr(p, n)) for n in TUNABLE}
    gamma_cap = None
    if theorem:
        comm_cap = min(1.0, p.eta / 2) if p.eta is not None else 1.0
        lam_p = max(a.gains.lambda_max_P for a in scenario.agents)
        gamma_cap = min(1.0, 1.0 / (2.0 * lam_p))
        lo, hi = box["gamma_comm"]
        box["gamma_comm"] = (lo, min(hi, THEOREM_MARGIN * comm_cap))
        # gamma's coordinate is its fraction of the bound (see SearchSpace)
        box["gamma"] = (min(1e-2, THEOREM_MARGIN / 10), THEOREM_MARGIN)
        if "gamma_comm" not in free and not fixed["gamma_comm"] < comm_cap:
            raise TuneError(
                f"{scenario.source}: params.gamma_comm = {fixed['gamma_comm']:g} breaks "
                f"Theorem 1 (gamma~ < {comm_cap:g}) and is not in --free"
            )
        if "gamma" not in free:
            bound = min(gamma_cap, fixed["gamma_comm"]) if "gamma_comm" not in free else gamma_cap
            if not fixed["gamma"] < bound:
                raise TuneError(
                    f"{scenario.source}: params.gamma = {fixed['gamma']:g} breaks Theorem 1 "
                    f"(gamma < {bound:g}) and is not in --free"
                )
            lo, hi = box["gamma_comm"]  # gamma~ must stay above the fixed gamma
            box["gamma_comm"] = (max(lo, fixed["gamma"] / THEOREM_MARGIN), hi)
            gamma_cap = None  # gamma stays as given; only gamma~ moves
    for name in free:
        lo, hi = box[name]
        if not (0 < lo < hi and math.isfinite(hi)):
            raise TuneError(f"bounds of {name}: expected 0 < lower < upper, got [{lo}, {hi}]")
    return SearchSpace(
        free=free,
        lower=np.log10([box[n][0] for n in free]),
        upper=np.log10([box[n][1] for n in free]),
        fixed=fixed,
        gamma_cap=gamma_cap,
    )


def _median(values: Sequence[float]) -> float:
    return float(np.median(values))


def evaluate(runs: Sequence[Scenario], params: dict[str, float], tol: float) -> Trial:
    """Run every initial condition of ``runs`` with ``params``; medians of the counts.

    Counts are summed over agents, up to and including the settling tick. A run that
    diverges (the z solver gives up, or values overflow) counts as not settled.
    """
    bcs: list[int] = []
    ctls: list[int] = []
    ts: list[float] = []
    whole: list[tuple[int, int]] = []
    worst = 0.0
    for base in runs:
        sc = base.with_params(**params)
        twin = run_twin_vectorised if _vectorise(sc) else run_twin
        try:
            with np.errstate(all="ignore"):
                res = twin(sc, sample_every=1, record_events=True)
        except (StepError, FloatingPointError, OverflowError):
            worst = math.inf
            continue
        whole.append((sum(res.comm_counts.values()), sum(res.control_counts.values())))
        err = res.max_abs_error
        worst = max(worst, err if math.isfinite(err) else math.inf)
        settled = events_to_tolerance(res, tol)
        if settled["tick"] is None:
            continue
        bcs.append(sum(settled["broadcasts"].values()))
        ctls.append(sum(settled["control_updates"].values()))
        ts.append(settled["t"])
    n_ok = len(bcs)
    if n_ok == len(runs):
        bc, ctl, t = _median(bcs), _median(ctls), _median(ts)
        score = bc + CONTROL_WEIGHT * ctl
    else:
        bc = _median(bcs) if bcs else None
        ctl = _median(ctls) if ctls else None
        t = _median(ts) if ts else None
        # ranks unsettled trials: fewer unsettled runs first, then a smaller final error
        gap = math.log10(1.0 + worst / tol) if math.isfinite(worst) else 1e3
        score = INFEASIBLE * (1 + len(runs) - n_ok) + min(gap, 1e3)
    runs_bc = _median([w[0] for w in whole]) if whole else None
    runs_ctl = _median([w[1] for w in whole]) if whole else None
    return Trial(dict(params), bc, ctl, t, n_ok, len(runs), worst, score, runs_bc, runs_ctl)


def _vectorise(sc: Scenario) -> bool:
    """Large all-quadratic scenarios use the vectorised twin (exact z update); the rest
    the reference twin, which is what the agent nodes run event for event."""
    return len(sc.agents) > 8 and all(a.cost.quadratic is not None for a in sc.agents)


@dataclass
class TuneResult:
    """The baseline, every trial in evaluation order, and the best trial."""

    baseline: Trial
    trials: list[Trial] = field(default_factory=list)

    @property
    def best(self) -> Trial:
        """The lowest objective over all trials (first one on ties)."""
        return min(self.trials, key=lambda t: t.score)

    @property
    def evaluations(self) -> int:
        """Number of parameter sets evaluated (the baseline not counted)."""
        return len(self.trials)


# The pool's workers read the problem from here: set before the fork, so the scenarios
# (whose cost functions are generated code that does not pickle) are inherited.
_PROBLEM: tuple[Sequence[Scenario], float] | None = None


def _evaluate_forked(params: dict[str, float]) -> Trial:
    assert _PROBLEM is not None
    runs, tol = _PROBLEM
    return evaluate(runs, params, tol)


class _Batches:
    """The vectorised objective: a generation in, scores out, every trial kept."""

    def __init__(self, space, runs, tol, result, budget, mapper, progress):
        self.space, self.runs, self.tol = space, runs, tol
        self.result, self.budget, self.map, self.progress = result, budget, mapper, progress

    def __call__(self, xs: np.ndarray) -> np.ndarray:
        points = np.atleast_2d(xs.T)  # scipy passes (parameters, population)
        room = self.budget - self.result.evaluations
        params = [self.space.params(x) for x in points[:room]]
        trials = list(self.map(_evaluate_forked, params))
        for t in trials:
            self.result.trials.append(t)
            if self.progress is not None:
                self.progress(1)
        scores = [t.score for t in trials] + [math.inf] * (len(points) - len(trials))
        return np.array(scores)


def tune(
    runs: Sequence[Scenario],
    space: SearchSpace,
    tol: float,
    budget: int,
    seed: int = 0,
    workers: int = 2,
    progress: Callable[[int], None] | None = None,
) -> TuneResult:
    """Search ``space`` with at most ``budget`` trials; ``runs`` are the initial conditions.

    The initial population is a seeded Latin hypercube plus the baseline (the scenario's own
    parameters) when it lies in the box, so the result is never worse than the baseline.
    Raises ``TuneError`` if no trial settles in every run.
    """
    global _PROBLEM
    if budget < 1:
        raise TuneError(f"--budget: expected an integer >= 1, got {budget}")
    _PROBLEM = (tuple(runs), float(tol))
    baseline = evaluate(runs, {n: space.fixed[n] for n in TUNABLE}, tol)
    result = TuneResult(baseline)
    dim = len(space.free)
    size = max(5, min(POPULATION_PER_PARAMETER * dim, budget))
    init = qmc.scale(qmc.LatinHypercube(d=dim, seed=seed).random(size), space.lower, space.upper)
    start = space.point(baseline.params)
    if start is not None:
        init[0] = start
    pool = None
    try:
        if workers > 1:
            pool = multiprocessing.get_context("fork").Pool(workers)
            mapper = pool.map
        else:
            mapper = map
        objective = _Batches(space, runs, tol, result, budget, mapper, progress)
        if budget < size:  # too few for a generation: the Latin hypercube only
            objective(init[:budget].T)
        else:
            differential_evolution(
                objective,
                bounds=list(zip(space.lower, space.upper, strict=True)),
                init=init,
                maxiter=budget // size - 1,  # the initial population is one generation
                seed=seed,
                polish=False,
                tol=0.0,
                atol=0.0,
                vectorized=True,
                updating="deferred",
            )
    finally:
        if pool is not None:
            pool.close()
            pool.join()
        _PROBLEM = None
    if not result.best.feasible:
        raise TuneError(
            f"no trial settled within tol = {tol:g} by the horizon in every initial condition "
            f"({result.evaluations} trials); try a longer --horizon or a larger --tol"
        )
    return result
