"""Figures and a Markdown report of one run (a bag or an ``etoc simulate --out`` folder).

Plots use matplotlib's Agg canvas directly (no pyplot, no display) and are sized for a
paper column. Every output directory is built in a temp directory and renamed into place,
so a failure leaves nothing half-written. The numbers come from ``etoc_plant_sim.metrics``,
the same functions ``etoc compare`` uses.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from etoc_agent.atomic import atomic_dir
from etoc_agent.records.frames import RunData, read, write_csv_files
from etoc_agent.records.inspect import restart_lines
from etoc_agent.records.model import link_totals
from etoc_plant_sim.audit import audit
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.metrics import TOLERANCES, baseline_count, interval_stats, time_to_tolerance
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.summary import event_rate

__all__ = [
    "DPI",
    "FIGSIZE",
    "FIGURES",
    "plot",
    "report",
    "report_markdown",
    "report_numbers",
    "write_plots",
]

FIGSIZE = (3.5, 2.6)  # inches: one paper column
DPI = 200
FIGURES = ("z.png", "y.png", "u.png", "events.png", "intervals.png")
COMM_COLOUR = "red"
CONTROL_COLOUR = "black"
_STYLE = {
    "font.size": 7,
    "axes.labelsize": 7,
    "legend.fontsize": 6,
    "xtick.labelsize": 6,
    "ytick.labelsize": 6,
    "lines.linewidth": 0.9,
}


def _figure() -> tuple[Figure, Any]:
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _colour(k: int) -> tuple:
    return matplotlib.colormaps["tab10"](k % 10)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _series(run: RunData, column: str, tmp: Path, name: str, ylabel: str) -> Path:
    fig, ax = _figure()
    traj = run.trajectory
    for k, i in enumerate(run.agent_ids):
        rows = traj[traj["agent"] == i]
        ax.plot(rows["t"], rows[column], color=_colour(k), label=f"agent {i}")
    if column == "y":
        ax.axhline(run.y_star, color="black", linestyle="--", linewidth=0.8, label="y*")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.legend(ncols=2 if len(run.agent_ids) > 3 else 1, frameon=False)
    ax.grid(alpha=0.3, linewidth=0.4)
    return _save(fig, tmp / name)


def _staircase(run: RunData, tmp: Path) -> Path:
    fig, ax = _figure()
    t_end = run.last_tick * run.h
    for k, i in enumerate(run.agent_ids):
        rows = run.controls[run.controls["agent"] == i].sort_values("tick")
        if not len(rows):
            continue
        t = np.append(rows["t"].to_numpy(), t_end)  # u is held to the end of the run
        u = np.append(rows["u"].to_numpy(), rows["u"].iloc[-1])
        ax.plot(t, u, drawstyle="steps-post", color=_colour(k), label=f"agent {i}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$u_i$ (held between control events)")
    ax.legend(ncols=2 if len(run.agent_ids) > 3 else 1, frameon=False)
    ax.grid(alpha=0.3, linewidth=0.4)
    return _save(fig, tmp / "u.png")


def _raster(run: RunData, tmp: Path) -> Path:
    fig, ax = _figure()
    for r, i in enumerate(run.agent_ids):
        for kind, colour, offset in (
            ("comm", COMM_COLOUR, r + 0.2),
            ("control", CONTROL_COLOUR, r - 0.2),
        ):
            t = run.events.loc[(run.events["agent"] == i) & (run.events["kind"] == kind), "t"]
            if len(t):
                ax.eventplot(
                    t.to_numpy(),
                    lineoffsets=offset,
                    linelengths=0.35,
                    linewidths=0.5,
                    colors=colour,
                )
    ax.set_yticks(range(len(run.agent_ids)), [f"agent {i}" for i in run.agent_ids])
    ax.set_xlim(0, max(run.last_tick * run.h, run.h))
    ax.set_xlabel("t (s)")
    ax.legend(
        handles=[
            Line2D([], [], color=COMM_COLOUR, label="communication"),
            Line2D([], [], color=CONTROL_COLOUR, label="control"),
        ],
        loc="upper center",
        bbox_to_anchor=(0.5, 1.0),
        ncols=2,
        frameon=False,
        fontsize=6,
    )
    ax.set_ylim(-0.6, len(run.agent_ids) + 0.1)
    return _save(fig, tmp / "events.png")


def _intervals(run: RunData, tmp: Path) -> Path:
    fig, ax = _figure()
    plotted = False
    for k, i in enumerate(run.agent_ids):
        for kind, style in (("comm", "-"), ("control", ":")):
            ticks = run.events.loc[
                (run.events["agent"] == i) & (run.events["kind"] == kind), "tick"
            ].to_numpy()
            gaps = np.sort(np.diff(np.sort(ticks)) * run.h)
            if gaps.size == 0:
                continue
            frac = np.arange(1, gaps.size + 1) / gaps.size
            ax.plot(gaps, frac, drawstyle="steps-post", linestyle=style, color=_colour(k))
            plotted = True
    if plotted:
        ax.set_xscale("log")
    ax.set_xlabel("inter-event time (s)")
    ax.set_ylabel("fraction of intervals <= value")
    handles = [
        Line2D([], [], color=_colour(k), label=f"agent {i}") for k, i in enumerate(run.agent_ids)
    ]
    handles += [
        Line2D([], [], color="grey", linestyle="-", label="communication"),
        Line2D([], [], color="grey", linestyle=":", label="control"),
    ]
    ax.legend(handles=handles, frameon=False, ncols=2)
    ax.grid(alpha=0.3, linewidth=0.4, which="both")
    return _save(fig, tmp / "intervals.png")


def _plant(run: RunData, agent_id: int, tmp: Path) -> Path:
    """An external plant: the commanded input (held) against the measured output."""
    s = run.plants[agent_id]
    fig, ax = _figure()
    t_end = run.last_tick * run.h
    if len(s["u"]):
        t_u = np.append(s["t_u"], t_end)
        ax.plot(t_u, np.append(s["u"], s["u"][-1]), drawstyle="steps-post", color="black")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(rf"commanded $u_{{{agent_id}}}$")
    right = ax.twinx()
    right.plot(s["t"], s["y"], color=COMM_COLOUR, linewidth=0.7)
    right.axhline(run.y_star, color=COMM_COLOUR, linestyle="--", linewidth=0.6)
    right.set_ylabel(rf"measured $y_{{{agent_id}}} = C x$ (dashed: y*)", color=COMM_COLOUR)
    ax.grid(alpha=0.3, linewidth=0.4)
    return _save(fig, tmp / f"plant_{agent_id}.png")


def write_plots(run: RunData, directory: Path) -> list[Path]:
    """Write ``FIGURES`` (and one ``plant_<i>.png`` per external plant) into an existing
    directory (not atomic: see ``plot``)."""
    with matplotlib.rc_context(_STYLE):
        return [
            _series(run, "z", directory, "z.png", r"$z_i$"),
            _series(run, "y", directory, "y.png", r"$y_i$"),
            _staircase(run, directory),
            _raster(run, directory),
            _intervals(run, directory),
            *(_plant(run, i, directory) for i in sorted(run.plants)),
        ]


def plot(source: str | Path | RunData, out: str | Path) -> list[Path]:
    """Read ``source`` (bag or twin folder) and write the figures into ``out``, atomically."""
    run = source if isinstance(source, RunData) else read(source)
    out = Path(out)
    with atomic_dir(out) as tmp:
        names = [p.name for p in write_plots(run, tmp)]
    return [out / n for n in names]


# -- numbers --------------------------------------------------------------------------------


def _audit(run: RunData) -> dict[str, Any]:
    if not run.scenario_file:
        return {"available": False, "detail": "the run does not name its scenario file"}
    try:
        sc = load_scenario(run.scenario_file).with_params(h=run.h, duration=run.duration)
        rep = audit(sc)
    except (EtocError, OSError) as exc:
        return {"available": False, "detail": " ".join(str(exc).split())}
    return {
        "available": True,
        "all_hold": rep.all_hold,
        "conditions": [
            {"name": c.name, "holds": c.holds, "detail": c.detail} for c in rep.conditions
        ],
    }


def _tol_key(tol: float) -> str:
    return f"time_to_{tol:g}"


def report_numbers(run: RunData) -> dict[str, Any]:
    """Everything ``report.md`` states, as one JSON-ready dict (also written as report.json)."""
    base = baseline_count(run.last_tick)
    agents = []
    traj = run.trajectory
    for i in run.agent_ids:
        rows = traj[traj["agent"] == i].sort_values("tick")
        comm = run.events.loc[(run.events["agent"] == i) & (run.events["kind"] == "comm"), "tick"]
        ctrl = run.events.loc[
            (run.events["agent"] == i) & (run.events["kind"] == "control"), "tick"
        ]
        cs, us = interval_stats(comm.to_numpy(), run.h), interval_stats(ctrl.to_numpy(), run.h)
        y = float(rows["y"].iloc[-1]) if len(rows) else None
        agents.append(
            {
                "id": i,
                "broadcasts": len(comm),
                "control_updates": len(ctrl),
                "y": y,
                "final_error": None if y is None else abs(y - run.y_star),
                **{
                    _tol_key(tol): time_to_tolerance(rows["t"], rows["y"], run.y_star, tol)
                    for tol in TOLERANCES
                },
                "min_comm_interval": cs["min"],
                "median_comm_interval": cs["median"],
                "min_control_interval": us["min"],
                "median_control_interval": us["median"],
                "baseline": base,
                "broadcasts_saved": base - len(comm),
                "broadcasts_pct_of_baseline": 100.0 * len(comm) / base,
                "control_updates_saved": base - len(ctrl),
                "control_updates_pct_of_baseline": 100.0 * len(ctrl) / base,
            }
        )
    errors = [a["final_error"] for a in agents if a["final_error"] is not None]
    return {
        "faults": fault_numbers(run),
        "scenario": run.scenario,
        "source": run.source,
        "path": str(Path(run.path).resolve()),
        "scenario_file": run.scenario_file,
        "y_star": run.y_star,
        "h": run.h,
        "duration": run.duration,
        "n_ticks": run.n_ticks,
        "last_tick": run.last_tick,
        "t_final": run.last_tick * run.h,
        "modes": run.modes,
        "max_abs_error": max(errors) if errors else None,
        "baseline_per_agent": base,
        "tolerances": list(TOLERANCES),
        "audit": _audit(run),
        "agents": agents,
        "event_rate": _event_rate(run),
    }


def _event_rate(run: RunData) -> dict[str, Any]:
    ev = run.events
    by_kind = {
        kind: {
            i: ev.loc[(ev["agent"] == i) & (ev["kind"] == kind), "tick"].to_numpy()
            for i in run.agent_ids
        }
        for kind in ("comm", "control")
    }
    return event_rate(by_kind["comm"], by_kind["control"], run.h, run.last_tick)


def fault_numbers(run: RunData) -> dict[str, Any]:
    """What a fault did: the injected fault, message accounting, sum_i v_i, held links.

    On a weight-balanced graph ``sum_i v_i`` stays constant while every receiver holds the
    same value of each broadcast; a broadcast that one receiver never sees breaks that. The
    drift alone does not move the optimum: at an equilibrium ``z = c 1`` and
    ``L v = -alpha grad F(c 1)`` is solvable, for any ``sum_i v_i``, exactly when
    ``c = y*``. What does move it is a link that delivers nothing after t = 0
    (``held_links``): its receiver holds the sender's first ``z`` for good, like a leader
    with a constant value, and on a strongly connected graph the only equilibrium left has
    every ``z_i`` at that value instead of ``y*``.
    """
    traj = run.trajectory
    first = traj[traj["tick"] == traj["tick"].min()]
    last = traj[traj["tick"] == traj["tick"].max()]
    result = (run.run or {}).get("result") or {}
    links = result.get("links", [])
    totals = link_totals(result)
    z0 = {int(a): float(z) for a, z in zip(first["agent"], first["z"], strict=True)}
    held = [
        {
            "from": link["from"],
            "to": link["to"],
            "lost": link["sent"] - link["received"],
            "z_held": z0.get(link["from"]),
        }
        for link in links
        if link.get("sent", 0) > 1 and link.get("received") == 1
    ]
    return {
        "fault": (run.run or {}).get("fault"),
        "sum_v_initial": float(first["v"].sum()) if len(first) else None,
        "sum_v_final": float(last["v"].sum()) if len(last) else None,
        "links": links,
        "links_accounted": totals.accounted,
        "injected_drops": totals.injected_drops,
        "gaps": totals.gaps,
        "invalid_messages": totals.invalid_messages,
        "unexpected_publishers": result.get("unexpected_publishers") or {},
        "held_links": held,
        "y_star": run.y_star,
        # launch.sh --respawn: the agents' restarts (outage, checkpoint); older bags: none.
        "restarts": result.get("restarts") or [],
    }


def _fault_lines(f: dict[str, Any]) -> list[str]:
    lines = ["", "## Faults and message accounting", ""]
    lines.append(f"- injected fault: {f['fault'] or 'none'}")
    if f["sum_v_initial"] is not None:
        drift = f["sum_v_final"] - f["sum_v_initial"]
        lines.append(
            f"- sum_i v_i: {f['sum_v_initial']:.9g} at the start, {f['sum_v_final']:.9g} at "
            f"the end (drift {drift:.3g}; it is conserved while every broadcast arrives, "
            f"and its drift alone does not move the optimum: z = y* 1 is an equilibrium "
            f"for every value of the sum)"
        )
    for h in f.get("held_links", []):
        off = (
            ""
            if h["z_held"] is None
            else f" = {h['z_held']:.9g}, {abs(h['z_held'] - f['y_star']):.3g} off y*"
        )
        lines.append(
            f"- agent {h['to']} received no broadcast of agent {h['from']} after t = 0 "
            f"({h['lost']} lost): it held z_{h['from']}(0){off}, and the only equilibrium "
            f"left has every z_i at that held value, not at y*"
        )
    if f["links"]:
        lines.append(
            f"- links accounted (sent = received + injected drops, no gaps): "
            f"{'yes' if f['links_accounted'] else 'NO'}; injected drops {f['injected_drops']}, "
            f"gaps {f['gaps']}, invalid messages dropped {f['invalid_messages']}"
        )
        lines += [
            "",
            "| link | sent | received | gaps | invalid | injected drops |",
            "|---|---|---|---|---|---|",
        ]
        for link in f["links"]:
            lines.append(
                f"| {link['from']} -> {link['to']} | {link['sent']} | {link['received']} | "
                f"{link['gaps']} | {link['invalid']} | {link['injected_drops']} |"
            )
    if f["unexpected_publishers"]:
        lines.append(f"- unexpected publishers: {f['unexpected_publishers']}")
    lines += [f"- {line}" for line in restart_lines(f.get("restarts") or [])]
    return lines


def _g(x: float | None, fmt: str = ".6g") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _t(x: float | None) -> str:
    return "not reached" if x is None else format(x, ".6g")


def report_markdown(n: dict[str, Any], figures: list[str], csv_dir: str) -> str:
    """The text of report.md from ``report_numbers``; every number is printed with 6 digits."""
    modes = n["modes"]
    mode_text = (
        f"communication {modes.get('communication', '?')}, control {modes.get('control', '?')}"
        if modes
        else "not recorded"
    )
    source = "recorded bag" if n["source"] == "bag" else "in-process twin (`etoc simulate --out`)"
    lines = [
        f"# Run report: {n['scenario']}",
        "",
        f"- source: {source}, `{n['path']}`",
        f"- scenario file: `{n['scenario_file'] or 'unknown'}`",
        f"- h = {_g(n['h'])} s, duration = {_g(n['duration'])} s, {n['n_ticks']} ticks"
        + (
            f" (the recording stops at tick {n['last_tick']})"
            if n["last_tick"] != n["n_ticks"]
            else ""
        ),
        f"- modes: {mode_text}",
        f"- y* = {n['y_star']:.12g}",
        f"- final max_i |y_i - y*| = {_g(n['max_abs_error'])} at t = {_g(n['t_final'])} s",
        "",
        "## Audit (Assumptions 1-3, Lemma 1, Theorem 1)",
        "",
    ]
    aud = n["audit"]
    if aud["available"]:
        lines += ["| verdict | condition | detail |", "| --- | --- | --- |"]
        for c in aud["conditions"]:
            detail = c["detail"].replace("|", "\\|")
            lines.append(f"| {'holds' if c['holds'] else 'FAILS'} | {c['name']} | {detail} |")
    else:
        lines.append(f"Audit not run: {aud['detail']}.")
    tols = n["tolerances"]
    lines += [
        "",
        "## Convergence per agent",
        "",
        "Time to reach and stay within |y_i - y*| <= tol (s).",
        "",
        "| agent | y_i(t_final) | final error | "
        + " | ".join(f"time to {tol:g} (s)" for tol in tols)
        + " |",
        "| ---: | ---: | ---: | " + " | ".join("---:" for _ in tols) + " |",
    ]
    for a in n["agents"]:
        lines.append(
            f"| {a['id']} | {_g(a['y'], '.10g')} | {_g(a['final_error'])} | "
            + " | ".join(_t(a[_tol_key(tol)]) for tol in tols)
            + " |"
        )
    lines += [
        "",
        "## Events per agent",
        "",
        "Inter-event times in seconds.",
        "",
        "| agent | broadcasts | control updates | min comm dt | median comm dt "
        "| min control dt | median control dt |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for a in n["agents"]:
        lines.append(
            f"| {a['id']} | {a['broadcasts']} | {a['control_updates']} | "
            f"{_g(a['min_comm_interval'])} | {_g(a['median_comm_interval'])} | "
            f"{_g(a['min_control_interval'])} | {_g(a['median_control_interval'])} |"
        )
    rate = n["event_rate"]
    lines += [
        "",
        "## Event rate over time",
        "",
        f"Per {rate['window_s']:g} s window: events summed over agents, and in brackets the "
        "largest share of one agent's ticks in that window with an event of that kind.",
        "",
        "| window (s) | broadcasts | control updates |",
        "| --- | ---: | ---: |",
    ]
    for w in rate["windows"]:
        lines.append(
            f"| {w['t0']:.4g}-{w['t1']:.4g} | {w['broadcasts']} "
            f"({100 * w['broadcasts_max_share']:.1f} %) | {w['control_updates']} "
            f"({100 * w['control_updates_max_share']:.1f} %) |"
        )
    b = n["baseline_per_agent"]
    lines += [
        "",
        "## Against the time-scheduled baseline",
        "",
        f"Both modes periodic at the same h: {b} broadcasts and {b} control updates per agent "
        f"(t_final / h + 1). 'saved' = baseline - count; '%' = count / baseline.",
        "",
        "| agent | broadcasts | saved | % of baseline | control updates | saved | % of baseline |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for a in n["agents"]:
        lines.append(
            f"| {a['id']} | {a['broadcasts']} | {a['broadcasts_saved']} | "
            f"{a['broadcasts_pct_of_baseline']:.2f} | {a['control_updates']} | "
            f"{a['control_updates_saved']} | {a['control_updates_pct_of_baseline']:.2f} |"
        )
    lines += _fault_lines(n["faults"])
    lines += ["", "## Figures", ""]
    captions = {
        "z.png": "generator states z_i(t)",
        "y.png": "outputs y_i(t), dashed: y*",
        "u.png": "control inputs u_i(t), held between control events",
        "events.png": "event times per agent: communication red, control black",
        "intervals.png": "inter-event times (solid: communication, dotted: control)",
    }
    for f in figures:
        caption = captions.get(f, f)
        if f.startswith("plant_"):
            caption = f"agent {f[6:-4]}'s external plant: commanded input and measured output"
        lines += [f"![{caption}]({f})", ""]
    lines += [
        f"Per-topic CSV export in `{csv_dir}/`; the same numbers as JSON in `report.json`.",
        "",
    ]
    return "\n".join(lines)


def report(source: str | Path | RunData, out: str | Path) -> Path:
    """Write report.md, report.json, the figures and ``csv/`` into ``out``, atomically."""
    run = source if isinstance(source, RunData) else read(source)
    out = Path(out)
    with atomic_dir(out) as tmp:
        figures = [p.name for p in write_plots(run, tmp)]
        (tmp / "csv").mkdir()
        write_csv_files(run, tmp / "csv")
        numbers = report_numbers(run)
        numbers["figures"] = figures
        (tmp / "report.json").write_text(json.dumps(numbers, indent=2) + "\n")
        (tmp / "report.md").write_text(report_markdown(numbers, figures, "csv"))
    return out / "report.md"
