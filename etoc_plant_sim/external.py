"""A plant outside the agent: its link settings, the JointState mapping, exact ZOH in any
interval, and the model check of measured samples. ROS-free, numpy only.

The agent node, the recorder and the stand-in ``etoc-plant`` all use this module, so the
mapping from a ``sensor_msgs/JointState`` to the state ``x`` exists once
(docs/scenario-format.md#external-plants):

- ``len(joints) == n`` (any order n): ``x[k]`` is the ``position`` of joint ``joints[k]``;
- ``n == 2`` and one joint: ``x = (position, velocity)`` of that joint, as a motor
  driver reports it.

Joints are found by name, so a topic that carries other joints too (ros2_control's one
``/joint_states``) serves several agents. The input goes out as a
``std_msgs/Float64MultiArray`` with ``data = [u]``, what a forward command controller takes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "NOT_MINE",
    "PLANT_MODES",
    "SENSOR_TIMEOUT_S",
    "PlantLink",
    "PlantModel",
    "ResidualCheck",
    "command_topic",
    "default_joints",
    "joints_from_state",
    "plant_node_name",
    "sensor_topic",
    "state_from_joints",
    "zoh",
]

PLANT_MODES = ("internal", "external")
# A sensor silent this long (wall seconds) ends the run, named (the scenario may say more).
# At the stand-in's 100 Hz that is 50 missed samples; a driver that stalls for half a
# second has stopped closing the loop at the run's h = 10 ms.
SENSOR_TIMEOUT_S = 0.5
# The reason a JointState holds none of an agent's joints (on a shared topic, not a fault).
NOT_MINE = "none of its joints"
# The residual bound, in the state's units (infinity norm): see docs/scenario-format.md.
RESIDUAL_BOUND = 0.05


def sensor_topic(agent_id: int) -> str:
    """etoc's default per-agent sensor topic (ros2_control would use one /joint_states)."""
    return f"/etoc/agent_{agent_id}/plant/joint_states"


def command_topic(agent_id: int) -> str:
    """etoc's default per-agent actuator topic (a forward command controller's commands)."""
    return f"/etoc/agent_{agent_id}/plant/commands"


def plant_node_name(agent_id: int) -> str:
    """The stand-in's node name: the publisher the graph check expects on the sensor topic."""
    return f"etoc_plant_{agent_id}"


def default_joints(agent_id: int, order: int) -> tuple[str, ...]:
    """One joint (position, velocity) for a second-order plant, else one joint per state."""
    if order == 2:
        return (f"agent_{agent_id}",)
    return tuple(f"agent_{agent_id}/x{k}" for k in range(order))


@dataclass(frozen=True)
class PlantLink:
    """Where an agent's plant is: internal (the step integrates it) or external (topics)."""

    mode: str = "internal"
    state_topic: str = ""
    command_topic: str = ""
    joints: tuple[str, ...] = ()
    publisher: str = ""  # the node expected to publish on state_topic (the graph check)
    sensor_timeout: float = SENSOR_TIMEOUT_S
    residual_bound: float = RESIDUAL_BOUND

    @property
    def external(self) -> bool:
        return self.mode == "external"

    @classmethod
    def default_external(cls, agent_id: int, order: int) -> PlantLink:
        return cls(
            "external",
            sensor_topic(agent_id),
            command_topic(agent_id),
            default_joints(agent_id, order),
            plant_node_name(agent_id),
        )

    def to_dict(self) -> dict:
        return {
            "mode": self.mode,
            "state_topic": self.state_topic,
            "command_topic": self.command_topic,
            "joints": list(self.joints),
            "publisher": self.publisher,
            "sensor_timeout": self.sensor_timeout,
            "residual_bound": self.residual_bound,
        }

    @classmethod
    def from_dict(cls, data: dict | None) -> PlantLink:
        if not data:
            return cls()
        d = dict(data)
        d["joints"] = tuple(str(j) for j in d.get("joints", ()))
        return cls(**d)


def state_from_joints(
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    joints: Sequence[str],
    order: int,
) -> tuple[np.ndarray | None, str | None]:
    """``(x, None)`` from a JointState's fields, or ``(None, why)`` for a sample to reject."""
    if len(position) != len(names):
        return None, f"{len(names)} names but {len(position)} positions"
    index = {}
    for k, name in enumerate(names):
        index.setdefault(name, k)
    missing = [j for j in joints if j not in index]
    if len(missing) == len(joints):  # on a shared topic: another agent's message
        return None, f"{NOT_MINE}: no joint {missing[0]!r}"
    if missing:
        return None, f"no joint {missing[0]!r}"
    if len(joints) == order:
        values = [position[index[j]] for j in joints]
    elif order == 2 and len(joints) == 1:
        if len(velocity) != len(names):
            return None, f"{len(names)} names but {len(velocity)} velocities"
        k = index[joints[0]]
        values = [position[k], velocity[k]]
    else:  # refused when the scenario is read; kept for a hand-made plan
        return None, f"{len(joints)} joints do not map onto a state of order {order}"
    x = np.array(values, dtype=float)
    if not np.isfinite(x).all():
        return None, f"not finite: {[float(v) for v in x]}"
    return x, None


def joints_from_state(
    x: np.ndarray, joints: Sequence[str]
) -> tuple[list[str], list[float], list[float]]:
    """The JointState fields ``(name, position, velocity)`` of ``x``: the inverse of
    :func:`state_from_joints`, for a stand-in plant."""
    values = [float(v) for v in x]
    if len(joints) == len(values):
        return list(joints), values, []
    return list(joints), [values[0]], [values[1]]  # n = 2, one joint


def _expm(m: np.ndarray) -> np.ndarray:
    """``exp(m)`` by scaling and squaring a Taylor series (numpy only; agents have no scipy).

    Scaled to norm <= 1/2, 20 terms leave a truncation below 1e-19 relative (a sample
    interval's norm of about 0.05 needs 9: the terms below 1e-18 are left out); the squarings
    keep it near machine precision for the norms of one sample interval
    (``tests/unit/test_external.py`` compares with ``scipy.linalg.expm``)."""
    norm = float(np.abs(m).sum(axis=1).max()) if m.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    a = m / (2**squarings)
    term = np.eye(m.shape[0])
    total = term.copy()
    scaled, terms = norm / 2**squarings, 20
    while terms > 1 and scaled ** (terms - 1) / math.factorial(terms - 1) < 1e-18:
        terms -= 1  # the remaining terms are below rounding
    for k in range(1, terms + 1):
        term = term @ a / k
        total = total + term
    for _ in range(squarings):
        total = total @ total
    return total


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``x' = A x + B u`` over ``dt`` with ``u`` held (the exact ZOH)."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a * dt
    m[:n, n] = b.reshape(n) * dt
    e = _expm(m)
    return e[:n, :n], e[:n, n]


class PlantModel:
    """``x' = A x + B u`` advanced exactly between input changes (what ``etoc-plant`` runs)."""

    def __init__(self, a: np.ndarray, b: np.ndarray, x0: np.ndarray, t0: float) -> None:
        self.a = np.asarray(a, dtype=float)
        self.b = np.asarray(b, dtype=float).reshape(-1)
        self.x = np.asarray(x0, dtype=float).copy()
        self.t = t0
        self.u = 0.0

    def advance(self, t: float) -> np.ndarray:
        """The state at ``t`` (never backwards), the input held since the last change."""
        if t > self.t:
            ad, bd = zoh(self.a, self.b, t - self.t)
            self.x = ad @ self.x + bd * self.u
            self.t = t
        return self.x

    def command(self, t: float, u: float) -> None:
        """A new input from ``t`` on: integrate up to it with the old one first."""
        self.advance(t)
        self.u = float(u)


# More than this share of a plant's checked samples beyond its residual bound makes the
# run suspect. A lone late command (a loaded machine) puts a sample or two beyond it:
# 1-9 of 3000 in CI runs of the tuned example (0.3 % at most); a forged sensor in
# tests/ros/test_plants.py, 2.8 %.
RESIDUAL_SUSPECT_SHARE = 0.01


def residual_suspect(over_bound: int, samples: int) -> bool:
    """Whether a plant's residuals make its run suspect (counted either way)."""
    return over_bound > RESIDUAL_SUSPECT_SHARE * max(samples, 1)


@dataclass
class ResidualStats:
    samples: int = 0  # samples checked against the model
    over_bound: int = 0
    max: float = 0.0


class ResidualCheck:
    """Each sample against the model's prediction from the previous one and the inputs
    the agent sent in between (at the times it sent them): a sensor that lies, a plant
    that is not the model, or a forged publisher shows up as a large residual.

    The inputs reach the plant later than they were sent (the command's latency), so the
    residual is at least ``|B| |du| latency`` around a control event; the default bound
    leaves room for that (docs/scenario-format.md#external-plants)."""

    def __init__(self, a: np.ndarray, b: np.ndarray, bound: float) -> None:
        self.a = np.asarray(a, dtype=float)
        self.b = np.asarray(b, dtype=float).reshape(-1)
        self.bound = bound
        self.stats = ResidualStats()
        self._last: tuple[float, np.ndarray] | None = None
        self._u = 0.0  # the input in effect at the last sample
        self._inputs: list[tuple[float, float]] = []  # (time sent, u) since the last sample
        self._commanded = False

    def command(self, t: float, u: float) -> None:
        self._inputs.append((t, float(u)))

    def reset(self) -> None:
        """Forget the inputs (a respawned agent does not know the one the plant holds):
        samples are checked again from its first input on."""
        self._last, self._commanded = None, False

    def sample(self, t: float, x: np.ndarray) -> float:
        """The residual of sample ``(t, x)`` (nan for the first one), counted."""
        last, self._last = self._last, (t, x)
        inputs, self._inputs = self._inputs, []
        u_before = self._u
        for _, u in inputs:
            self._u = u
        if not self._commanded or last is None:
            # Until the agent's first input the plant's is not known (a stand-in holds
            # x(0)): the first sample after it is where the predictions start from.
            self._commanded = self._commanded or bool(inputs)
            return math.nan
        t_prev, x_prev = last
        pred, tt, u = x_prev, t_prev, u_before
        for t_cmd, u_new in inputs:
            if t_cmd > tt:
                ad, bd = zoh(self.a, self.b, min(t_cmd, t) - tt)
                pred, tt = ad @ pred + bd * u, min(t_cmd, t)
            u = u_new
        if t > tt:
            ad, bd = zoh(self.a, self.b, t - tt)
            pred = ad @ pred + bd * u
        residual = float(np.max(np.abs(x - pred)))
        s = self.stats
        s.samples += 1
        s.max = max(s.max, residual)
        if residual > self.bound:
            s.over_bound += 1
        return residual
