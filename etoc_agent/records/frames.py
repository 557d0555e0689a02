"""Where a run becomes tables: pandas frames of a bag or of an ``etoc simulate --out`` folder.

``read(path)`` detects the source and returns a :class:`RunData` whose tables have the same
columns for both, so plots and reports treat a distributed run and a twin run alike:

- ``events``: tick, t, agent, kind (``comm`` | ``control``), in time order;
- ``states``: the broadcasts, agent, seq, tick, t, z, v;
- ``controls``: the control updates, agent, seq, tick, t, u, z, x1..xn;
- ``trajectory`` (alias ``telemetry``): tick, t, agent, x1..xn, y, z, v, u, one row per agent
  and tick from t = 0 (a bag's telemetry report of tick k is the state at tick k + 1).

``t`` is always ``tick * h``. ``export_csv`` writes one CSV per topic of a bag (or the
twin's events and trajectory).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from etoc_agent.atomic import atomic_dir
from etoc_agent.records.plants import plant_series
from etoc_agent.records.reader import Recording, expand_trajectory, read_bag
from etoc_agent.records.twin_folder import TWIN_FILES, is_twin_folder, read_twin_folder
from etoc_msgs_schema import agent_topic_id
from etoc_plant_sim.errors import EtocError

__all__ = ["RunData", "export_csv", "from_recording", "read", "topic_csv_name", "write_csv_files"]


@dataclass
class RunData:
    """Tables and metadata of one run; ``source`` is ``"bag"`` or ``"twin"``."""

    source: str
    path: Path
    scenario: str
    scenario_file: str | None
    y_star: float
    h: float
    duration: float
    n_ticks: int
    modes: dict[str, str]
    agent_ids: list[int]
    events: pd.DataFrame
    states: pd.DataFrame
    controls: pd.DataFrame
    trajectory: pd.DataFrame
    topics: dict[str, pd.DataFrame] = field(default_factory=dict)
    run: dict[str, Any] = field(default_factory=dict)
    # External plants (records/plants.py): measured y and commanded u per agent.
    plants: dict[int, dict[str, Any]] = field(default_factory=dict)

    @property
    def telemetry(self) -> pd.DataFrame:
        """The same table as ``trajectory``."""
        return self.trajectory

    @property
    def last_tick(self) -> int:
        """The last tick the run reached (``n_ticks`` unless a recording was cut short)."""
        return int(self.trajectory["tick"].max()) if len(self.trajectory) else 0


def _bag_path(path: Path) -> Path | None:
    """The bag at ``path``: an .mcap file, a bag directory, or a launch.sh ``--out`` folder."""
    if path.is_file() and path.suffix == ".mcap":
        return path
    if path.is_dir():
        if any(path.glob("*.mcap")):
            return path
        if (path / "bag").is_dir() and any((path / "bag").glob("*.mcap")):
            return path / "bag"
    return None


def read(path: str | Path) -> RunData:
    """Read a bag (directory or .mcap) or an ``etoc simulate --out`` folder."""
    path = Path(path)
    if not path.exists():
        raise EtocError(f"{path}: no such file or directory")
    if is_twin_folder(path):
        return _read_twin(path)
    bag = _bag_path(path)
    if bag is not None:
        return from_recording(read_bag(bag))
    raise EtocError(
        f"{path}: neither a bag (a directory with an .mcap file) nor an `etoc simulate --out` "
        f"folder ({', '.join(TWIN_FILES)})"
    )


# -- twin folders ---------------------------------------------------------------------------


def _read_twin(path: Path) -> RunData:
    folder = read_twin_folder(path)
    summary, run, events, traj = folder.summary, folder.run, folder.events, folder.trajectory
    ids = [int(a["id"]) for a in summary["agents"]]
    if run.get("h"):
        h = float(run["h"])
    else:  # folders written before run.json existed: the tick from the samples
        ticks = traj["tick"].to_numpy()
        h = float(traj["t"].iloc[-1] / ticks[-1]) if len(ticks) and ticks[-1] else float("nan")
    n_ticks = int(run.get("n_ticks", traj["tick"].max() if len(traj) else 0))
    xcols = _xcols(traj)
    traj = traj[["tick", "t", "agent", *xcols, "y", "z", "v", "u"]].sort_values(
        ["tick", "agent"], kind="stable", ignore_index=True
    )
    events = events.sort_values(["tick", "agent"], kind="stable", ignore_index=True)
    comm = events[events["kind"] == "comm"]
    states = comm[["agent", "tick", "t", "z", "v"]].copy()
    states.insert(1, "seq", states.groupby("agent").cumcount() + 1)
    ctrl = events[events["kind"] == "control"][["agent", "tick", "t", "u", "z"]].copy()
    ctrl.insert(1, "seq", ctrl.groupby("agent").cumcount() + 1)
    # the sample a control update was computed from is the state at its tick
    ctrl = ctrl.merge(traj[["tick", "agent", *xcols]], on=["tick", "agent"], how="left")
    return RunData(
        source="twin",
        path=path,
        scenario=str(run.get("scenario", summary.get("scenario", path.name))),
        scenario_file=run.get("scenario_file"),
        y_star=float(run.get("y_star", summary["y_star"])),
        h=h,
        duration=float(run.get("duration", n_ticks * h)),
        n_ticks=n_ticks,
        modes=dict(run.get("modes", {})),
        agent_ids=ids,
        events=events[["tick", "t", "agent", "kind"]].reset_index(drop=True),
        states=states.reset_index(drop=True),
        controls=ctrl.reset_index(drop=True),
        trajectory=traj,
        topics={"events": events, "trajectory": traj},
        run=run,
    )


def _xcols(df: pd.DataFrame) -> list[str]:
    cols = [c for c in df.columns if c.startswith("x") and c[1:].isdigit()]
    return sorted(cols, key=lambda c: int(c[1:]))


# -- bags -----------------------------------------------------------------------------------


def _names(msg: Any) -> tuple[str, ...] | None:
    """The field names of a decoded message (mcap-ros2's objects have ``__slots__``, the
    CDR codec's are dataclasses), or None for a plain value."""
    if dataclasses.is_dataclass(msg) and not isinstance(msg, type):
        return tuple(f.name for f in dataclasses.fields(msg))
    slots = getattr(msg, "__slots__", None)
    return tuple(slots) if slots is not None and not isinstance(msg, np.ndarray) else None


def _flatten(msg: Any, prefix: str = "") -> dict[str, Any]:
    """A decoded message as flat columns: ``stamp`` in seconds, arrays as ``x1..xn``."""
    row: dict[str, Any] = {}
    for name in _names(msg) or ():
        value = getattr(msg, name)
        key = f"{prefix}{name}"
        nested = _names(value)
        if nested is not None:
            if set(nested) == {"sec", "nanosec"}:
                row[key] = value.sec + value.nanosec * 1e-9
            else:
                row.update(_flatten(value, f"{key}_"))
        elif isinstance(value, (bytes, bytearray)):  # the tags: one hex string
            row[key] = bytes(value).hex()
        elif isinstance(value, (list, tuple, np.ndarray)) and not isinstance(value, str):
            for k, item in enumerate(value):
                row[f"{key}{k + 1}"] = item
        else:
            row[key] = value
    return row


def _frame(msgs: list[Any]) -> pd.DataFrame:
    return pd.DataFrame([_flatten(m) for m in msgs])


def from_recording(rec: Recording) -> RunData:
    """The tables of an already decoded :class:`~etoc_agent.records.reader.Recording`."""
    path = Path(rec.path)
    run = rec.run
    h = float(run["h"])
    ids = [int(i) for i in run["agent_ids"]]
    topics = {}
    for topic, msgs in sorted(rec.messages.items()):
        parsed = agent_topic_id(topic)
        if parsed and parsed[1] == "trajectory":  # one row per tick, not per batch
            msgs = [r for batch in msgs for r in expand_trajectory(batch, h)]
        topics[topic] = _frame(msgs)
    parts: dict[str, list[pd.DataFrame]] = {"state": [], "control": [], "telemetry": []}
    for topic, df in topics.items():
        parsed = agent_topic_id(topic)
        if parsed and len(df) and parsed[1] in parts:
            parts[parsed[1]].append(df.assign(agent=parsed[0]))
    reports = rec.per_agent("telemetry")
    parts["telemetry"] = [
        _frame(msgs).assign(agent=i) for i, msgs in sorted(reports.items()) if msgs
    ]

    def concat(kind: str, columns: list[str]) -> pd.DataFrame:
        frames = parts[kind]
        df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=columns)
        return df

    states = concat("state", ["agent", "seq", "tick", "z", "v"])
    states["tick"] = states["tick"].astype("int64")
    states["t"] = states["tick"] * h
    states = states[["agent", "seq", "tick", "t", "z", "v"]]
    controls = concat("control", ["agent", "seq", "tick", "u", "z"])
    controls["tick"] = controls["tick"].astype("int64")
    controls["t"] = controls["tick"] * h
    controls = controls[["agent", "seq", "tick", "t", "u", "z", *_xcols(controls)]]
    tel = concat("telemetry", ["agent", "tick", "y", "z", "v", "u"])
    tel = tel[tel["tick"] >= -1].copy()  # READY and the tick reports, not FINAL or WAITING
    # An agent repeats READY until tick 0 (START_REPORT_S): its first is the t = 0 state; a
    # CI run's duplicates counted agents twice in sum_i v_i at the start.
    ready = tel["tick"] == -1
    tel = pd.concat([tel[ready].drop_duplicates("agent"), tel[~ready]], ignore_index=True)
    tel["tick"] = tel["tick"].astype("int64") + 1  # report of tick k = state at t_{k+1}
    tel["t"] = tel["tick"] * h
    traj = tel[["tick", "t", "agent", *_xcols(tel), "y", "z", "v", "u"]]
    traj = traj.sort_values(["tick", "agent"], kind="stable", ignore_index=True)
    states = states.sort_values(["tick", "agent"], kind="stable", ignore_index=True)
    controls = controls.sort_values(["tick", "agent"], kind="stable", ignore_index=True)
    events = pd.concat(
        [
            states[["tick", "t", "agent"]].assign(kind="comm"),
            controls[["tick", "t", "agent"]].assign(kind="control"),
        ],
        ignore_index=True,
    )
    # same order as the twin's event list: by tick, agent, then comm before control
    events = events.sort_values(["tick", "agent", "kind"], kind="stable", ignore_index=True)
    return RunData(
        source="bag",
        path=path,
        scenario=str(run["scenario"]),
        scenario_file=run.get("scenario_file"),
        y_star=float(run["y_star"]),
        h=h,
        duration=float(run["duration"]),
        n_ticks=int(run["n_ticks"]),
        modes=dict(run.get("modes", {})),
        agent_ids=ids,
        events=events,
        states=states,
        controls=controls,
        trajectory=traj,
        topics=topics,
        run={**run, "result": rec.result, "file_complete": rec.complete},
        plants=plant_series(rec),
    )


# -- CSV export -----------------------------------------------------------------------------


def topic_csv_name(topic: str) -> str:
    """``/etoc/agent_1/state`` -> ``etoc_agent_1_state.csv``."""
    return topic.strip("/").replace("/", "_") + ".csv"


def write_csv_files(run: RunData, directory: Path) -> list[Path]:
    """Write the export into an existing directory (non-atomic; see ``export_csv``)."""
    written = []
    for topic, df in run.topics.items():
        target = directory / topic_csv_name(topic)
        df.to_csv(target, index=False, float_format="%.17g")
        written.append(target)
    return written


def export_csv(run_or_path: RunData | str | Path, out_dir: str | Path) -> list[Path]:
    """One CSV per topic of a bag (``etoc_agent_1_state.csv``, ``clock.csv`` ...), or
    ``events.csv`` and ``trajectory.csv`` of a twin run; ``out_dir`` is replaced atomically.
    """
    run = run_or_path if isinstance(run_or_path, RunData) else read(run_or_path)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir) as tmp:
        names = [p.name for p in write_csv_files(run, tmp)]
    return [out_dir / n for n in names]
