"""The supervisor's start-up from its parameters, ROS-free: which are required, the plan
resolved from the scenario with the run's overrides, and the clock protocol built.

Plain values in (the parameters as a mapping), plain values out: the node only declares
the parameters and hands them here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from etoc_agent.runtime.contracts import (
    EXTERNAL_RTF,
    LOCKSTEP_EXTERNAL,
    RESPAWN_GRACE_S,
    SUPERVISOR_NODE,
)
from etoc_agent.runtime.overload import parse_groups
from etoc_agent.runtime.plan_cache import cached_plan
from etoc_agent.runtime.plant_watch import PlantWatch
from etoc_agent.runtime.supervision import RunClock
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.plan import RunPlan

__all__ = ["check_external", "resolve_plan", "run_clock", "run_plan", "supervisor_paths"]


def supervisor_paths(run: Mapping[str, Any]) -> tuple[str, str]:
    """(scenario file, resolved; bag folder), or the one parameter that is wrong."""
    for name in ("scenario_file", "bag_dir"):
        if not run[name]:
            raise EtocError(f"{SUPERVISOR_NODE}: parameter {name}: required, got nothing")
    bag_dir = str(run["bag_dir"])
    if Path(bag_dir).exists():
        raise EtocError(f"{SUPERVISOR_NODE}: parameter bag_dir: {bag_dir} exists already")
    return str(Path(str(run["scenario_file"])).resolve()), bag_dir


def resolve_plan(
    scenario_file: str, duration: float | None, h: float | None, external_plants: bool = False
) -> RunPlan:
    """The scenario with the run's overrides (``None``: not given), resolved into the numeric
    plan (heavy imports: sympy, scipy, networkx, in this process only)."""
    from etoc_plant_sim.plan import plan_from_scenario
    from etoc_plant_sim.scenario import load_scenario

    scenario = load_scenario(scenario_file).with_overrides(duration, h)
    if external_plants:
        scenario = scenario.with_external_plants()
    return plan_from_scenario(scenario)


def check_external(plan: RunPlan, clock_mode: str, rtf: float) -> None:
    """External plants run in wall time: realtime at a real-time factor of 1 only."""
    if not plan.external_ids:
        return
    if clock_mode != "realtime":
        raise EtocError(f"{plan.scenario}: agents {plan.external_ids}: {LOCKSTEP_EXTERNAL}")
    if rtf != 1.0:
        raise EtocError(f"{plan.scenario}: agents {plan.external_ids}: {EXTERNAL_RTF}")


def run_plan(
    scenario_file: str,
    run: Mapping[str, Any],
    ids: list[int],
    note: Callable[[str], object] | None = None,
) -> RunPlan:
    """The run's plan, resolved or from the plan cache (``plan_cache.py``; ``note`` is told
    which); ``ids``: the agents whose endpoints were made from the same file."""
    # A ROS parameter cannot be None: its 0 default means "not given".
    duration, h = (float(run[k]) or None for k in ("duration", "h"))
    external = bool(run.get("external_plants", False))
    plan, source = cached_plan(
        scenario_file,
        (duration, h, external),
        lambda: resolve_plan(scenario_file, duration, h, external),
    )
    if note is not None:
        note(f"plan {source}")
    check_external(plan, str(run["clock_mode"]), float(run["real_time_factor"]))
    if plan.ids != ids:  # the same file read twice: only if it changed
        raise EtocError(f"{scenario_file}: agents: changed while the supervisor read it")
    return plan


def run_clock(
    plan: RunPlan, run: Mapping[str, Any], started: float, plants: PlantWatch | None = None
) -> RunClock:
    """The clock protocol for ``plan`` with the run's parameters (``started``: monotonic),
    watching the sensors of ``plants``, the external ones."""
    rtf = float(run["real_time_factor"])
    clock = RunClock(
        ids=plan.ids,
        h=plan.params.h,
        n_ticks=plan.params.n_ticks,
        clock_mode=str(run["clock_mode"]),
        agent_timeout=float(run["agent_timeout"]),
        startup_timeout=float(run["startup_timeout"]),
        tolerance=float(run["clock_tolerance"]) * rtf,  # simulated seconds
        rtf=rtf,
        started=started,
        respawn_grace=RESPAWN_GRACE_S if run["respawn"] else 0.0,
    )
    if plants is not None:
        clock.lacks, clock.sensor_fault = plants.unheard, plants.silent_while
    try:
        clock.overload.groups = parse_groups(str(run.get("agent_processes", "")), plan.ids)
    except ValueError:
        raise EtocError(
            f"agent_processes: not ';'-separated lists of agent ids: {run['agent_processes']!r}"
        ) from None
    return clock
