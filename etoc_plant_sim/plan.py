"""The resolved run: what every agent needs, as numbers and checked expression text.

A scenario is resolved once (LQR gains, regulator equations, ZOH matrices, cost checks:
sympy, scipy, networkx) by :func:`plan_from_scenario`, in the supervisor.
The result is a :class:`RunPlan`, JSON on the wire, from which :func:`make_step` builds
an agent's :class:`~etoc_plant_sim.step.AgentStep` with the very same arrays and the
gradient as :mod:`etoc_plant_sim.expr` closures. An agent process therefore imports only
numpy, and a lockstep run still equals the twin event for event.

Floats travel as JSON numbers written with ``repr``, which read back bit for bit; arrays
keep their shapes (a 1 x n ``C`` stays 1 x n, so ``C @ x`` takes the same numpy path).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from .errors import ScenarioError
from .expr import compile_expression
from .external import PLANT_MODES, PlantLink
from .step import AgentStep

__all__ = ["FORMAT", "AgentPlan", "PlanParams", "RunPlan", "make_step", "plan_from_scenario"]

FORMAT = "etoc-plan/1"


@dataclass(frozen=True)
class PlanParams:
    """The scenario parameters ``AgentStep`` and the supervisor read (same names as Params)."""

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
    n_ticks: int
    comm_mode: str
    control_mode: str


@dataclass(frozen=True)
class AgentPlan:
    """One agent, resolved: ZOH ``(ad, bd)`` at the run's h, ``c``, gains, gradient text."""

    id: int
    ad: list
    bd: list
    c: list
    k1: list
    k2: float
    grad: str
    x0: list
    z0: float
    v0: float
    in_weights: dict[int, float]
    # The continuous model and the plant's link (an external plant: etoc-plant integrates
    # a, b; the agent checks its samples with them). Empty in plans made before them.
    a: list = field(default_factory=list)
    b: list = field(default_factory=list)
    plant: dict = field(default_factory=dict)
    # A quadratic cost's (q2, q1) of f = q2 s^2 + q1 s + q0 (step.py: the exact z update);
    # empty for other costs, and in plans made before it.
    quadratic: list = field(default_factory=list)

    @property
    def link(self) -> PlantLink:
        return PlantLink.from_dict(self.plant)


@dataclass(frozen=True)
class RunPlan:
    scenario: str
    y_star: float
    params: PlanParams
    agents: tuple[AgentPlan, ...]
    format: str = FORMAT

    @property
    def ids(self) -> list[int]:
        return [a.id for a in self.agents]

    @property
    def external_ids(self) -> list[int]:
        """The agents whose plant is outside them (on topics)."""
        return [a.id for a in self.agents if a.link.external]

    def agent(self, agent_id: int) -> AgentPlan:
        for a in self.agents:
            if a.id == agent_id:
                return a
        raise ScenarioError(f"plan of {self.scenario}: agents: no agent with id {agent_id}")

    def to_json(self) -> str:
        data = asdict(self)
        for a in data["agents"]:  # JSON keys are strings; keep the order of the weights
            a["in_weights"] = [[j, w] for j, w in a["in_weights"].items()]
        return json.dumps(data, allow_nan=False, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str, source: str = "plan") -> RunPlan:
        """Parse and check a plan; ``ScenarioError`` naming the field that is wrong."""
        where = "params"
        try:
            data = json.loads(text)
            if data.get("format") != FORMAT:
                raise ScenarioError(
                    f"{source}: format: expected {FORMAT!r}, got {data.get('format')!r}"
                )
            params = PlanParams(**{f.name: data["params"][f.name] for f in fields(PlanParams)})
            agents = []
            for n, a in enumerate(data["agents"]):
                where = f"agents[{n}]"
                a = dict(a)
                a["in_weights"] = {int(j): float(w) for j, w in a["in_weights"]}
                agent = AgentPlan(**a)
                agents.append(agent)
                compile_expression(a["grad"])  # reject a bad gradient before anything runs
                q = agent.quadratic
                if q and not (len(q) == 2 and all(math.isfinite(float(c)) for c in q)):
                    raise ValueError(f"quadratic: expected [q2, q1] (finite), got {q!r}")
                where = f"agents[{n}].plant"
                if agent.link.mode not in PLANT_MODES:
                    raise ValueError(f"mode {agent.link.mode!r}")
                if agent.link.external and not (agent.a and agent.b):
                    raise ValueError("an external plant without its model a, b")
            plan = cls(
                scenario=str(data["scenario"]),
                y_star=float(data["y_star"]),
                params=params,
                agents=tuple(agents),
            )
        except ScenarioError:
            raise
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ScenarioError(
                f"{source}: {where}: not a valid plan ({type(exc).__name__}: {exc})"
            ) from None
        return plan


class _Plant:
    def __init__(self, ad: np.ndarray, bd: np.ndarray, c: np.ndarray) -> None:
        self._zoh, self.C = (ad, bd), c

    def discretise(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        return self._zoh


class _Gains:
    def __init__(self, k1: np.ndarray, k2: float) -> None:
        self.K1, self.K2 = k1, k2


class _Cost:
    def __init__(self, text: str, quadratic: list) -> None:
        self.grad = compile_expression(text)
        self.quadratic = (float(quadratic[0]), float(quadratic[1])) if quadratic else None


class _Agent:
    """What ``AgentStep`` reads of an ``AgentSpec``, made from an ``AgentPlan``."""

    def __init__(self, a: AgentPlan) -> None:
        arr = np.array
        self.id = a.id
        self.plant = _Plant(arr(a.ad, dtype=float), arr(a.bd, dtype=float), arr(a.c, dtype=float))
        self.gains = _Gains(arr(a.k1, dtype=float), float(a.k2))
        self.cost = _Cost(a.grad, a.quadratic)
        self.x0 = arr(a.x0, dtype=float)
        self.z0, self.v0 = float(a.z0), float(a.v0)


def make_step(plan: RunPlan, agent_id: int) -> AgentStep:
    """Agent ``agent_id``'s step, bit for bit the one the twin builds from the scenario."""
    a = plan.agent(agent_id)
    return AgentStep(_Agent(a), plan.params, a.in_weights)


def _grad_text(cost: Any) -> str:
    """The source text lambdify generates for the cost's gradient (the twin's ``grad``)."""
    import inspect

    import sympy

    from .cost import _MATH_EXTRAS, S

    source = inspect.getsource(sympy.lambdify(S, cost.grad_expr, modules=[_MATH_EXTRAS, "math"]))
    body = source.strip().splitlines()
    if len(body) != 2 or not body[1].strip().startswith("return "):
        raise ScenarioError(f"cost {cost.text!r}: gradient code is not a single expression")
    return body[1].strip()[len("return ") :]


def _check_grad(text: str, cost: Any, samples: np.ndarray) -> None:
    grad = compile_expression(text)
    for s in map(float, samples):
        ours, theirs = grad(s), cost.grad(s)
        if ours != theirs and not (ours != ours and theirs != theirs):  # nan == nan here
            raise ScenarioError(
                f"cost {cost.text!r}: the plan's gradient gives {ours!r} at s = {s!r}, "
                f"the scenario's {theirs!r}"
            )


def plan_from_scenario(scenario: Any) -> RunPlan:
    """Resolve a loaded :class:`~etoc_plant_sim.scenario.Scenario` into a plan."""
    p = scenario.params
    params = PlanParams(**{f.name: getattr(p, f.name) for f in fields(PlanParams)})
    lo, hi = scenario.init_range
    samples = np.concatenate([np.linspace(lo, hi, 41), [0.0, scenario.y_star]])
    agents = []
    for spec in scenario.agents:
        ad, bd = spec.plant.discretise(p.h)
        text = _grad_text(spec.cost)
        _check_grad(text, spec.cost, samples)
        agents.append(
            AgentPlan(
                id=spec.id,
                ad=np.asarray(ad).tolist(),
                bd=np.asarray(bd).tolist(),
                c=np.asarray(spec.plant.C).tolist(),
                k1=np.asarray(spec.gains.K1).tolist(),
                k2=float(spec.gains.K2),
                grad=text,
                x0=np.asarray(spec.x0).tolist(),
                z0=float(spec.z0),
                v0=float(spec.v0),
                in_weights={int(j): float(w) for j, w in scenario.in_weights(spec.id).items()},
                a=np.asarray(spec.plant.A).tolist(),
                b=np.asarray(spec.plant.B).reshape(-1).tolist(),
                plant=spec.link.to_dict() if spec.link.external else {},
                quadratic=list(spec.cost.quadratic or ()),
            )
        )
    return RunPlan(
        scenario=scenario.name, y_star=float(scenario.y_star), params=params, agents=tuple(agents)
    )
