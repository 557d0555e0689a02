"""The twin's run record: the folder ``etoc simulate --out`` writes, written and read here.

``events.csv`` (tick, t, agent, kind, z, v, u), ``trajectory.csv`` (tick, t, agent,
x1..xn, y, z, v, u), ``summary.json`` (the simulate summary) and ``run.json`` (what a
reader needs without the scenario file). Floats are written with ``repr`` so they read
back bit for bit.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from etoc_agent.atomic import atomic_dir
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.scenario import Scenario
from etoc_plant_sim.twin import TwinResult

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["TWIN_FILES", "TwinFolder", "is_twin_folder", "read_twin_folder", "write_twin_folder"]

TWIN_FILES = ("events.csv", "trajectory.csv", "summary.json")
EVENT_COLUMNS = ["tick", "t", "agent", "kind", "z", "v", "u"]
TRAJECTORY_COLUMNS = ["tick", "t", "agent", "y", "z", "v", "u"]


def run_record(result: TwinResult, scenario: Scenario | None, scenario_file: str | None) -> dict:
    """``run.json``: the twin's counterpart of a bag's ``etoc.run`` record."""
    run: dict[str, Any] = {
        "source": "twin",
        "scenario": result.scenario,
        "scenario_file": str(Path(scenario_file).resolve()) if scenario_file else None,
        "h": result.h,
        "duration": scenario.params.duration if scenario else result.n_ticks * result.h,
        "n_ticks": result.n_ticks,
        "agent_ids": list(result.agent_ids),
        "y_star": result.y_star,
    }
    if scenario is not None:
        run["modes"] = {
            "communication": scenario.params.comm_mode,
            "control": scenario.params.control_mode,
        }
    return run


def write_twin_folder(
    result: TwinResult,
    out: Path,
    scenario: Scenario | None = None,
    scenario_file: str | Path | None = None,
) -> None:
    """Write events.csv, trajectory.csv, summary.json, run.json atomically (temp dir, rename).

    ``scenario`` is the scenario the twin ran (with any h/duration overrides applied) and
    ``scenario_file`` its path; run.json records both so the folder describes itself.
    """
    with atomic_dir(out) as tmp:
        with open(tmp / "events.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(EVENT_COLUMNS)
            for e in result.events:
                w.writerow(
                    [e["tick"], repr(e["t"]), e["agent"], e["kind"]]
                    + [repr(e[k]) for k in ("z", "v", "u")]
                )
        nx = max((len(r["x"]) for r in result.trajectory), default=0)
        with open(tmp / "trajectory.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(
                ["tick", "t", "agent", *[f"x{k + 1}" for k in range(nx)], "y", "z", "v", "u"]
            )
            for r in result.trajectory:
                xs = [repr(q) for q in r["x"]] + [""] * (nx - len(r["x"]))
                w.writerow(
                    [r["tick"], repr(r["t"]), r["agent"], *xs]
                    + [repr(r[k]) for k in ("y", "z", "v", "u")]
                )
        (tmp / "summary.json").write_text(json.dumps(result.summary(), indent=2) + "\n")
        run = run_record(result, scenario, None if scenario_file is None else str(scenario_file))
        (tmp / "run.json").write_text(json.dumps(run, indent=2) + "\n")


@dataclass
class TwinFolder:
    """A twin folder as read, checked column by column."""

    path: Path
    summary: dict[str, Any]
    run: dict[str, Any]
    events: pd.DataFrame
    trajectory: pd.DataFrame


def is_twin_folder(path: Path) -> bool:
    return path.is_dir() and all((path / f).is_file() for f in TWIN_FILES)


def read_twin_folder(path: Path) -> TwinFolder:
    """Read and check a twin folder; anything malformed is one ``EtocError`` naming the file."""
    try:
        summary = json.loads((path / "summary.json").read_text())
        run = json.loads((path / "run.json").read_text()) if (path / "run.json").is_file() else {}
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise EtocError(f"{path}: summary.json or run.json is not valid JSON: {exc}") from None
    events = _csv(path / "events.csv", EVENT_COLUMNS)
    trajectory = _csv(path / "trajectory.csv", TRAJECTORY_COLUMNS)
    if not isinstance(summary, dict) or "agents" not in summary:
        raise EtocError(f"{path / 'summary.json'}: not an `etoc simulate` summary")
    return TwinFolder(path, summary, run, events, trajectory)


def _csv(path: Path, columns: list[str]) -> pd.DataFrame:
    import pandas as pd

    try:
        # the files hold repr() floats; pandas >= 3 parses them back bit for bit
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise EtocError(f"{path}: not a readable CSV: {' '.join(str(exc).split())}") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise EtocError(f"{path}: expected columns {columns}, missing {missing}")
    return df
