"""The tuning tables of issue 27: the tuner on non-quadratic costs (``tuning.json``'s
``mixed`` rows) and the floor under the broadcasts beside ADMM (``message_floor.json``);
``tables.py`` renders them with the rest, and their headline rows."""

from __future__ import annotations

__all__ = ["floor_headline", "floor_table", "mixed_headline", "mixed_table"]


def _f(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def mixed_table(rows: list[dict]) -> list[str]:
    out = [
        "### The tuner on non-quadratic costs (`tuning.json`, `mixed`)",
        "",
        'Generated scenarios (`generate.py`, `costs="mixed"`: pseudo-Huber, logistic, '
        "quartic, cosh and quadratic in turn), `etoc tune --budget 100 --seeds 1` beside 40 "
        "reference-twin runs one after another (timed: half before, half after the tuning). "
        "Agreement: random points of the search box that the fast evaluator settles, within "
        "5 % of the reference's broadcasts and 1 s of its settling.",
        "",
        "| agents | tune wall (CPU) | 40 reference runs | ratio | CPU per evaluation | "
        "broadcasts / control (unseen) | agreement |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        a, u = r["agreement"], r.get("unseen") or {}
        out.append(
            f"| {r['agents']} | {r['tune_wall_s']:.1f} s ({r['tune_cpu_s']:.0f} s) | "
            f"{r['reference_40_wall_s']:.1f} s | {r['tune_over_40_reference_runs']:.2f}x | "
            f"{r['tune_cpu_s_per_evaluation']:.2f} s | {_f(r['broadcasts'], 0)} / "
            f"{_f(r['control_updates'], 0)} ({_f(u.get('broadcasts'), 0)} / "
            f"{_f(u.get('control_updates'), 0)}) | {a['within_5pc_and_1s']} of "
            f"{a['fast_settled']} |"
        )
    return [*out, ""]


def floor_table(doc: dict) -> list[str]:
    out = [
        "### Where the floor is: per-agent thresholds beside ADMM (`message_floor.json`)",
        "",
        "Random N = 16 and 64 from their tuned parameters, unseen initial conditions, "
        "broadcasts / control updates per agent to 1e-3 (medians), fast evaluator. Per-agent: "
        "each agent's threshold times its in-weight sum to the power kappa (mean 1). Full "
        "information: both triggers on every tick.",
        "",
        "| N | rule | broadcasts / control | settling (s) | vs ADMM |",
        "| --- | --- | --- | --- | --- |",
    ]
    for c in doc["cases"]:
        rules = {"uniform (tuned)": c["uniform"], **c["per_agent"]}
        for name, r in rules.items():
            out.append(
                f"| {c['N']} | {name} | {_f(r['broadcasts_per_agent'])} / "
                f"{_f(r['control_updates_per_agent'])} | {_f(r['t_settle'], 2)} | "
                f"{_f(r['over_admm'], 2)}x |"
            )
        full = c["full_information"]
        out.append(f"| {c['N']} | full information | every tick | {_f(full['t_settle'], 2)} | - |")
        free = c.get("free_per_agent")
        if free:
            b = free["unseen_best"]["broadcasts_per_agent"]
            out.append(
                f"| {c['N']} | a free multiplier per agent, searched on the tuning's own "
                f"conditions ({free['training_objective_start']:.1f} -> "
                f"{free['training_objective_best']:.1f} there) | {_f(b)} / "
                f"{_f(free['unseen_best']['control_updates_per_agent'])} | "
                f"{_f(free['unseen_best']['t_settle'], 2)} | "
                f"{_f(b / c['admm_messages_per_agent'] if b else None, 2)}x |"
            )
    return [*out, ""]


def mixed_headline(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    agents = " / ".join(str(r["agents"]) for r in rows)
    tune = " / ".join(f"{r['tune_wall_s']:.0f}" for r in rows)
    ref = " / ".join(f"{r['reference_40_wall_s']:.0f}" for r in rows)
    ratio = " / ".join(f"{r['tune_over_40_reference_runs']:.2f}x" for r in rows)
    return [
        f"| `etoc tune --budget 100 --seeds 1`, generated {agents} agents with non-quadratic "
        f"costs, against 40 reference-twin runs | {tune} s against {ref} s = {ratio} | <= 1x |"
    ]


def floor_headline(doc: dict) -> list[str]:
    cells = []
    for c in doc["cases"]:
        best = min(
            [c["uniform"], *c["per_agent"].values()],
            key=lambda r: r["broadcasts_per_agent"] or float("inf"),
        )
        cells.append(
            (c["N"], c["admm_messages_per_agent"], c["uniform"]["over_admm"], best["over_admm"])
        )
    if not cells:
        return []
    return [
        "| random N = "
        + " / ".join(str(n) for n, *_ in cells)
        + ": broadcasts per agent to 1e-3 against consensus ADMM's "
        + " / ".join(f"{a:g}" for _, a, *_ in cells)
        + " messages, tuned (best per-agent threshold rule) | "
        + " / ".join(f"{_f(t, 2)}x ({_f(b, 2)}x)" for *_, t, b in cells)
        + " | <= 0.7x |"
    ]
