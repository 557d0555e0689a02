"""The per-agent step: one tick of plant (exact ZOH), generator (held broadcasts), triggers.

This is the single implementation shared by the in-process twin and the ROS agent node,
so both produce the same floating-point operations in the same order
(docs/design.md#what-lockstep-guarantees).

The formulas of one tick live here once, and the stacked step (``stack.py``: the vectorised
twin's and a realtime agent process's) calls the same functions on arrays of agents:
``plant_step``, ``generator_update``, ``integrate_z`` (per agent), ``comm_error``,
``control_error``, ``threshold``, ``fires`` and ``control_law``'s two terms. They are
written with numpy ufuncs and operators (``np.matvec``, ``np.vecdot``: numpy >= 2.2), so
the same call works on one agent's floats and on a stack of agents, with the same result
bit for bit (``tests/test_step.py`` checks it).

Imports at module load: math, typing, dataclasses, numpy and ``.errors`` only (agent
processes import this module and must not pay for sympy or scipy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .errors import StepError

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from .scenario import AgentSpec, Params

__all__ = [
    "NOISE_FLOOR",
    "Z_ATOL",
    "Z_RTOL",
    "AgentStep",
    "StepOutput",
    "comm_error",
    "comm_scale",
    "control_error",
    "control_law",
    "fires",
    "floored",
    "generator_update",
    "in_neighbour_list",
    "integrate_z",
    "linear_z_terms",
    "plant_step",
    "threshold",
]

Z_RTOL = 1e-10  # tolerance of the scalar z ODE over each tick (local, per DP5 step)
Z_ATOL = 1e-10
# Departure from the paper (docs/tuning.md): no trigger threshold falls below
# NOISE_FLOOR * (1 + |scale|), scale the size of the value the trigger watches (|z|, |v| or
# |u|). With c0 = 0 the paper's thresholds c1 exp(-gamma t) reach the z solver's local
# tolerance (1e-10) and then rounding (1e-16), and from there on numerical noise fires
# events. Ten times the z solver's tolerance keeps every event a change of the state.
NOISE_FLOOR = 10 * max(Z_RTOL, Z_ATOL)

# Dormand-Prince 5(4) tableau.
_A21 = 1 / 5
_A31, _A32 = 3 / 40, 9 / 40
_A41, _A42, _A43 = 44 / 45, -56 / 15, 32 / 9
_A51, _A52, _A53, _A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
_A61, _A62, _A63, _A64, _A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
_B1, _B3, _B4, _B5, _B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
_E1, _E3, _E4, _E5, _E6, _E7 = (
    71 / 57600,
    -71 / 16695,
    71 / 1920,
    -17253 / 339200,
    22 / 525,
    -1 / 40,
)


def integrate_z(
    grad: Callable[[float], float],
    alpha: float,
    drive: float,
    z: float,
    h: float,
    dt: float,
    rtol: float = Z_RTOL,
    atol: float = Z_ATOL,
) -> tuple[float, float]:
    """Integrate ``z' = -alpha grad(z) + drive`` over ``[0, h]`` by adaptive Dormand-Prince.

    Plain Python floats, so the result is bit-identical wherever the same step runs.
    ``dt`` is the first trial step; returns ``(z(h), next trial step)``.
    """

    def rhs(s: float) -> float:
        return -alpha * grad(s) + drive

    done = 0.0
    dt = min(dt, h)
    k1 = rhs(z)
    proposal = dt
    n_rejects = 0
    while done < h:
        step = min(dt, h - done)
        k2 = rhs(z + step * (_A21 * k1))
        k3 = rhs(z + step * (_A31 * k1 + _A32 * k2))
        k4 = rhs(z + step * (_A41 * k1 + _A42 * k2 + _A43 * k3))
        k5 = rhs(z + step * (_A51 * k1 + _A52 * k2 + _A53 * k3 + _A54 * k4))
        k6 = rhs(z + step * (_A61 * k1 + _A62 * k2 + _A63 * k3 + _A64 * k4 + _A65 * k5))
        z_new = z + step * (_B1 * k1 + _B3 * k3 + _B4 * k4 + _B5 * k5 + _B6 * k6)
        k7 = rhs(z_new)
        err_abs = abs(step * (_E1 * k1 + _E3 * k3 + _E4 * k4 + _E5 * k5 + _E6 * k6 + _E7 * k7))
        scale = atol + rtol * max(abs(z), abs(z_new))
        err = err_abs / scale
        if not math.isfinite(err):
            err = 1e10
        if err <= 1.0:
            z, k1 = z_new, k7
            done = h if h - (done + step) <= 1e-12 * h else done + step
            factor = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err**-0.2))
            proposal = step * factor
            dt = proposal
            n_rejects = 0
        else:
            n_rejects += 1
            if n_rejects > 200 or step < 1e-14 * h:
                raise StepError(f"z ODE: step size underflow at z = {z!r} (h = {h})")
            dt = step * max(0.1, 0.9 * err**-0.2)
    return z, max(proposal, 1e-12 * h)


def linear_z_terms(alpha, slope, offset, h: float):
    """A quadratic cost (``f' = slope s + offset``): ``z' = -alpha f'(z) + drive`` is linear,
    and over a tick exactly ``z+ = decay z + phi (drive - alpha offset)``. Returns
    ``(decay, phi, alpha offset)`` (floats, or arrays of lanes); ``expm1`` keeps ``phi``
    exact as ``alpha slope h`` goes to 0, where it tends to ``h``."""
    rate = alpha * slope
    decay = np.exp(-rate * h)
    phi = np.where(rate != 0, -np.expm1(-rate * h) / np.where(rate != 0, rate, 1.0), h)
    return decay, phi, alpha * offset


def threshold(c0: float, c1: float, gamma: float, t: float) -> float:
    """Trigger threshold ``c0 + c1 exp(-gamma t)`` at the tick time ``t``."""
    return c0 + c1 * math.exp(-gamma * t)


def floored(thr, scale):
    """``max(thr, NOISE_FLOOR (1 + scale))``: the threshold in effect (floats or arrays).

    ``scale`` is ``|z| + |v|`` for the communication trigger and ``|u_new|`` for the
    control trigger, so the floor is relative for large states and absolute near zero.
    """
    return np.maximum(thr, NOISE_FLOOR * (1.0 + scale))


def comm_scale(z, v):
    """Size of the state the communication trigger watches: ``|z| + |v|``."""
    return abs(z) + abs(v)


def comm_error(z, v, zt, vt):
    """Communication trigger error ``||(z - ~z, v - ~v)||`` (floats, or arrays of agents)."""
    return np.hypot(z - zt, v - vt)


def control_error(u, u_new):
    """Control trigger error ``|u - (K1 x + K2 z)|``, with ``u_new`` from ``control_law``."""
    return abs(u - u_new)


def fires(error, thr, periodic: bool):
    """Trigger test: ``error >= thr``, or always in periodic mode (bool, or array of bool)."""
    return (error >= thr) | periodic


def control_law(k1, x, k2, z):
    """``u = K1 x + K2 z``: one agent (``x`` of shape (m,)), or rows of zero-padded agents."""
    return np.vecdot(k1, x) + k2 * z


def plant_step(ad, bd, x, u):
    """Exact zero-order hold over one tick: ``x+ = Ad x + Bd u``.

    One agent: ``ad`` (m, m), ``x`` and ``bd`` (m,), ``u`` a float. A stack of agents:
    ``ad`` (n, m, m), ``x`` and ``bd`` (n, m), ``u`` a column (n, 1).
    """
    return np.matvec(ad, x) + bd * u


def generator_update(beta: float, alpha_beta: float, h: float, v, cz, cv):
    """Generator terms of one tick from the held-broadcast sums ``cz, cv``.

    ``cz = sum_j a_ij (~z_i - ~z_j)``, ``cv`` likewise for ``v``. Returns the drive of
    ``z' = -alpha f'(z) + drive`` and ``v`` at the end of the tick (``v`` is affine in t).
    """
    return -beta * cz - cv, v + h * (alpha_beta * cz)


def in_neighbour_list(in_weights: Mapping[int, float]) -> tuple[tuple[int, float], ...]:
    """``((j, a_ij), ...)`` in ascending ``j``: the order the coupling sums are added in."""
    return tuple(sorted((int(j), float(w)) for j, w in in_weights.items()))


@dataclass(frozen=True)
class StepOutput:
    """What one agent reports after a tick (or after ``start``)."""

    tick: int
    t: float
    x: np.ndarray
    y: float
    z: float
    v: float
    u: float
    broadcast: bool
    seq: int
    control: bool
    comm_error: float
    comm_threshold: float
    control_error: float
    control_threshold: float


class AgentStep:
    """Running state of one agent; ``start()`` then ``advance(k, ...)`` for k = 0, 1, ...

    Parameters
    ----------
    agent : AgentSpec
        Resolved scenario agent (plant, gains, cost, initial state).
    params : Params
        Scenario parameters (alpha, beta, triggers, h, modes).
    in_weights : Mapping[int, float]
        ``{j: a_ij}`` of the in-neighbours of this agent.
    """

    def __init__(self, agent: AgentSpec, params: Params, in_weights: Mapping[int, float]):
        self.agent = agent
        self.params = params
        self.id = agent.id
        self._nbrs = in_neighbour_list(in_weights)
        self._nbr_set = frozenset(j for j, _ in self._nbrs)
        self._ad, self._bd = agent.plant.discretise(params.h)
        self._c = agent.plant.C
        self._k1 = agent.gains.K1
        self._k2 = agent.gains.K2
        self._grad = agent.cost.grad
        self._ab = params.alpha * params.beta
        self._comm_periodic = params.comm_mode == "periodic"
        self._control_periodic = params.control_mode == "periodic"
        self.x = np.array(agent.x0, dtype=float)
        self.z = float(agent.z0)
        self.v = float(agent.v0)
        self.u = 0.0
        self._zt = self.z
        self._vt = self.v
        self.seq = 0
        self.tick = -1
        self._dt = params.h
        # A quadratic cost: the exact update (3 float operations), not Dormand-Prince (7
        # gradient evaluations and more per tick). The twin and the agents both come here.
        quadratic = getattr(agent.cost, "quadratic", None)
        self._linear_z: tuple[float, float, float] | None = None
        if quadratic is not None:
            terms = linear_z_terms(params.alpha, 2.0 * quadratic[0], quadratic[1], params.h)
            self._linear_z = (float(terms[0]), float(terms[1]), float(terms[2]))

    @property
    def in_neighbours(self) -> tuple[int, ...]:
        """In-neighbour ids, ascending."""
        return tuple(j for j, _ in self._nbrs)

    @property
    def broadcast_value(self) -> tuple[float, float]:
        """``(~z_i, ~v_i)``: this agent's latest broadcast, in effect for its receivers."""
        return self._zt, self._vt

    def _output(
        self,
        t: float,
        fired: tuple[bool, bool],
        errs: tuple[float, ...],
        x: np.ndarray | None = None,
        y: float | None = None,
    ) -> StepOutput:
        """The output of the state now; ``x`` and ``y`` as a stack (stack.py) made them."""
        # Filled through the instance dict: a frozen dataclass's __init__ sets each field
        # with object.__setattr__, which is a sixth of the whole tick's cost.
        out = object.__new__(StepOutput)
        vars(out).update(
            tick=self.tick,
            t=t,
            x=self.x.copy() if x is None else x,
            y=float(self._c @ self.x) if y is None else y,
            z=self.z,
            v=self.v,
            u=self.u,
            broadcast=fired[0],
            seq=self.seq,
            control=fired[1],
            comm_error=errs[0],
            comm_threshold=errs[1],
            control_error=errs[2],
            control_threshold=errs[3],
        )
        return out

    def start(self) -> StepOutput:
        """t = 0: broadcast (seq 1) and first control ``u = K1 x0 + K2 z0``; errors are 0."""
        if self.tick != -1:
            raise StepError(f"agent {self.id}: start() called twice")
        p = self.params
        self.tick = 0
        self._zt, self._vt = self.z, self.v
        self.seq = 1
        self.u = float(control_law(self._k1, self.x, self._k2, self.z))
        return self._output(
            0.0,
            (True, True),
            (
                0.0,
                float(
                    floored(
                        threshold(p.c0_comm, p.c1_comm, p.gamma_comm, 0.0),
                        comm_scale(self.z, self.v),
                    )
                ),
                0.0,
                float(floored(threshold(p.c0, p.c1, p.gamma, 0.0), abs(self.u))),
            ),
        )

    def advance(
        self,
        k: int,
        neighbours: Mapping[int, tuple[float, float]],
        x_measured: np.ndarray | None = None,
    ) -> StepOutput:
        """Integrate over ``[t_k, t_k+1]`` with held broadcasts, then check both triggers.

        ``neighbours`` maps every in-neighbour j (exactly those) to its broadcast in effect
        on ``[t_k, t_k+1)``. ``x_measured``: an external plant's newest sample, taken as
        ``x(t_k+1)`` instead of the model's. Returns the output for tick ``k + 1``.
        """
        if k != self.tick:
            raise StepError(f"agent {self.id}: advance({k}) but the agent is at tick {self.tick}")
        if neighbours.keys() != self._nbr_set:
            raise StepError(
                f"agent {self.id}: expected broadcasts from in-neighbours "
                f"{sorted(self._nbr_set)}, got {sorted(neighbours)}"
            )
        p = self.params
        zt, vt = self._zt, self._vt
        cz = 0.0
        cv = 0.0
        for j, a in self._nbrs:
            zj, vj = neighbours[j]
            cz += a * (zt - zj)
            cv += a * (vt - vj)
        drive, v_next = generator_update(p.beta, self._ab, p.h, self.v, cz, cv)
        if x_measured is None:
            self.x = plant_step(self._ad, self._bd, self.x, self.u)
        else:
            self.x = x_measured
        if self._linear_z is not None:
            decay, phi, alpha_offset = self._linear_z
            self.z = decay * self.z + phi * (drive - alpha_offset)
        else:
            self.z, self._dt = integrate_z(self._grad, p.alpha, drive, self.z, p.h, self._dt)
        self.v = v_next
        self.tick = k + 1
        t = self.tick * p.h
        comm_err = float(comm_error(self.z, self.v, zt, vt))
        comm_thr = float(
            floored(threshold(p.c0_comm, p.c1_comm, p.gamma_comm, t), comm_scale(self.z, self.v))
        )
        broadcast = bool(fires(comm_err, comm_thr, self._comm_periodic))
        if broadcast:
            self._zt, self._vt = self.z, self.v
            self.seq += 1
        u_new = float(control_law(self._k1, self.x, self._k2, self.z))
        ctrl_err = control_error(self.u, u_new)
        ctrl_thr = float(floored(threshold(p.c0, p.c1, p.gamma, t), abs(u_new)))
        control = bool(fires(ctrl_err, ctrl_thr, self._control_periodic))
        if control:
            self.u = u_new
        return self._output(t, (broadcast, control), (comm_err, comm_thr, ctrl_err, ctrl_thr))
