"""``etoc tune``: the search of :mod:`etoc_plant_sim.tune`, and what it writes.

Everything is checked before anything runs, and the outputs (the tuned scenario, the
figure) appear whole or not at all: written to a temp file beside the target, then renamed.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from etoc_agent.atomic import atomic_file
from etoc_agent.cli.progress import progress
from etoc_plant_sim.audit import audit
from etoc_plant_sim.kernels import describe as describe_kernels
from etoc_plant_sim.scenario import (
    Scenario,
    read_scenario_data,
    scenario_from_dict,
    with_initial_draw,
)
from etoc_plant_sim.tune import (
    C0_PER_TOL,
    CONTROL_WEIGHT,
    DRAW_SEED_BASE,
    FINALISTS,
    STEADY_FACTOR,
    STEADY_WEIGHT_S,
    TUNABLE,
    UNSEEN_RUNS,
    UNSEEN_SEED_BASE,
    Trial,
    TuneError,
    TuneResult,
    search_space,
    tune,
)

__all__ = ["run"]


def _number(text: str, option: str, integer: bool = False) -> float:
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise TuneError(f"{option}: expected {kind}, got {text!r}") from None
    return value


def _options(args: argparse.Namespace) -> dict[str, Any]:
    """The checked numbers; every failure is one ``TuneError`` line."""
    opts = {
        "tol": _number(args.tol, "--tol"),
        "horizon": _number(args.horizon, "--horizon"),
        "seeds": _number(args.seeds, "--seeds", integer=True),
        "budget": _number(args.budget, "--budget", integer=True),
        "seed": _number(args.seed, "--seed", integer=True),
        "workers": _number(args.workers, "--workers", integer=True),
    }
    for name in ("tol", "horizon"):
        if not (math.isfinite(opts[name]) and opts[name] > 0):
            raise TuneError(f"--{name}: expected a number > 0, got {getattr(args, name)!r}")
    for name in ("seeds", "budget", "workers"):
        if opts[name] < 1:
            raise TuneError(f"--{name}: expected an integer >= 1, got {opts[name]}")
    if opts["seed"] < 0:
        raise TuneError(f"--seed: expected an integer >= 0, got {opts['seed']}")
    opts["free"] = tuple(n.strip() for n in args.free.split(",") if n.strip())
    for name in ("time_limit", "max_control_ratio"):
        text = getattr(args, name)
        opts[name] = None
        if text is not None:
            flag = "--" + name.replace("_", "-")
            value = _number(text, flag)
            if not (math.isfinite(value) and value > 0):
                raise TuneError(f"{flag}: expected a number > 0, got {text!r}")
            opts[name] = value
    return opts


def initial_conditions(data: dict, source: str, k: int, horizon: float) -> list[Scenario]:
    """The scenario's own initial values, then ``k - 1`` seeded draws from its range."""
    own = scenario_from_dict(data, source)
    runs = [own]
    for j in range(1, k):
        runs.append(scenario_from_dict(with_initial_draw(data, DRAW_SEED_BASE + j), source))
    return [sc.with_params(duration=horizon) for sc in runs]


def _progress_bar(total: int) -> tuple[Callable[[int], None] | None, Callable[[], None]]:
    """The commands' progress line (:mod:`etoc_agent.cli.progress`): on a terminal only."""
    bar = progress("etoc tune", "trial", total)
    return (bar.advance, bar.close) if bar else (None, lambda: None)


def _fmt(x: float | None, spec: str = ".4g") -> str:
    return "never" if x is None else format(x, spec)


def _describe(t: Trial) -> str:
    if not t.feasible:
        return (
            f"does not settle in {t.runs - t.settled_runs} of {t.runs} initial conditions "
            f"(worst final error {t.final_error:.3g})"
        )
    return (
        f"{t.broadcasts:g} broadcasts, {t.control_updates:g} control updates, "
        f"settled at {_fmt(t.t_settle)} s"
    )


def _describe_unseen(t: Trial | None) -> str:
    if t is None:
        return "not run"
    if not t.feasible:
        return _describe(t)
    return _describe(t) + f", within tol until {t.steady_horizon:g} s"


def _steady(t: Trial) -> str:
    if t.steady_broadcasts_per_s is None:
        return "no steady-state figure"
    return (
        f"steady state {t.steady_broadcasts_per_s:.3g} broadcasts and "
        f"{t.steady_control_updates_per_s:.3g} control updates per s up to {t.steady_horizon:g} s"
    )


def _header(
    cmd: str, source: str, opts: dict, res: TuneResult, best: Trial, broken: list[str]
) -> str:
    k = opts["seeds"]
    draws = f", then seeds {DRAW_SEED_BASE + 1}..{DRAW_SEED_BASE + k - 1}" if k > 1 else ""
    how = "stopped by --time-limit, " if res.stopped_by_time else ""
    rerank = (
        f"re-ranked by the reference twin (its winner was the fast evaluator's number "
        f"{res.fast_rank_of_chosen} of {len(res.checked)} checked)"
        if res.reranked
        else "the reference twin agreed with the fast evaluator on the winner"
    )
    lines = [
        "Tuned by etoc tune (etoc_plant_sim/tune.py):",
        f"  {cmd}",
        f"Agents, costs, graph and initial values: those of {source} (its comments say why).",
        f"Objective: the median over {k} initial conditions (the scenario's own{draws} drawn",
        "  from initial.range) of the broadcasts, summed over agents, up to the tick from",
        f"  which max_i |y_i - y*| <= {opts['tol']:g} holds until t = {opts['horizon']:g} s;",
        f"  plus {CONTROL_WEIGHT:g} x the control updates counted the same way; plus "
        f"{STEADY_WEIGHT_S:g} s x the same",
        f"  sum per second after settling, run to max(T, {STEADY_FACTOR:g} x t_settle), which",
        "  must stay within the tolerance. A parameter set with a run that has not settled",
        "  is infeasible.",
        f"  c0 = c0_comm = max(own, {C0_PER_TOL:g} x tol): Corollary 1 b, an error band.",
    ]
    if opts.get("max_control_ratio") is not None:
        lines.append(
            f"Constraint: control updates to settling <= {opts['max_control_ratio']:g} x the "
            f"baseline's = {res.control_cap:g}; these params are the lowest-objective point "
            "meeting it."
        )
    lines += [
        f"Search: local from the source's params + global Halton, seed {opts['seed']}, {how}"
        f"{res.evaluations} fast evaluations, free {','.join(opts['free'])};",
        f"  {rerank}. Figures below are the reference twin's.",
        f"Before (the source's params): {_describe(res.baseline)}",
        f"After (these params, as written): {_describe(best)}; {_steady(best)}",
        f"On {UNSEEN_RUNS} initial conditions the tuning never saw (seeds "
        f"{UNSEEN_SEED_BASE + 1}..{UNSEEN_SEED_BASE + UNSEEN_RUNS}): "
        f"{_describe_unseen(res.unseen)}",
    ]
    if broken:
        lines.append("Theorem 1 conditions hold; Lemma 1 bounds still broken: " + "; ".join(broken))
    return "".join(f"# {line}\n" for line in lines)


def _plot(res: TuneResult, best: Trial, horizon: float, directory: Path) -> Path:
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 4.0), dpi=120)
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(1, 2)
    ok = [t for t in res.trials if t.feasible]
    bad = [t for t in res.trials if not t.feasible]
    ax.scatter(
        [t.t_settle for t in ok],
        [t.broadcasts for t in ok],
        s=10,
        alpha=0.6,
        color=matplotlib.colormaps["tab10"](0),
        label=f"trials ({len(ok)} feasible, fast evaluator)",
    )
    if bad:  # at T, by the median of the runs that did settle (those with none: not drawn)
        shown = [t for t in bad if t.broadcasts is not None]
        ax.scatter(
            [horizon] * len(shown),
            [t.broadcasts for t in shown],
            s=10,
            marker="x",
            color="0.6",
            label=f"{len(bad)} infeasible (some run not settled by T)",
        )
    ax.scatter(
        [best.t_settle], [best.broadcasts], s=120, marker="*", color="C3", zorder=3, label="chosen"
    )
    b = res.baseline
    if b.feasible:
        ax.scatter([b.t_settle], [b.broadcasts], s=70, marker="D", color="k", label="baseline")
    else:
        ax.axvline(horizon, color="k", ls=":", label="baseline: not settled by T")
    ax.set_yscale("log")
    ax.set_xlabel("time to tolerance, median (s)")
    ax.set_ylabel("broadcasts to tolerance, median")
    ax.legend(fontsize=8)
    front = res.pareto()
    ax2.scatter(
        [t.control_updates for t in ok], [t.broadcasts for t in ok], s=10, alpha=0.5, color="C0"
    )
    ax2.plot(
        [t.control_updates for t in front],
        [t.broadcasts for t in front],
        "o-",
        color="C1",
        ms=4,
        label=f"front ({len(front)} points)",
    )
    ax2.scatter(
        [best.control_updates],
        [best.broadcasts],
        s=120,
        marker="*",
        color="C3",
        zorder=3,
        label="chosen (reference twin)",
    )
    if res.control_cap is not None:
        ax2.axvline(res.control_cap, color="k", ls="--", label="--max-control-ratio cap")
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    ax2.set_xlabel("control updates to tolerance, median")
    ax2.set_ylabel("broadcasts to tolerance, median")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    directory.mkdir(parents=True, exist_ok=True)
    out = directory / "trials.png"
    with atomic_file(out) as tmp:
        fig.savefig(tmp, format="png")
    return out


def run(args: argparse.Namespace, argv: list[str] | None = None, pinned: str = "") -> int:
    """``etoc tune``: check, search, check the best by the reference twin, then write.
    ``pinned``: what ``kernels.pin_for_search`` did, recorded with the kernels in use."""
    opts = _options(args)
    data = read_scenario_data(args.scenario)
    runs = initial_conditions(data, args.scenario, opts["seeds"], opts["horizon"])
    unseen = [
        scenario_from_dict(
            with_initial_draw(data, UNSEEN_SEED_BASE + j), args.scenario
        ).with_params(duration=opts["horizon"])
        for j in range(1, UNSEEN_RUNS + 1)
    ]
    space = search_space(runs[0], opts["free"], theorem=args.theorem)
    update, close = _progress_bar(opts["budget"])
    try:
        res = tune(
            runs,
            space,
            opts["tol"],
            opts["budget"],
            opts["seed"],
            opts["workers"],
            update,
            time_limit=opts["time_limit"],
            max_control_ratio=opts["max_control_ratio"],
            unseen=unseen,
        )
    finally:
        close()
    best = res.best
    tuned = runs[0].with_params(**best.params)
    broken = []
    if args.theorem:
        broken = [
            f"{c.name} ({c.detail})"
            for c in audit(tuned).conditions
            if not c.holds and c.name.startswith("Lemma 1")
        ]
    cmd = "etoc tune " + " ".join(shlex.quote(a) for a in (argv or sys.argv[2:]))
    front = res.pareto()
    doc = {
        "scenario": args.scenario,
        "tol": opts["tol"],
        "horizon": opts["horizon"],
        "evaluations": res.evaluations,
        "baseline": res.baseline.to_dict(),
        "best": best.to_dict(),
        "seeds": opts["seeds"],
        "free": list(space.free),
        "theorem": args.theorem,
        "lemma1_broken": broken,
        "objective": (
            f"median broadcasts + {CONTROL_WEIGHT:g} x median control updates to settling, "
            f"+ {STEADY_WEIGHT_S:g} s x the same per second after settling"
        ),
        "search_seconds": res.search_seconds,
        "stopped_by_time": res.stopped_by_time,
        "reranked": res.reranked,
        "fast_rank_of_chosen": res.fast_rank_of_chosen,
        "reference_checks": len(res.checked),
        "finalists": FINALISTS,
        "checked": [t.to_dict() for t in res.checked],
        "unseen": None if res.unseen is None else res.unseen.to_dict(),
        "control_cap": res.control_cap,
        "trials": [t.to_dict() for t in res.trials],
        "kernels": {**describe_kernels(), "pin": pinned},
    }
    if args.pareto:
        doc["pareto"] = [t.to_dict() for t in front]
    if args.plot is not None:
        doc["plot"] = str(_plot(res, best, opts["horizon"], args.plot))
    if args.out is not None:
        out_data = dict(data)
        out_data["params"] = {**data["params"], **best.params}
        out_data["name"] = f"{data.get('name', Path(args.scenario).stem)}_tuned"
        text = _header(cmd, args.scenario, opts, res, best, broken) + yaml.safe_dump(
            out_data, sort_keys=False, default_flow_style=None, width=100
        )
        scenario_from_dict(yaml.safe_load(text), str(args.out))  # what is written loads
        with atomic_file(args.out) as tmp:
            tmp.write_text(text, encoding="utf-8")
        doc["out"] = str(args.out)
    if args.json:
        print(json.dumps(doc))
        return 0
    print(
        f"tune {args.scenario}: tol {opts['tol']:g}, horizon {opts['horizon']:g} s, "
        f"{opts['seeds']} initial conditions, {res.evaluations} evaluations"
        + (" (stopped by --time-limit)" if res.stopped_by_time else "")
    )
    print(f"  before: {_describe(res.baseline)}")
    print(f"  after:  {_describe(best)}; {_steady(best)}")
    print(f"  unseen: {_describe_unseen(res.unseen)}")
    print(
        "  reference check: "
        + (
            f"re-ranked, winner was fast number {res.fast_rank_of_chosen}"
            if res.reranked
            else "agreed with the fast evaluator"
        )
    )
    print("  params: " + ", ".join(f"{n} {best.params[n]:g}" for n in (*TUNABLE, "c0", "c0_comm")))
    if args.pareto:
        print("  front (fast evaluator; broadcasts, control updates, t_settle, params):")
        for t in front:
            mark = " <- meets the constraints, lowest objective" if t.params == best.params else ""
            ps = ", ".join(f"{n} {t.params[n]:.3g}" for n in TUNABLE)
            print(f"    {t.broadcasts:8g} {t.control_updates:8g} {t.t_settle:7.3g}  {ps}{mark}")
        print("  --out writes the lowest-objective point that meets the constraints, checked by")
        print("  the reference twin (not necessarily on this fast front).")
    for line in broken:
        print(f"  still broken: {line}")
    for key in ("out", "plot"):
        if key in doc:
            print(f"wrote {doc[key]}")
    return 0
