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
from etoc_plant_sim.scenario import (
    Scenario,
    read_scenario_data,
    scenario_from_dict,
    with_initial_draw,
)
from etoc_plant_sim.tune import (
    CONTROL_WEIGHT,
    DEFAULT_BOUNDS,
    DRAW_SEED_BASE,
    TUNABLE,
    Trial,
    TuneError,
    TuneResult,
    evaluate,
    search_space,
    tune,
)

__all__ = ["add_parser", "run"]

SIGNIFICANT = 3  # digits of the tuned parameters written to the scenario


def add_parser(sub: Any) -> None:
    """The ``tune`` subcommand's arguments (numbers checked in :func:`run`, one line each)."""
    bounds = ", ".join(f"{n} [{lo:g}, {hi:g}]" for n, (lo, hi) in DEFAULT_BOUNDS.items())
    tun = sub.add_parser(
        "tune",
        help="search trigger parameters for the fewest broadcasts to a tolerance",
        description=f"Differential evolution over log-uniform bounds: {bounds}.",
    )
    tun.add_argument("scenario", help="scenario YAML file")
    tun.add_argument("--tol", required=True, help="tolerance on max_i |y_i - y*|")
    tun.add_argument("--horizon", required=True, help="time T (s) by which a run must settle")
    tun.add_argument("--seeds", default="1", help="initial conditions K (default 1)")
    tun.add_argument("--budget", default="200", help="at most N evaluations (default 200)")
    tun.add_argument("--theorem", action="store_true", help="meet Theorem 1's conditions")
    tun.add_argument("--free", default=",".join(TUNABLE), help="parameters to vary")
    tun.add_argument("--seed", default="0", help="optimiser seed (default 0)")
    tun.add_argument("--workers", default="2", help="processes (default 2)")
    tun.add_argument("--out", type=Path, help="write the tuned scenario YAML here")
    tun.add_argument("--plot", type=Path, metavar="DIR", help="write trials.png into DIR")
    tun.add_argument("--json", action="store_true", help="print one JSON object on stdout")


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
    return opts


def initial_conditions(data: dict, source: str, k: int, horizon: float) -> list[Scenario]:
    """The scenario's own initial values, then ``k - 1`` seeded draws from its range."""
    own = scenario_from_dict(data, source)
    runs = [own]
    for j in range(1, k):
        runs.append(scenario_from_dict(with_initial_draw(data, DRAW_SEED_BASE + j), source))
    return [sc.with_params(duration=horizon) for sc in runs]


def _rounded(params: dict[str, float]) -> dict[str, float]:
    return {n: float(f"{v:.{SIGNIFICANT}g}") for n, v in params.items()}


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


def _header(
    cmd: str, source: str, opts: dict, res: TuneResult, best: Trial, broken: list[str]
) -> str:
    k = opts["seeds"]
    draws = f", then seeds {DRAW_SEED_BASE + 1}..{DRAW_SEED_BASE + k - 1}" if k > 1 else ""
    lines = [
        "Tuned by etoc tune (etoc_plant_sim/tune.py):",
        f"  {cmd}",
        f"Agents, costs, graph and initial values: those of {source} (its comments say why).",
        f"Objective: the median over {k} initial conditions (the scenario's own{draws} drawn",
        "  from initial.range) of the broadcasts, summed over agents, up to the tick from",
        f"  which max_i |y_i - y*| <= {opts['tol']:g} holds until t = {opts['horizon']:g} s;",
        f"  plus {CONTROL_WEIGHT:g} x the control updates counted the same way. A parameter set",
        "  with a run that has not settled by then is infeasible.",
        f"Search: scipy differential_evolution, seed {opts['seed']}, {res.evaluations} "
        f"evaluations, free {','.join(opts['free'])}",
        f"Before (the source's params): {_describe(res.baseline)}",
        f"After (these params, as written): {_describe(best)}",
    ]
    if broken:
        lines.append("Theorem 1 conditions hold; Lemma 1 bounds still broken: " + "; ".join(broken))
    return "".join(f"# {line}\n" for line in lines)


def _plot(res: TuneResult, best: Trial, horizon: float, directory: Path) -> Path:
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ok = [t for t in res.trials if t.feasible]
    bad = [t for t in res.trials if not t.feasible]
    ax.scatter(
        [t.t_settle for t in ok],
        [t.broadcasts for t in ok],
        s=10,
        alpha=0.6,
        color=matplotlib.colormaps["tab10"](0),
        label=f"trials ({len(ok)} feasible)",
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
    fig.tight_layout()
    directory.mkdir(parents=True, exist_ok=True)
    out = directory / "trials.png"
    with atomic_file(out) as tmp:
        fig.savefig(tmp, format="png")
    return out


def run(args: argparse.Namespace, argv: list[str] | None = None) -> int:
    """``etoc tune``: check, search, re-evaluate the rounded best, then write."""
    opts = _options(args)
    data = read_scenario_data(args.scenario)
    runs = initial_conditions(data, args.scenario, opts["seeds"], opts["horizon"])
    space = search_space(runs[0], opts["free"], theorem=args.theorem)
    update, close = _progress_bar(opts["budget"])
    try:
        res = tune(runs, space, opts["tol"], opts["budget"], opts["seed"], opts["workers"], update)
    finally:
        close()
    best = evaluate(runs, _rounded(res.best.params), opts["tol"])
    if not best.feasible or best.score > res.best.score:
        best = res.best  # rounding cost something: write the full-precision values
    tuned = runs[0].with_params(**best.params)
    broken = []
    if args.theorem:
        broken = [
            f"{c.name} ({c.detail})"
            for c in audit(tuned).conditions
            if not c.holds and c.name.startswith("Lemma 1")
        ]
    cmd = "etoc tune " + " ".join(shlex.quote(a) for a in (argv or sys.argv[2:]))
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
        "objective": f"median broadcasts + {CONTROL_WEIGHT:g} x median control updates",
        "trials": [t.to_dict() for t in res.trials],
    }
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
    )
    print(f"  before: {_describe(res.baseline)}")
    print(f"  after:  {_describe(best)}")
    print("  params: " + ", ".join(f"{n} {best.params[n]:g}" for n in TUNABLE))
    for line in broken:
        print(f"  still broken: {line}")
    for key in ("out", "plot"):
        if key in doc:
            print(f"wrote {doc[key]}")
    return 0
