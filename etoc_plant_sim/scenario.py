"""Scenario YAML: strict validation, gains, costs, graph and seeded initial draws.

Schema (unknown keys are an error at every level)::

    name: str                       # optional, default: file stem
    description: str                # optional, free text
    agents:                         # list, ids positive and unique
      - id: 1
        A: [[...], ...]             # n x n (a bare number for n = 1)
        B: [b1, ..., bn]            # or a column [[b1], ..., [bn]]
        C: [c1, ..., cn]            # or a row [[c1, ..., cn]]
        cost: "(s - 2)**2 / 2"      # math in s, see cost.py for the whitelist
        K1: [k1, ..., kn]           # optional; default LQR with Q = I, R = 1
        x0: [...]                   # optional initial plant state
        z0: 0.0                     # optional initial generator state
        v0: 0.0                     # optional
    graph:
      edges: ["1 -> 2", [3, 1, 0.5]]   # "j -> i" (weight 1) or [j, i, a_ij]: i receives j
    params:
      alpha, beta: > 0
      c0, c1, c0_comm, c1_comm: >= 0
      gamma, gamma_comm: >= 0
      h: > 0                        # event-check period (s)
      duration: > 0                 # (s)
      modes: {communication: event|periodic, control: event|periodic}
      eta: > 0                      # optional, the eta of Lemma 1 / Theorem 1 (audit only)
      audit_interval: [lo, hi]      # optional, interval for Assumption 1 (audit only)
    initial:                        # optional, default {seed: 0, range: [-5, 5]}
      seed: int
      range: [lo, hi]

Missing x0/z0/v0 are drawn with ``numpy.random.default_rng(seed)`` uniformly in
``range``: agents in file order, for each x0 (n values), then z0, then v0, skipping the
ones given.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .cost import Cost, parse_cost, y_star
from .errors import EtocError, GraphError, ScenarioError, scenario_error
from .graph import Graph, check_assumption2
from .plant import Gains, Plant, design_gains

__all__ = [
    "MODES",
    "AgentSpec",
    "Params",
    "Scenario",
    "load_scenario",
    "scenario_from_dict",
]

MODES = ("event", "periodic")
_TOP_KEYS = {"name", "description", "agents", "graph", "params", "initial"}
_AGENT_KEYS = {"id", "A", "B", "C", "cost", "K1", "x0", "z0", "v0"}
_PARAM_REQUIRED = (
    "alpha",
    "beta",
    "c0",
    "c1",
    "gamma",
    "c0_comm",
    "c1_comm",
    "gamma_comm",
    "h",
    "duration",
    "modes",
)
_PARAM_OPTIONAL = ("eta", "audit_interval")
_EDGE_RE = re.compile(r"^\s*(\d+)\s*->\s*(\d+)\s*$")


@dataclass(frozen=True)
class Params:
    """Generator, trigger and run parameters (names as in the scenario file)."""

    alpha: float
    beta: float
    c0: float
    c1: float
    gamma: float
    c0_comm: float
    c1_comm: float
    gamma_comm: float
    h: float
    duration: float
    comm_mode: str = "event"
    control_mode: str = "event"
    eta: float | None = None
    audit_interval: tuple[float, float] | None = None

    @property
    def n_ticks(self) -> int:
        """Number of ticks ``round(duration / h)``."""
        return round(self.duration / self.h)

    def replace(self, **changes: Any) -> Params:
        """Copy with some fields changed (e.g. ``h`` or ``duration`` from the CLI)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, eq=False)
class AgentSpec:
    """One resolved agent: plant, gains, cost and initial state."""

    id: int
    plant: Plant
    gains: Gains
    cost: Cost
    x0: np.ndarray
    z0: float
    v0: float


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario; ``agents`` sorted by id, ``y_star`` computed independently."""

    name: str
    source: str
    agents: tuple[AgentSpec, ...]
    graph: Graph
    params: Params
    seed: int
    init_range: tuple[float, float]
    y_star: float

    def agent(self, agent_id: int) -> AgentSpec:
        """The agent with this id."""
        for a in self.agents:
            if a.id == agent_id:
                return a
        raise KeyError(agent_id)

    def in_weights(self, agent_id: int) -> dict[int, float]:
        """``{j: a_ij}`` of the in-neighbours of ``agent_id``, ascending j."""
        return self.graph.in_weights(agent_id)

    def with_params(self, **changes: Any) -> Scenario:
        """Copy with parameters overridden (h, duration, modes ...)."""
        return dataclasses.replace(self, params=self.params.replace(**changes))


def _check_keys(obj: Mapping, allowed: set[str], required: Sequence[str], src: str, where: str):
    unknown = sorted(set(map(str, obj)) - allowed)
    if unknown:
        raise scenario_error(
            src, where, f"only keys {sorted(allowed)}", f"unknown key {unknown[0]}"
        )
    for key in required:
        if key not in obj:
            raise scenario_error(src, where, f"key {key!r}", "missing")


def _number(value: Any, src: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise scenario_error(src, field, "a finite number", value)
    return float(value)


def _vector(value: Any, n: int | None, src: str, field: str) -> np.ndarray:
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise scenario_error(src, field, "a non-empty list of numbers", value)
    if all(isinstance(v, list) and len(v) == 1 for v in value):
        value = [v[0] for v in value]  # column form [[b1], [b2]]
    elif len(value) == 1 and isinstance(value[0], list):
        value = value[0]  # row form [[c1, c2]]
    out = np.array([_number(v, src, f"{field}[{k}]") for k, v in enumerate(value)])
    if n is not None and out.size != n:
        raise scenario_error(src, field, f"{n} entries (the order of A)", f"{out.size} entries")
    return out


def _matrix(value: Any, src: str, field: str) -> np.ndarray:
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = [[value]]
    if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
        raise scenario_error(src, field, "a square matrix as a list of rows", value)
    n = len(value)
    for r, row in enumerate(value):
        if len(row) != n:
            raise scenario_error(src, f"{field}[{r}]", f"{n} entries (square matrix)", len(row))
    return np.array(
        [
            [_number(v, src, f"{field}[{r}][{c}]") for c, v in enumerate(row)]
            for r, row in enumerate(value)
        ]
    )


def _interval(value: Any, src: str, field: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise scenario_error(src, field, "[lo, hi]", value)
    lo, hi = _number(value[0], src, f"{field}[0]"), _number(value[1], src, f"{field}[1]")
    if not lo < hi:
        raise scenario_error(src, field, "lo < hi", value)
    return lo, hi


def _params(raw: Any, src: str) -> Params:
    if not isinstance(raw, dict):
        raise scenario_error(src, "params", "a mapping", raw)
    _check_keys(raw, set(_PARAM_REQUIRED) | set(_PARAM_OPTIONAL), _PARAM_REQUIRED, src, "params")
    vals = {k: _number(raw[k], src, f"params.{k}") for k in _PARAM_REQUIRED if k != "modes"}
    for k in ("alpha", "beta", "h", "duration"):
        if not vals[k] > 0:
            raise scenario_error(src, f"params.{k}", "a number > 0", raw[k])
    for k in ("c0", "c1", "c0_comm", "c1_comm", "gamma", "gamma_comm"):
        if vals[k] < 0:
            raise scenario_error(src, f"params.{k}", "a number >= 0", raw[k])
    if vals["duration"] < vals["h"]:
        raise scenario_error(src, "params.duration", f">= h = {vals['h']}", raw["duration"])
    modes = raw["modes"]
    if not isinstance(modes, dict):
        raise scenario_error(src, "params.modes", "a mapping {communication, control}", modes)
    _check_keys(
        modes, {"communication", "control"}, ("communication", "control"), src, "params.modes"
    )
    for k in ("communication", "control"):
        if modes[k] not in MODES:
            raise scenario_error(src, f"params.modes.{k}", "'event' or 'periodic'", modes[k])
    eta = None
    if raw.get("eta") is not None:
        eta = _number(raw["eta"], src, "params.eta")
        if not eta > 0:
            raise scenario_error(src, "params.eta", "a number > 0", raw["eta"])
    interval = None
    if raw.get("audit_interval") is not None:
        interval = _interval(raw["audit_interval"], src, "params.audit_interval")
    return Params(
        **vals,
        comm_mode=modes["communication"],
        control_mode=modes["control"],
        eta=eta,
        audit_interval=interval,
    )


def _edges(raw: Any, src: str) -> list[tuple[int, int, float]]:
    if not isinstance(raw, dict):
        raise scenario_error(src, "graph", "a mapping with key 'edges'", raw)
    _check_keys(raw, {"edges"}, ("edges",), src, "graph")
    if not isinstance(raw["edges"], list) or not raw["edges"]:
        raise scenario_error(src, "graph.edges", "a non-empty list", raw["edges"])
    out = []
    for k, e in enumerate(raw["edges"]):
        field = f"graph.edges[{k}]"
        if isinstance(e, str):
            m = _EDGE_RE.match(e)
            if not m:
                raise scenario_error(src, field, "'j -> i'", e)
            out.append((int(m.group(1)), int(m.group(2)), 1.0))
        elif isinstance(e, list) and len(e) == 3:
            j, i = (_agent_id(v, src, field) for v in e[:2])
            out.append((j, i, _number(e[2], src, f"{field}[2]")))
        else:
            raise scenario_error(src, field, "'j -> i' or [j, i, weight]", e)
    return out


def _agent_id(value: Any, src: str, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise scenario_error(src, field, "a positive integer agent id", value)
    return value


def _initial(raw: Any, src: str) -> tuple[int, tuple[float, float]]:
    if raw is None:
        return 0, (-5.0, 5.0)
    if not isinstance(raw, dict):
        raise scenario_error(src, "initial", "a mapping {seed, range}", raw)
    _check_keys(raw, {"seed", "range"}, (), src, "initial")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise scenario_error(src, "initial.seed", "a non-negative integer", seed)
    rng = _interval(raw.get("range", [-5.0, 5.0]), src, "initial.range")
    return seed, rng


def scenario_from_dict(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario mapping and resolve gains, costs, graph and draws."""
    src = source
    if not isinstance(data, dict):
        raise scenario_error(src, "<top level>", "a mapping", type(data).__name__)
    _check_keys(data, _TOP_KEYS, ("agents", "graph", "params"), src, "<top level>")
    params = _params(data["params"], src)
    seed, init_range = _initial(data.get("initial"), src)
    raw_agents = data["agents"]
    if not isinstance(raw_agents, list) or not raw_agents:
        raise scenario_error(src, "agents", "a non-empty list", raw_agents)
    rng = np.random.default_rng(seed)
    lo, hi = init_range
    agents: list[AgentSpec] = []
    seen: set[int] = set()
    for k, ra in enumerate(raw_agents):
        where = f"agents[{k}]"
        if not isinstance(ra, dict):
            raise scenario_error(src, where, "a mapping", ra)
        _check_keys(ra, _AGENT_KEYS, ("id", "A", "B", "C", "cost"), src, where)
        aid = _agent_id(ra["id"], src, f"{where}.id")
        if aid in seen:
            raise scenario_error(src, f"{where}.id", "a unique id", aid)
        seen.add(aid)
        a = _matrix(ra["A"], src, f"{where}.A")
        n = a.shape[0]
        b = _vector(ra["B"], n, src, f"{where}.B")
        c = _vector(ra["C"], n, src, f"{where}.C")
        cost = parse_cost(ra["cost"], f"{src}: {where}.cost")
        k1 = _vector(ra["K1"], n, src, f"{where}.K1") if ra.get("K1") is not None else None
        plant = Plant(a, b, c)
        gains = design_gains(plant, k1, agent=f"{src}: agent {aid}")
        if ra.get("x0") is not None:
            x0 = _vector(ra["x0"], n, src, f"{where}.x0")
        else:
            x0 = rng.uniform(lo, hi, size=n)
        z0 = (
            _number(ra["z0"], src, f"{where}.z0")
            if ra.get("z0") is not None
            else float(rng.uniform(lo, hi))
        )
        v0 = (
            _number(ra["v0"], src, f"{where}.v0")
            if ra.get("v0") is not None
            else float(rng.uniform(lo, hi))
        )
        agents.append(AgentSpec(aid, plant, gains, cost, x0, z0, v0))
    agents.sort(key=lambda s: s.id)
    graph = Graph.from_edges([s.id for s in agents], _edges(data["graph"], src))
    try:
        check_assumption2(graph, f"{src}: graph")
    except GraphError:
        raise
    name = data.get("name", Path(source).stem if source != "<scenario>" else "scenario")
    if not isinstance(name, str):
        raise scenario_error(src, "name", "a string", name)
    ystar = y_star([s.cost for s in agents])
    return Scenario(name, src, tuple(agents), graph, params, seed, init_range, ystar)


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file (``yaml.safe_load``); errors name the file."""
    p = Path(path)
    text = p.read_text(encoding="utf-8")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{p}: not valid YAML: {str(exc).splitlines()[0]}") from None
    try:
        return scenario_from_dict(data, str(p))
    except EtocError:
        raise
