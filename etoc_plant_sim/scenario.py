"""Scenario YAML: strict validation, gains, costs, graph and seeded initial draws.

Schema (unknown keys are an error at every level)::

    name: str                       # optional, default: file stem
    description: str                # optional, free text
    agents:                         # list, ids unique in 1 .. 2**32 - 1
      - id: 1
        A: [[...], ...]             # n x n (a bare number for n = 1)
        B: [b1, ..., bn]            # or a column [[b1], ..., [bn]]
        C: [c1, ..., cn]            # or a row [[c1, ..., cn]]
        cost: "(s - 2)**2 / 2"      # math in s, see cost.py for the whitelist
        K1: [k1, ..., kn]           # optional; default LQR with Q = I, R = 1
        x0: [...]                   # optional initial plant state
        z0: 0.0                     # optional initial generator state
        v0: 0.0                     # optional
        plant:                      # optional, default {mode: internal}
          mode: external            # internal (the agent integrates it) | external
          state_topic: /etoc/agent_1/plant/joint_states  # sensor_msgs/JointState
          command_topic: /etoc/agent_1/plant/commands    # std_msgs/Float64MultiArray
          joints: [agent_1]         # n names (x[k] = position), or 1 for n = 2 (pos, vel)
          publisher: etoc_plant_1   # the node expected on state_topic
          sensor_timeout: 0.5       # s without a sample: a fault
          residual_bound: 0.05      # |x - model prediction|_inf beyond it: counted
    graph:
      edges: ["1 -> 2", [3, 1, 0.5]]   # "j -> i" (weight 1) or [j, i, a_ij]: i receives j
                                       # (a_ij > 0; each edge once, no self-loops)
    params:
      alpha, beta: > 0
      c0, c1, c0_comm, c1_comm: >= 0
      gamma, gamma_comm: >= 0
      h: > 0                        # event-check period (s)
      duration: >= h                # (s), at most MAX_TICKS = 1e9 ticks
      modes: {communication: event|periodic, control: event|periodic}
      eta: > 0                      # optional, the eta of Lemma 1 / Theorem 1 (audit only)
      audit_interval: [lo, hi]      # optional, interval for Assumption 1 and the cost check
    initial:                        # optional, default {seed: 0, range: [-5, 5]}
      seed: int
      range: [lo, hi]

Missing x0/z0/v0 are drawn with ``numpy.random.default_rng(seed)`` uniformly in
``range``: agents in file order, for each x0 (n values), then z0, then v0, skipping the
ones given.

Input is untrusted. A file is checked before it is parsed: it must be a regular file of at
most ``MAX_FILE_BYTES`` (1 MiB, from ``stat``, before reading) and UTF-8. YAML is parsed
by a ``SafeLoader`` that refuses anchors and aliases (so a billion-laughs document never
expands), duplicate keys and nesting deeper than ``MAX_YAML_DEPTH``. Each cost must be
real, finite, twice differentiable and convex on the sample interval (``audit_interval``
if given, else ``[-R, R]``, ``R = 10 + max(|initial range|, |z0_i|, |y_i(0)|)``):
``f'' < 0`` at a sampled point is rejected as non-convex, and ``sign``, ``Heaviside`` or
``DiracDelta`` in f' or f'' (what sympy makes of ``abs`` at a kink) as non-differentiable.
Every failure is an ``EtocError`` whose one-line message names the file and the field.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import sympy

from .cost import Cost, parse_cost, y_star
from .errors import EtocError, GraphError, ScenarioError
from .external import PLANT_MODES, PlantLink
from .graph import Graph, check_assumption2
from .plant import Gains, Plant, design_gains
from .scenario_yaml import (
    EDGE_RE,
    MAX_FILE_BYTES,
    MAX_YAML_DEPTH,
    _clip,
    _error,
    _read_yaml,
    _show,
    _Shown,
)

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_TICKS",
    "MAX_YAML_DEPTH",
    "MODES",
    "AgentSpec",
    "Params",
    "Scenario",
    "load_scenario",
    "read_scenario_data",
    "scenario_from_dict",
    "with_initial_draw",
]

MODES = ("event", "periodic")
_TOP_KEYS = {"name", "description", "agents", "graph", "params", "initial"}
_AGENT_KEYS = {"id", "A", "B", "C", "cost", "K1", "x0", "z0", "v0", "plant"}
_PLANT_KEYS = {
    "mode",
    "state_topic",
    "command_topic",
    "joints",
    "publisher",
    "sensor_timeout",
    "residual_bound",
}
_TOPIC_RE = re.compile(r"^/[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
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
MAX_TICKS = 10**9  # duration / h
MAX_AGENT_ID = 2**32 - 1  # agent ids travel as uint32 (etoc_msgs_schema)
COST_SAMPLES = 2001  # grid points for the convexity / finiteness check of each cost
CONVEXITY_TOL = 1e-9  # f'' >= -CONVEXITY_TOL * max(1, max |f''|) counts as convex
_KINKS = (sympy.sign, sympy.Heaviside, sympy.DiracDelta, sympy.Derivative, sympy.Subs)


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
    link: PlantLink = dataclasses.field(default_factory=PlantLink)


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

    def with_overrides(self, duration: float | None = None, h: float | None = None) -> Scenario:
        """The run's ``duration`` / ``h`` overrides (``None``: not given, the file's value);
        the one place ``etoc simulate/compare --duration/--h``, the twin and the supervisor's
        parameters turn into a scenario."""
        changes = {k: float(v) for k, v in (("duration", duration), ("h", h)) if v is not None}
        return self.with_params(**changes) if changes else self

    def with_external_plants(self) -> Scenario:
        """Every internal plant made external on etoc's default topics (``--external-plants``)."""
        agents = tuple(
            a
            if a.link.external
            else dataclasses.replace(a, link=PlantLink.default_external(a.id, a.plant.A.shape[0]))
            for a in self.agents
        )
        return dataclasses.replace(self, agents=agents)

    def with_params(self, **changes: Any) -> Scenario:
        """Copy with parameters overridden (h, duration, modes ...), checked like the file's.

        Every override (``etoc simulate --h``, a node's ``duration`` parameter) comes
        through here, so ``h > 0``, ``duration >= h`` and the tick cap hold for all of them.
        """
        params = self.params.replace(**changes)
        where = f"{self.source}: override of params"
        if not (math.isfinite(params.h) and params.h > 0):
            raise ScenarioError(f"{where}.h: expected a number > 0, got {params.h!r}")
        if not (math.isfinite(params.duration) and params.duration >= params.h):
            raise ScenarioError(
                f"{where}.duration: expected >= h = {params.h:g}, got {params.duration!r}"
            )
        if params.duration / params.h > MAX_TICKS:
            raise ScenarioError(
                f"{where}: expected duration / h <= {MAX_TICKS:.0e} ticks, "
                f"got {params.duration / params.h:.3g}"
            )
        return dataclasses.replace(self, params=params)


def _check_keys(obj: Mapping, allowed: set[str], required: Sequence[str], src: str, where: str):
    unknown = [k for k in obj if not (isinstance(k, str) and k in allowed)]
    if unknown:
        shown = unknown[0] if isinstance(unknown[0], str) else _show(unknown[0])
        raise _error(src, where, f"only keys {sorted(allowed)}", f"unknown key {_clip(str(shown))}")
    for key in required:
        if key not in obj:
            raise _error(src, where, f"key {key!r}", "missing")


def _number(value: Any, src: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _error(src, field, "a finite number", value)
    try:
        out = float(value)
    except (OverflowError, ValueError, TypeError):  # an int beyond the float range
        raise _error(src, field, "a finite number", value) from None
    if not math.isfinite(out):
        raise _error(src, field, "a finite number", value)
    return out


def _vector(value: Any, n: int | None, src: str, field: str) -> np.ndarray:
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise _error(src, field, "a non-empty list of numbers", value)
    if all(isinstance(v, list) and len(v) == 1 for v in value):
        value = [v[0] for v in value]  # column form [[b1], [b2]]
    elif len(value) == 1 and isinstance(value[0], list):
        value = value[0]  # row form [[c1, c2]]
    out = np.array([_number(v, src, f"{field}[{k}]") for k, v in enumerate(value)], dtype=float)
    if n is not None and out.size != n:
        raise _error(src, field, f"{n} entries (the order of A)", _Shown(f"{out.size} entries"))
    return out


def _matrix(value: Any, src: str, field: str) -> np.ndarray:
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = [[value]]
    if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
        raise _error(src, field, "a square matrix as a list of rows", value)
    n = len(value)
    for r, row in enumerate(value):
        if len(row) != n:
            raise _error(src, f"{field}[{r}]", f"{n} entries (square matrix)", len(row))
    return np.array(
        [
            [_number(v, src, f"{field}[{r}][{c}]") for c, v in enumerate(row)]
            for r, row in enumerate(value)
        ],
        dtype=float,
    )


def _interval(value: Any, src: str, field: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise _error(src, field, "[lo, hi]", value)
    lo, hi = _number(value[0], src, f"{field}[0]"), _number(value[1], src, f"{field}[1]")
    if not lo < hi:
        raise _error(src, field, "lo < hi", value)
    if not math.isfinite(hi - lo):
        raise _error(src, field, "hi - lo finite", value)
    return lo, hi


def _params(raw: Any, src: str) -> Params:
    if not isinstance(raw, dict):
        raise _error(src, "params", "a mapping", raw)
    _check_keys(raw, set(_PARAM_REQUIRED) | set(_PARAM_OPTIONAL), _PARAM_REQUIRED, src, "params")
    vals = {k: _number(raw[k], src, f"params.{k}") for k in _PARAM_REQUIRED if k != "modes"}
    for k in ("alpha", "beta", "h", "duration"):
        if not vals[k] > 0:
            raise _error(src, f"params.{k}", "a number > 0", raw[k])
    for k in ("c0", "c1", "c0_comm", "c1_comm", "gamma", "gamma_comm"):
        if vals[k] < 0:
            raise _error(src, f"params.{k}", "a number >= 0", raw[k])
    if vals["duration"] < vals["h"]:
        raise _error(src, "params.duration", f">= h = {vals['h']}", raw["duration"])
    if not vals["duration"] / vals["h"] <= MAX_TICKS:
        raise _error(
            src, "params.duration", f"duration / h <= {MAX_TICKS:.0e} ticks", raw["duration"]
        )
    modes = raw["modes"]
    if not isinstance(modes, dict):
        raise _error(src, "params.modes", "a mapping {communication, control}", modes)
    _check_keys(
        modes, {"communication", "control"}, ("communication", "control"), src, "params.modes"
    )
    for k in ("communication", "control"):
        if not isinstance(modes[k], str) or modes[k] not in MODES:
            raise _error(src, f"params.modes.{k}", "'event' or 'periodic'", modes[k])
    eta = None
    if raw.get("eta") is not None:
        eta = _number(raw["eta"], src, "params.eta")
        if not eta > 0:
            raise _error(src, "params.eta", "a number > 0", raw["eta"])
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


def _plant_link(raw: Any, src: str, where: str, aid: int, n: int) -> PlantLink:
    """An agent's ``plant`` mapping (docs/scenario-format.md#external-plants)."""
    if raw is None:
        return PlantLink()
    if not isinstance(raw, dict):
        raise _error(src, where, "a mapping", raw)
    _check_keys(raw, _PLANT_KEYS, ("mode",), src, where)
    mode = raw["mode"]
    if mode not in PLANT_MODES:
        raise _error(src, f"{where}.mode", "'internal' or 'external'", mode)
    if mode == "internal":
        if len(raw) > 1:
            raise _error(src, where, "no other key with mode internal", _Shown(str(sorted(raw))))
        return PlantLink()
    link = PlantLink.default_external(aid, n)
    values: dict[str, Any] = {}
    for key in ("state_topic", "command_topic"):
        if key in raw:
            value = raw[key]
            if not isinstance(value, str) or not _TOPIC_RE.match(value):
                raise _error(src, f"{where}.{key}", "an absolute ROS topic name", value)
            values[key] = value
    if "publisher" in raw:
        if not isinstance(raw["publisher"], str) or not _NAME_RE.match(raw["publisher"]):
            raise _error(src, f"{where}.publisher", "a ROS node name", raw["publisher"])
        values["publisher"] = raw["publisher"]
    if "joints" in raw:
        joints = raw["joints"]
        if not (
            isinstance(joints, list) and joints and all(isinstance(j, str) and j for j in joints)
        ):
            raise _error(src, f"{where}.joints", "a non-empty list of joint names", joints)
        if len(set(joints)) != len(joints):
            raise _error(src, f"{where}.joints", "distinct names", joints)
        if not (len(joints) == n or (n == 2 and len(joints) == 1)):
            expected = f"{n} names (one per state)" + (
                " or 1 (position, velocity)" if n == 2 else ""
            )
            raise _error(src, f"{where}.joints", expected, _Shown(f"{len(joints)} names"))
        values["joints"] = tuple(joints)
    for key in ("sensor_timeout", "residual_bound"):
        if key in raw:
            value = _number(raw[key], src, f"{where}.{key}")
            if not value > 0:
                raise _error(src, f"{where}.{key}", "a number > 0", raw[key])
            values[key] = value
    if values.get("state_topic", link.state_topic) == values.get(
        "command_topic", link.command_topic
    ):
        raise _error(
            src,
            f"{where}.command_topic",
            "another topic than state_topic",
            raw.get("command_topic"),
        )
    return dataclasses.replace(link, **values)


def _check_plant_topics(agents: Sequence[AgentSpec], fields: dict[int, str], src: str) -> None:
    """Each joint of a sensor topic read by one agent, each command topic written by one,
    no topic both, and none of etoc's own topics (but an agent's own /etoc/agent_<i>/plant/)."""
    joints: dict[tuple[str, str], int] = {}
    commands: dict[str, int] = {}
    sensors = {a.link.state_topic for a in agents if a.link.external}
    for spec in agents:
        if spec.link.external and spec.link.command_topic in sensors:
            where = f"{fields[spec.id]}.plant.command_topic"
            raise _error(
                src, where, "a topic no agent reads its state from", spec.link.command_topic
            )
    for spec in agents:
        link, where = spec.link, f"{fields[spec.id]}.plant"
        if not link.external:
            continue
        for joint in link.joints:
            other = joints.setdefault((link.state_topic, joint), spec.id)
            if other != spec.id:
                raise _error(
                    src,
                    f"{where}.joints",
                    f"joints of its own (agent {other} reads {joint!r} there)",
                    joint,
                )
        for key, topic in (
            ("state_topic", link.state_topic),
            ("command_topic", link.command_topic),
        ):
            owned = topic.startswith("/etoc/") and not topic.startswith(
                f"/etoc/agent_{spec.id}/plant/"
            )
            if owned or topic == "/clock":
                raise _error(src, f"{where}.{key}", "a topic outside etoc's own (/etoc/...)", topic)
        other = commands.setdefault(link.command_topic, spec.id)
        if other != spec.id:
            raise _error(
                src,
                f"{where}.command_topic",
                f"a topic of its own (agent {other} writes it)",
                link.command_topic,
            )


def _edges(raw: Any, src: str, ids: Sequence[int]) -> list[tuple[int, int, float]]:
    if not isinstance(raw, dict):
        raise _error(src, "graph", "a mapping with key 'edges'", raw)
    _check_keys(raw, {"edges"}, ("edges",), src, "graph")
    if not isinstance(raw["edges"], list) or not raw["edges"]:
        raise _error(src, "graph.edges", "a non-empty list", raw["edges"])
    known = set(ids)
    first: dict[tuple[int, int], str] = {}
    out = []
    for k, e in enumerate(raw["edges"]):
        field = f"graph.edges[{k}]"
        if isinstance(e, str):
            m = EDGE_RE.match(e)
            if not m:
                raise _error(src, field, "'j -> i'", e)
            j, i, weight = int(m.group(1)), int(m.group(2)), 1.0
        elif isinstance(e, list) and len(e) == 3:
            j, i = (_agent_id(v, src, f"{field}[{n}]") for n, v in enumerate(e[:2]))
            weight = _number(e[2], src, f"{field}[2]")
            if not weight > 0:
                raise _error(src, f"{field}[2]", "a weight > 0", e[2])
        else:
            raise _error(src, field, "'j -> i' or [j, i, weight]", e)
        for end in (j, i):
            if end not in known:
                msg = _error(
                    src,
                    field,
                    f"agent ids in {_show(sorted(known))}",
                    _Shown(f"edge {j} -> {i} naming unknown agent {end}"),
                )
                raise GraphError(str(msg))
        if i == j:
            raise GraphError(str(_error(src, field, "j != i", _Shown(f"self-loop {j} -> {i}"))))
        if (j, i) in first:
            raise GraphError(
                str(
                    _error(
                        src, field, f"each edge once (also {first[j, i]})", _Shown(f"{j} -> {i}")
                    )
                )
            )
        first[j, i] = field
        out.append((j, i, weight))
    return out


def _agent_id(value: Any, src: str, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_AGENT_ID:
        raise _error(src, field, f"a positive integer agent id <= {MAX_AGENT_ID}", value)
    return value


def _initial(raw: Any, src: str) -> tuple[int, tuple[float, float]]:
    if raw is None:
        return 0, (-5.0, 5.0)
    if not isinstance(raw, dict):
        raise _error(src, "initial", "a mapping {seed, range}", raw)
    _check_keys(raw, {"seed", "range"}, (), src, "initial")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**128:
        raise _error(src, "initial.seed", "a non-negative integer below 2**128", seed)
    rng = _interval(raw.get("range", [-5.0, 5.0]), src, "initial.range")
    return seed, rng


def _gains(plant: Plant, k1: np.ndarray | None, src: str, where: str, aid: int) -> Gains:
    """``design_gains`` with numerical failures (LQR on an unstabilisable pair ...) named."""
    try:
        # scipy warns (RuntimeWarning) on a stiff A + B K1 and solves a perturbed Lyapunov
        # equation; the audit reports lambda_max(P), and an error must stay one line.
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return design_gains(plant, k1, agent=f"{src}: agent {aid}")
    except EtocError:
        raise
    except (ValueError, TypeError, ArithmeticError, IndexError, NotImplementedError) as exc:
        what = "a stabilising K1" if k1 is not None else "(A, B) stabilisable for the LQR K1"
        raise ScenarioError(
            f"{src}: {where}: expected {what}, got {type(exc).__name__}: "
            f"{_clip(' '.join(str(exc).split()), 120)} (agent {aid})"
        ) from None


def _sample_interval(
    params: Params, init_range: tuple[float, float], agents: Sequence[AgentSpec], src: str
) -> tuple[float, float]:
    """The audit interval without y* (not known before the costs are accepted)."""
    if params.audit_interval is not None:
        return params.audit_interval
    mags = [abs(init_range[0]), abs(init_range[1])]
    for a in agents:
        mags += [abs(a.z0), abs(float(a.plant.C @ a.x0))]
    r = 10.0 + max(mags)
    if not math.isfinite(2.0 * r):
        raise _error(
            src, "initial", "|initial range|, |z0_i|, |y_i(0)| = |C x0| below 8e307", max(mags)
        )
    return -r, r


def _check_cost(cost: Cost, grid: np.ndarray, src: str, field: str) -> np.ndarray:
    """Reject a cost that is not real, finite, twice differentiable and convex on ``grid``.

    Returns f'' on the grid.
    """
    text = _clip(cost.text, 60)
    named = (("f'", cost.grad_expr), ("f''", cost.hess_expr))  # parse_cost: real and finite
    for name, e in named:
        if e.has(*_KINKS):
            raise _error(
                src,
                field,
                "a twice-differentiable cost (no kink: sympy turns abs at 0 into sign/DiracDelta)",
                _Shown(f"{text!r}, whose {name} = {_clip(str(e))}"),
            )
    span = f"the sample interval [{grid[0]:.6g}, {grid[-1]:.6g}]"
    try:
        with np.errstate(all="ignore"):
            fns = {"f": cost.f_np, "f'": cost.grad_np, "f''": cost.hess_np}
            values = {name: fn(grid) for name, fn in fns.items()}
    except (ArithmeticError, ValueError, TypeError) as exc:
        raise _error(
            src, field, f"a cost that evaluates to numbers on {span}", _Shown(f"{text!r} ({exc})")
        ) from None
    for name, v in values.items():
        bad = ~np.isfinite(v)
        if bad.any():
            k = int(np.argmax(bad))
            raise _error(
                src,
                field,
                f"f, f', f'' finite on {span}",
                _Shown(f"{text!r} with {name}({grid[k]:.6g}) = {v[k]}"),
            )
    hess = values["f''"]
    k = int(np.argmin(hess))
    if hess[k] < -CONVEXITY_TOL * max(1.0, float(np.max(np.abs(hess)))):
        raise _error(
            src,
            field,
            f"a convex cost (f'' >= 0 on {span})",
            _Shown(f"{text!r} with f''({grid[k]:.6g}) = {hess[k]:.6g}"),
        )
    return hess


def scenario_from_dict(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario mapping and resolve gains, costs, graph and draws.

    Raises ``EtocError`` (``ScenarioError``, ``ModelError`` or ``GraphError``) naming the
    source and the field for any malformed input, never another exception.
    """
    src = source
    if data is None:
        raise _error(src, "<top level>", "a mapping", _Shown("an empty document"))
    if not isinstance(data, dict):
        raise _error(src, "<top level>", "a mapping", type(data).__name__)
    _check_keys(data, _TOP_KEYS, ("agents", "graph", "params"), src, "<top level>")
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise _error(src, key, "a string", data[key])
    params = _params(data["params"], src)
    seed, init_range = _initial(data.get("initial"), src)
    raw_agents = data["agents"]
    if not isinstance(raw_agents, list) or not raw_agents:
        raise _error(src, "agents", "a non-empty list", raw_agents)
    rng = np.random.default_rng(seed)
    lo, hi = init_range
    agents: list[AgentSpec] = []
    fields: dict[int, str] = {}
    for k, ra in enumerate(raw_agents):
        where = f"agents[{k}]"
        if not isinstance(ra, dict):
            raise _error(src, where, "a mapping", ra)
        _check_keys(ra, _AGENT_KEYS, ("id", "A", "B", "C", "cost"), src, where)
        aid = _agent_id(ra["id"], src, f"{where}.id")
        if aid in fields:
            raise _error(src, f"{where}.id", f"a unique id (also {fields[aid]}.id)", aid)
        fields[aid] = where
        a = _matrix(ra["A"], src, f"{where}.A")
        n = a.shape[0]
        b = _vector(ra["B"], n, src, f"{where}.B")
        c = _vector(ra["C"], n, src, f"{where}.C")
        cost = parse_cost(ra["cost"], f"{src}: {where}.cost")
        k1 = _vector(ra["K1"], n, src, f"{where}.K1") if ra.get("K1") is not None else None
        plant = Plant(a, b, c)
        gains = _gains(plant, k1, src, where, aid)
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
        link = _plant_link(ra.get("plant"), src, f"{where}.plant", aid, n)
        agents.append(AgentSpec(aid, plant, gains, cost, x0, z0, v0, link))
    s_lo, s_hi = _sample_interval(params, init_range, agents, src)
    grid = np.linspace(s_lo, s_hi, COST_SAMPLES)
    hess_sum = sum(_check_cost(s.cost, grid, src, f"{fields[s.id]}.cost") for s in agents)
    if not np.max(hess_sum) > 0:
        raise _error(
            src,
            "agents[*].cost",
            f"a strictly convex sum of costs (sum f'' > 0 on [{s_lo:.6g}, {s_hi:.6g}])",
            _Shown("sum f'' = 0 there (all costs affine)"),
        )
    agents.sort(key=lambda s: s.id)
    _check_plant_topics(agents, fields, src)
    ids = [s.id for s in agents]
    edges = _edges(data["graph"], src, ids)
    try:
        graph = Graph.from_edges(ids, edges)
    except GraphError as exc:  # not expected after _edges; still name the file
        raise GraphError(f"{src}: {exc}") from None
    with np.errstate(over="ignore"):
        degrees = np.concatenate([graph.W.sum(axis=0), graph.W.sum(axis=1)])
    if not np.isfinite(degrees).all():
        raise _error(src, "graph.edges", "weights with finite in- and out-degrees", "inf")
    check_assumption2(graph, f"{src}: graph")
    name = data.get("name", Path(source).stem if source != "<scenario>" else "scenario")
    ystar = _y_star(agents, src)
    return Scenario(name, src, tuple(agents), graph, params, seed, init_range, ystar)


def _y_star(agents: Sequence[AgentSpec], src: str) -> float:
    try:
        with np.errstate(all="ignore"):
            ystar = y_star([s.cost for s in agents])
    except ScenarioError as exc:
        raise ScenarioError(f"{src}: {exc}") from None
    except (ArithmeticError, ValueError, TypeError) as exc:
        raise _error(
            src,
            "agents[*].cost",
            "sum f_i' with a root (y*)",
            _Shown(f"{type(exc).__name__}: {exc}"),
        ) from None
    if not math.isfinite(ystar):
        raise _error(src, "agents[*].cost", "a finite minimiser y* of sum f_i", ystar)
    return ystar


def read_scenario_data(path: str | Path) -> Any:
    """The parsed YAML of a scenario file, checked as ``load_scenario`` checks it, unvalidated."""
    return _read_yaml(Path(path))


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file; every error is an ``EtocError`` naming the file."""
    p = Path(path)
    return scenario_from_dict(_read_yaml(p), str(p))


def with_initial_draw(data: dict, seed: int) -> dict:
    """A copy of scenario ``data`` whose initial values are all drawn with ``seed``.

    Explicit ``x0``/``z0``/``v0`` are dropped, so every agent's values come from
    ``initial.range`` (same plants, costs, graph, parameters).
    """
    agents = [{k: v for k, v in a.items() if k not in ("x0", "z0", "v0")} for a in data["agents"]]
    return {**data, "agents": agents, "initial": {**data.get("initial", {}), "seed": int(seed)}}
