"""Trigger design: the parameters that need the fewest broadcasts to reach a tolerance.

The theorem's bounds say which parameters are safe, not which are economical, and the
economical ones are found by simulation: each trial runs the twin over several initial
conditions and counts events up to the settling tick (the rule of
:func:`etoc_plant_sim.convergence.events_to_tolerance`, which the benchmarks use too).

The search (:func:`tune`) starts from the scenario's own parameters and runs in batches of
``BATCH`` parameter sets, each evaluated by the fast batched evaluator
(:mod:`etoc_plant_sim.batch`: all trials x initial conditions of a batch in one numpy run).
A batch mixes a local search around the incumbent (first a coordinate pattern of +-sigma
along every free parameter, then Gaussian samples with a success-adapted step sigma and a
line step along the last improvement) with global scrambled-Halton points over the whole
box, so a budget smaller than one batch still moves away from the start. Event counts are
integers and chaotic in the parameters, so the search is derivative-free. The batch shape
and its split into chunks of ``CHUNK`` trials are fixed by the search, so the same seed
gives the same result for any number of worker processes (a ``fork`` pool maps chunks).

The fast evaluator is not bit-identical to the reference twin (RK4 substeps for the z ODE
instead of Dormand-Prince), so the fast winner is checked by the reference twin and, if the
two disagree (reference not feasible, or its objective more than ``AGREE`` off), the best
``FINALISTS`` are re-ranked by the reference. Every figure reported and written is the
reference twin's. Plain functions and data; no ROS, no file I/O.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.stats import qmc

from .batch import BatchResult, run_batch
from .convergence import max_error_series, settling_index
from .errors import EtocError, StepError
from .scenario import Scenario
from .tune_bounds import DEFAULT_BOUNDS, TUNABLE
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
    "rounded",
    "search_space",
    "steady_until",
    "tune",
]

CONTROL_WEIGHT = 0.1  # objective = broadcasts + CONTROL_WEIGHT * control updates (medians)
DRAW_SEED_BASE = 10_000  # initial conditions 2..K are draws with seeds 10001, 10002, ...
INFEASIBLE = 1e9  # objective of a trial with an unsettled run (plus how far from settling)
THEOREM_MARGIN = 0.999  # strict inequalities of Theorem 1: stay this fraction below the bound
BATCH = 24  # parameter sets per search batch (fixed: the result does not depend on workers)
CHUNK = 12  # parameter sets per process task within a batch
GLOBAL_PER_BATCH = 3  # of each batch: scrambled-Halton points over the whole box
SIGMA0 = 0.3  # initial local step, log10 units (a factor of 2)
SIGMA_MIN, SIGMA_MAX = 0.02, 1.0
FINALISTS = 4  # best fast trials re-ranked by the reference twin when the two disagree
LASTING_GROUP = 12  # best fast trials rerun to 5 x t_settle at a time (one chunk)
LASTING_ROUNDS = 4  # groups tried before giving up
MAX_CHECKS = 3 * FINALISTS  # when none of the best few lasts, how far down to look
AGREE = 0.05  # relative objective difference within which the two evaluators agree
C0_PER_TOL = 0.1  # c0 = c0_comm = max(own, C0_PER_TOL * tol): Corollary 1 b's error band
STEADY_FACTOR = 5.0  # the reference checks the steady state up to max(T, 5 x t_settle)
STEADY_WEIGHT_S = 2.0  # objective += 2 s x (steady broadcasts + 0.1 control updates per s)
UNSEEN_SEED_BASE = 20_000  # the tuned params are reported on draws 20001..20005
UNSEEN_RUNS = 5
SIGNIFICANT = 3  # digits of the tuned parameters written to the scenario
REFERENCE_RESERVE = 8.0  # --time-limit: the checks take about 8 x the baseline's runs
CONSTRAINT_PENALTY = INFEASIBLE / 2  # a settled trial over --max-control-ratio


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
    steady_broadcasts_per_s: float | None = None  # medians, after settling to steady_horizon
    steady_control_updates_per_s: float | None = None
    steady_horizon: float | None = None  # the run length (s) of the steady-state check
    evaluator: str = "reference"  # or "fast" (etoc_plant_sim.batch)

    @property
    def objective_to_settle(self) -> float | None:
        """Broadcasts + CONTROL_WEIGHT x control updates to settling (medians)."""
        if self.broadcasts is None or self.control_updates is None:
            return None
        return self.broadcasts + CONTROL_WEIGHT * self.control_updates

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
            "steady_broadcasts_per_s": self.steady_broadcasts_per_s,
            "steady_control_updates_per_s": self.steady_control_updates_per_s,
            "steady_horizon": self.steady_horizon,
            "objective_to_settle": self.objective_to_settle,
            "evaluator": self.evaluator,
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


def _score(
    bcs: Sequence[float],
    ctls: Sequence[float],
    steady: Sequence[tuple[float, float]],
    n_runs: int,
    worst: float,
    tol: float,
) -> float:
    """The objective: medians to settling, plus the weighted steady state; or a penalty."""
    if len(bcs) == n_runs:
        score = _median(bcs) + CONTROL_WEIGHT * _median(ctls)
        if steady:
            rate = _median([b + CONTROL_WEIGHT * c for b, c in steady])
            score += STEADY_WEIGHT_S * rate
        return score
    # ranks unsettled trials: fewer unsettled runs first, then a smaller final error
    gap = math.log10(1.0 + worst / tol) if math.isfinite(worst) else 1e3
    return INFEASIBLE * (1 + n_runs - len(bcs)) + min(gap, 1e3)


def _reference_run(base: Scenario, params: dict[str, float], tol: float, until: float):
    """One reference run to ``until``: ``(settle tick by base's horizon, counts, steady,
    whole-run counts, final error)``; settle tick ``None`` if it does not settle by the
    horizon or leaves the band before ``until``."""
    horizon = base.params.duration
    sc = base.with_params(**params, duration=max(until, horizon))
    twin = run_twin_vectorised if len(sc.agents) > 8 else run_twin
    with np.errstate(all="ignore"):
        res = twin(sc, sample_every=1, record_events=True)
    _, err = max_error_series(res)
    n_t = round(horizon / res.h)
    k = settling_index(err[: n_t + 1], tol)
    whole = (sum(res.comm_counts.values()), sum(res.control_counts.values()))
    final = float(np.max(err[: n_t + 1][-1:])) if err.size else math.inf
    if k is not None and not np.all(err[k:] <= tol):
        k = None  # settled by T but left the band before `until`: the savings do not last
    if k is None:
        return None, None, None, whole, final
    bc = ctl = 0
    bc_after = ctl_after = 0
    for e in res.events:
        before = e["tick"] <= k
        if e["kind"] == "comm":
            bc += before
            bc_after += not before
        else:
            ctl += before
            ctl_after += not before
    span = (res.n_ticks - k) * res.h
    steady = (bc_after / span, ctl_after / span) if span > 0 else None
    return k * res.h, (bc, ctl), steady, whole, final


def evaluate(
    runs: Sequence[Scenario],
    params: dict[str, float],
    tol: float,
    steady_until: float | None = None,
    mapper: Callable = map,
) -> Trial:
    """Run every initial condition of ``runs`` with ``params`` in the reference twin.

    Counts are summed over agents, up to and including the settling tick (settling judged
    on each run's own horizon); medians over the runs. With ``steady_until`` the runs go on
    to that time: a run must stay within ``tol`` until then, and the events per second
    after settling enter the objective (``STEADY_WEIGHT_S``). A run that diverges (the z
    solver gives up, or values overflow) counts as not settled.
    """
    until = steady_until or 0.0
    if _PROBLEM is None or mapper is map:
        outs = [_reference_task(runs, (r, params, tol, until)) for r in range(len(runs))]
    else:  # a pool's workers find the runs in _PROBLEM, inherited at the fork
        which = next(k for k, v in _PROBLEM[0].items() if v is runs)
        tasks = [(which, r, params, tol, until) for r in range(len(runs))]
        outs = list(mapper(_reference_forked, tasks))
    return _collect(outs, params, tol, len(runs), steady_until)


def _reference_task(runs, task):
    r, params, tol, until = task
    try:
        return _reference_run(runs[r], params, tol, until)
    except (StepError, FloatingPointError, OverflowError):
        return None


def _collect(outs, params, tol, n_runs, steady_until) -> Trial:
    bcs: list[int] = []
    ctls: list[int] = []
    ts: list[float] = []
    steady: list[tuple[float, float]] = []
    whole: list[tuple[int, int]] = []
    worst = 0.0
    for out in outs:
        if out is None:
            worst = math.inf
            continue
        t, counts, st, w, final = out
        whole.append(w)
        worst = max(worst, final if math.isfinite(final) else math.inf)
        if t is None:
            continue
        bcs.append(counts[0])
        ctls.append(counts[1])
        ts.append(t)
        if st is not None:
            steady.append(st)
    score = _score(bcs, ctls, steady if steady_until else [], n_runs, worst, tol)
    return Trial(
        dict(params),
        _median(bcs) if bcs else None,
        _median(ctls) if ctls else None,
        _median(ts) if ts else None,
        len(bcs),
        n_runs,
        worst,
        score,
        _median([w[0] for w in whole]) if whole else None,
        _median([w[1] for w in whole]) if whole else None,
        _median([s[0] for s in steady]) if steady else None,
        _median([s[1] for s in steady]) if steady else None,
        steady_until,
    )


def _fast_trials(
    br: BatchResult, params: Sequence[dict[str, float]], k_ic: int, tol: float
) -> list[Trial]:
    """Trials of one fast batch: medians over each parameter set's lanes."""
    out = []
    for p, prm in enumerate(params):
        lanes = range(p * k_ic, (p + 1) * k_ic)
        ok = [q for q in lanes if br.settle_tick[q] >= 0]
        bcs = [float(br.broadcasts[q]) for q in ok]
        ctls = [float(br.control_updates[q]) for q in ok]
        steady = [s for s in (br.steady(q) for q in ok) if s is not None]
        worst = float(max(br.final_error[q] for q in lanes))
        score = _score(bcs, ctls, steady, k_ic, worst, tol)
        out.append(
            Trial(
                dict(prm),
                _median(bcs) if bcs else None,
                _median(ctls) if ctls else None,
                _median([br.settle_tick[q] * br.h for q in ok]) if ok else None,
                len(ok),
                k_ic,
                worst,
                score,
                _median([float(br.broadcasts_run[q]) for q in lanes]),
                _median([float(br.control_updates_run[q]) for q in lanes]),
                _median([s[0] for s in steady]) if steady else None,
                _median([s[1] for s in steady]) if steady else None,
                br.n_ticks * br.h,
                "fast",
            )
        )
    return out


@dataclass
class TuneResult:
    """The baseline, every fast trial in evaluation order, the reference checks, the best."""

    baseline: Trial
    trials: list[Trial] = field(default_factory=list)
    checked: list[Trial] = field(default_factory=list)  # reference re-evaluations, in order
    chosen: Trial | None = None  # the reference winner (what is written)
    reranked: bool = False  # the reference disagreed with the fast evaluator on the winner
    fast_rank_of_chosen: int = 1  # 0: none lasted, the scenario's own parameters kept
    stopped_by_time: bool = False
    search_seconds: float = 0.0
    control_cap: float | None = None
    unseen: Trial | None = None  # the chosen params on initial conditions never searched

    @property
    def best(self) -> Trial:
        """The reference winner (the fast best if none was checked)."""
        if self.chosen is not None:
            return self.chosen
        return min(self.trials, key=lambda t: t.score)

    @property
    def evaluations(self) -> int:
        """Number of parameter sets evaluated in the search (the baseline not counted)."""
        return len(self.trials)

    def pareto(self) -> list[Trial]:
        """Settled fast trials not dominated in (broadcasts, control updates), by broadcasts."""
        ok = sorted(
            (t for t in self.trials if t.feasible),
            key=lambda t: (t.broadcasts, t.control_updates),
        )
        front: list[Trial] = []
        for t in ok:
            if not front or t.control_updates < front[-1].control_updates:
                front.append(t)
        return front


# The pool's workers read the problem from here: set before the fork, so the scenarios
# (whose cost functions are generated code that does not pickle) are inherited.
_PROBLEM: tuple[dict[str, Sequence[Scenario]], float, int] | None = None


def _reference_forked(task) -> tuple | None:
    assert _PROBLEM is not None
    return _reference_task(_PROBLEM[0][task[0]], task[1:])


def _fast_forked(params: list[dict[str, float]]) -> BatchResult:
    assert _PROBLEM is not None
    sets, tol, n_ticks = _PROBLEM
    return run_batch(sets["runs"], params, tol, n_ticks)


def _fast_long_forked(task: tuple[list[dict[str, float]], int]) -> BatchResult:
    assert _PROBLEM is not None
    sets, tol, _ = _PROBLEM
    params, n_ticks = task
    return run_batch(sets["runs"], params, tol, n_ticks)


def _penalise(t: Trial, cap: float | None) -> Trial:
    """A settled trial over the control-update cap ranks after every one within it."""
    if cap is None or not t.feasible or t.control_updates <= cap:
        return t
    return dataclasses.replace(t, score=CONSTRAINT_PENALTY + t.control_updates / cap)


class _Search:
    """Batches of a local and a global part around one search distribution.

    Local: a separable evolution strategy (CMA-like, diagonal): samples in mirrored pairs
    ``mean +- sigma sqrt(c) N(0, I)``; the mean moves to the weighted recombination of the
    best half (the best point so far takes part, so a lucky draw pulls but noise does not
    drag the mean away), ``c`` follows the selected steps, and ``sigma`` grows after a batch
    that improved on the best so far and shrinks after one that did not. The first batch
    from a start that settles is a coordinate pattern of +-sigma along every parameter.
    Global: scrambled Halton points over the box; one that beats everything restarts the
    local part around it. From a start that does not settle, the first batch is global.
    """

    def __init__(self, space: SearchSpace, start: np.ndarray, seed: int, start_ok: bool):
        self.lo, self.hi = space.lower, space.upper
        self.mean = np.clip(start, self.lo, self.hi)
        self.best_x = self.mean.copy()
        self.best_f = math.inf
        self.sigma = SIGMA0
        self.c = np.ones(len(self.lo))
        self.rng = np.random.default_rng(seed)
        self.halton = qmc.Halton(d=len(self.lo), scramble=True, seed=seed)
        self.first = True
        self.start_ok = start_ok  # the start settles: search around it first

    def batch(self) -> tuple[np.ndarray, list[str]]:
        d = len(self.lo)
        pts: list[np.ndarray] = []
        kinds: list[str] = []
        n_global = GLOBAL_PER_BATCH
        if self.first:
            pts.append(self.mean.copy())
            kinds.append("start")
            if self.start_ok:
                for j in range(d):
                    for sign in (1.0, -1.0):
                        p = self.mean.copy()
                        p[j] += sign * self.sigma
                        pts.append(p)
                        kinds.append("local")
            else:
                n_global = BATCH - 1
        while len(pts) < BATCH - n_global:  # mirrored pairs around the mean
            step = self.sigma * np.sqrt(self.c) * self.rng.standard_normal(d)
            pts.extend([self.mean + step, self.mean - step])
            kinds.extend(["local", "local"])
        pts, kinds = pts[: BATCH - n_global], kinds[: BATCH - n_global]
        glob = qmc.scale(self.halton.random(BATCH - len(pts)), self.lo, self.hi)
        pts.extend(glob)
        kinds.extend(["global"] * len(glob))
        self.first = False
        return np.clip(np.array(pts), self.lo, self.hi), kinds

    def tell(self, xs: np.ndarray, kinds: list[str], scores: Sequence[float]) -> None:
        scores = np.asarray(scores, dtype=float)
        k = int(np.argmin(scores))
        improved = scores[k] < self.best_f
        if improved and (kinds[k] != "local" or not math.isfinite(self.best_f)):
            # a global (or the first feasible) point leads: restart the local part there
            self.mean = xs[k].copy()
            self.sigma = SIGMA0
            self.c = np.ones(len(self.lo))
            self.best_x, self.best_f = xs[k].copy(), float(scores[k])
            return
        local = [q for q, kind in enumerate(kinds) if kind == "local"]
        cand_x = np.array([self.best_x, *(xs[q] for q in local)])
        cand_f = np.array([self.best_f, *(scores[q] for q in local)])
        order = np.argsort(cand_f, kind="stable")
        mu = max(1, len(order) // 2)
        w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
        w /= w.sum()
        sel = cand_x[order[:mu]]
        steps = (sel - self.mean) / self.sigma
        self.mean = np.clip(w @ sel, self.lo, self.hi)
        self.c = np.clip(0.8 * self.c + 0.2 * (w @ steps**2), 0.05, 4.0)
        if improved:
            self.best_x, self.best_f = xs[k].copy(), float(scores[k])
            self.sigma = min(SIGMA_MAX, self.sigma * 1.1)
        else:
            self.sigma = max(SIGMA_MIN, self.sigma * 0.8)


def tune(
    runs: Sequence[Scenario],
    space: SearchSpace,
    tol: float,
    budget: int,
    seed: int = 0,
    workers: int = 2,
    progress: Callable[[int], None] | None = None,
    time_limit: float | None = None,
    max_control_ratio: float | None = None,
    unseen: Sequence[Scenario] = (),
) -> TuneResult:
    """Search ``space`` with at most ``budget`` fast trials; ``runs`` are the initial conditions.

    The search starts from the scenario's own parameters (clipped into the box), with
    ``c0 = c0_comm = max(own, C0_PER_TOL tol)`` (Corollary 1 b: a band of radius
    proportional to c0 instead of chatter). ``time_limit`` (s) stops starting batches
    early enough to leave ``REFERENCE_RESERVE`` x the baseline's wall time (at most 70 %
    of the limit) for the reference checks. ``max_control_ratio`` caps the
    control updates to settling at that multiple of the baseline's (its whole-run count
    if it does not settle). The winner is the reference twin's best of the checked
    finalists (its parameters rounded to ``SIGNIFICANT`` digits, as written); ``unseen``
    initial conditions, if given, report it on runs the search never saw. Raises
    ``TuneError`` if no trial settles in every run.
    """
    global _PROBLEM
    if budget < 1:
        raise TuneError(f"--budget: expected an integer >= 1, got {budget}")
    t_start = time.perf_counter()
    horizon = runs[0].params.duration
    h = runs[0].params.h
    n_ticks = round(horizon / h)
    runs, unseen = tuple(runs), tuple(unseen)
    _PROBLEM = ({"runs": runs, "unseen": unseen}, float(tol), n_ticks)
    fixed = dict(space.fixed)
    p0 = runs[0].params
    own = {n: float(getattr(p0, n)) for n in ("c0", "c0_comm")}
    floor = {n: max(own[n], C0_PER_TOL * tol) for n in own}
    pool = None
    try:
        if workers > 1:
            pool = multiprocessing.get_context("fork").Pool(workers)
            mapper = pool.map
        else:
            mapper = map
        t_base = time.perf_counter()
        baseline = evaluate(
            runs, {**{n: space.fixed[n] for n in TUNABLE}, **own}, tol, None, mapper
        )
        baseline_wall = time.perf_counter() - t_base
        result = TuneResult(baseline)
        cap = None
        if max_control_ratio is not None:
            base_ctl = baseline.control_updates
            if base_ctl is None:
                base_ctl = baseline.control_updates_run
            cap = max_control_ratio * float(base_ctl or 0.0)
            result.control_cap = cap
        start = np.array(
            [
                math.log10(fixed[n]) if fixed[n] > 0 else lo
                for n, lo in zip(space.free, space.lower, strict=True)
            ]
        )
        if space.gamma_cap is not None and "gamma" in space.free:
            j = space.free.index("gamma")
            start[j] = math.log10(fixed["gamma"] / min(space.gamma_cap, fixed["gamma_comm"]))
        search = _Search(space, start, seed, baseline.feasible)
        deadline = None
        if time_limit is not None:
            # keep room for the reference checks (the winner and the unseen runs, each run to
            # about 5 x t_settle): REFERENCE_RESERVE x what the baseline's runs took here
            reserve = min(0.7 * time_limit, REFERENCE_RESERVE * baseline_wall)
            deadline = t_start + time_limit - reserve
        while result.evaluations < budget:
            # One batch at least, however busy the machine: a limit still gets a search.
            if deadline is not None and result.evaluations and time.perf_counter() > deadline:
                result.stopped_by_time = True
                break
            xs, kinds = search.batch()
            room = budget - result.evaluations
            xs, kinds = xs[:room], kinds[:room]
            params = [{**space.params(x), **floor} for x in xs]
            chunks = [params[i : i + CHUNK] for i in range(0, len(params), CHUNK)]
            trials: list[Trial] = []
            for chunk, br in zip(chunks, mapper(_fast_forked, chunks), strict=True):
                trials.extend(_fast_trials(br, chunk, len(runs), tol))
            trials = [_penalise(t, cap) for t in trials]
            result.trials.extend(trials)
            if progress is not None:
                progress(len(trials))
            search.tell(xs, kinds, [t.score for t in trials])
        result.search_seconds = time.perf_counter() - t_start
        _check_finalists(result, runs, tol, mapper, cap)
        if unseen and result.chosen is not None:
            chosen = result.chosen
            result.unseen = evaluate(
                unseen, chosen.params, tol, steady_until(chosen.t_settle, horizon), mapper
            )
    finally:
        if pool is not None:
            pool.close()
            pool.join()
        _PROBLEM = None
    if result.chosen is None or not result.chosen.feasible:
        raise TuneError(
            f"no trial settled within tol = {tol:g} by the horizon in every initial condition "
            f"({result.evaluations} trials); try a longer --horizon or a larger --tol"
        )
    return result


def rounded(params: dict[str, float]) -> dict[str, float]:
    """``params`` to ``SIGNIFICANT`` digits: what the tuned file holds."""
    return {n: float(f"{v:.{SIGNIFICANT}g}") for n, v in params.items()}


def steady_until(t_settle: float | None, horizon: float) -> float:
    """How long the reference runs: at least ``STEADY_FACTOR`` x the settling time."""
    return max(horizon, STEADY_FACTOR * (t_settle or 0.0))


def _lasting(result: TuneResult, runs, tol, mapper, cap) -> list[Trial]:
    """The best distinct fast trials that also stay in the band to ``5 x t_settle``.

    The search sees only [0, T], so it can favour runs that settle just in time and drift
    out again later. Groups of ``LASTING_GROUP`` of the best are rerun by the fast
    evaluator to ``max(T, 5 x their latest t_settle)``; those that settle by T and stay,
    re-scored over the longer run (the steady state included), in order of that score.
    """
    horizon = runs[0].params.duration
    h = runs[0].params.h
    n_t = round(horizon / h)
    ranked = sorted(range(len(result.trials)), key=lambda i: result.trials[i].score)
    seen: set[tuple] = set()
    distinct: list[Trial] = []
    for i in ranked:
        t = result.trials[i]
        key = tuple(sorted(rounded(t.params).items()))
        if key not in seen and t.feasible and t.score < CONSTRAINT_PENALTY:
            seen.add(key)
            distinct.append(t)
    for start in range(0, min(len(distinct), LASTING_ROUNDS * LASTING_GROUP), LASTING_GROUP):
        group = distinct[start : start + LASTING_GROUP]
        until = steady_until(max(t.t_settle for t in group), horizon)
        n_long = round(until / h)
        params = [t.params for t in group]
        half = CHUNK // 2  # two tasks per group: both workers busy
        chunks = [(params[i : i + half], n_long) for i in range(0, len(params), half)]
        long: list[Trial] = []
        for (chunk, _), br in zip(chunks, mapper(_fast_long_forked, chunks), strict=True):
            long.extend(_fast_trials(br, chunk, len(runs), tol))
        ok = [_penalise(t, cap) for t in long if t.feasible and round(t.t_settle / h) <= n_t]
        ok = [t for t in ok if t.score < CONSTRAINT_PENALTY]
        if ok:
            return sorted(ok, key=lambda t: t.score)[:MAX_CHECKS]
    return []


def _check_finalists(result: TuneResult, runs, tol, mapper, cap) -> None:
    """The reference twin on the fast winner; on disagreement, on the best few, re-ranked.

    If none of the best ``MAX_CHECKS`` lasts in the reference (settled by T, left the band
    before 5 x t_settle), the fast evaluator looks for lasting ones (:func:`_lasting`) and
    those are checked instead.
    """
    horizon = runs[0].params.duration
    ranked = sorted(range(len(result.trials)), key=lambda i: result.trials[i].score)
    seen: set[tuple] = set()
    finalists: list[Trial] = []
    for i in ranked:
        key = tuple(sorted(rounded(result.trials[i].params).items()))
        if key not in seen and result.trials[i].feasible:
            seen.add(key)
            finalists.append(result.trials[i])
        if len(finalists) == MAX_CHECKS:
            break
    checked = _check(result, runs, tol, mapper, cap, finalists, horizon)
    if not any(t.feasible for _, t in checked):
        checked += _check(
            result, runs, tol, mapper, cap, _lasting(result, runs, tol, mapper, cap), horizon
        )
    lasting = [rt for rt in checked if rt[1].feasible]
    if not lasting:
        # No candidate lasts in the reference (a short --time-limit can leave only
        # candidates the fast evaluator misjudges): keep the scenario's own parameters,
        # so the result is never worse than the start.
        if result.baseline.feasible:
            result.chosen, result.fast_rank_of_chosen = result.baseline, 0
        return
    rank, best = min(lasting, key=lambda rt: rt[1].score)
    result.chosen = best
    result.fast_rank_of_chosen = rank
    result.reranked = len(checked) > 1


def _check(result, runs, tol, mapper, cap, finalists, horizon) -> list[tuple[int, Trial]]:
    checked: list[tuple[int, Trial]] = []
    for rank, fast in enumerate(finalists, start=1):
        until = steady_until(fast.t_settle, horizon)
        ref = _penalise(evaluate(runs, rounded(fast.params), tol, until, mapper), cap)
        result.checked.append(ref)
        checked.append((rank, ref))
        agree = (
            ref.feasible
            and ref.score < CONSTRAINT_PENALTY
            and abs(ref.objective_to_settle - fast.objective_to_settle)
            <= AGREE * max(fast.objective_to_settle, 1.0)
        )
        if rank == 1 and agree:
            break
        if rank >= FINALISTS and any(t.feasible for _, t in checked):
            break  # else go on down the ranking: none of the best few lasted to `until`
    return checked
