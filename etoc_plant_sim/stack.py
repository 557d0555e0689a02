"""Many agents' ticks as one stack: the vectorised twin's and an agent process's step.

A realtime agent process holds up to 32 agents, and they all fall due on the same tick.
Their scalar ``AgentStep.advance`` calls cost 36 us each there (a 16-agent process at
N = 64, CPU per call right after a wake); one tick of the whole stack runs the same
formulas of ``step.py`` once on arrays. The vectorised twin ticks its whole scenario the
same way (``stack_tick``), so the twin and the nodes share one stacked step.

``StepStack`` keeps each agent's ``AgentStep`` the one home of its state: it reads the
lanes' state, ticks them together and writes it back, so any agent can take a scalar
tick in between (a catch-up, a resume) and each lane is bit for bit its own scalar
advance (``tests/unit/test_stack.py``). Imports numpy and ``step`` only (agent processes).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .step import (
    AgentStep,
    StepOutput,
    comm_error,
    comm_scale,
    control_error,
    fires,
    floored,
    generator_update,
    integrate_z,
    plant_step,
    threshold,
)

__all__ = ["StackModel", "StackState", "StepStack", "TickFlags", "by_order", "stack_tick"]


def by_order(steps: Sequence[AgentStep]) -> list[tuple[int, ...]]:
    """The positions of ``steps`` grouped by plant order (each group ascending)."""
    groups: dict[int, list[int]] = {}
    for r, s in enumerate(steps):
        groups.setdefault(len(s.x), []).append(r)
    return [tuple(rows) for _, rows in sorted(groups.items())]


@dataclass(frozen=True, eq=False)
class StackModel:
    """The constants of a stack of agents.

    Everything but the plant works on all lanes at once. The plant's products (``Ad x``,
    ``K1 x``, ``C x``) work on one array per plant order (``by_order``), not on rows
    zero-padded to the largest order: numpy's ``vecdot`` and ``matvec`` add a row of 4 in
    another order than a row of 3, and a padded order-3 lane's u differed in the last bit
    from its scalar step's (tests/unit/test_stack.py). ``slots``: each lane's
    in-neighbours in ``in_neighbour_list`` order; ``weights`` (D, n) their weights by
    slot. Unused slots weigh 0 and add 0.0, so the coupling sums are each lane's own sums,
    term for term.
    """

    ids: tuple[int, ...]
    rows: tuple[np.ndarray, ...]  # the lanes of each plant order
    ad: tuple[np.ndarray, ...]  # per order: (g, m, m)
    bd: tuple[np.ndarray, ...]  # (g, m)
    cc: tuple[np.ndarray, ...]
    k1: tuple[np.ndarray, ...]
    k2: np.ndarray
    slots: tuple[tuple[int, ...], ...]  # per lane, its in-neighbours' ids in order
    weights: np.ndarray
    decay: np.ndarray  # the exact linear z update of quadratic lanes (others: 0)
    phi: np.ndarray
    alpha_offset: np.ndarray
    quadratic: bool  # any lane with the exact update
    ode_rows: tuple[int, ...]  # lanes whose z takes integrate_z
    ode_grads: tuple[Callable[[float], float], ...]
    beta: float
    alpha: float
    alpha_beta: float
    h: float
    comm: tuple[float, float, float]  # c0_comm, c1_comm, gamma_comm
    control: tuple[float, float, float]
    comm_periodic: bool
    control_periodic: bool

    @classmethod
    def from_steps(cls, steps: Sequence[AgentStep]) -> StackModel:
        """The stack of ``steps``' own constants (their discretisation, gains and z terms,
        so a lane computes from the same floats as its scalar step). One ``params``."""
        p = steps[0].params
        if any(s.params != p for s in steps):
            raise ValueError("a stack's agents share one set of parameters")
        n = len(steps)
        groups = by_order(steps)

        def per_order(name: str) -> tuple[np.ndarray, ...]:
            return tuple(
                np.array([getattr(steps[r], name) for r in g], dtype=float) for g in groups
            )

        d = max((len(s._nbrs) for s in steps), default=0)
        weights = np.zeros((d, n))
        for r, s in enumerate(steps):
            for slot, (_, a) in enumerate(s._nbrs):
                weights[slot, r] = a
        decay, phi, aoff = np.zeros(n), np.zeros(n), np.zeros(n)
        for r, s in enumerate(steps):
            if s._linear_z is not None:
                decay[r], phi[r], aoff[r] = s._linear_z
        ode = tuple(r for r, s in enumerate(steps) if s._linear_z is None)
        return cls(
            ids=tuple(s.id for s in steps),
            rows=tuple(np.array(g) for g in groups),
            ad=per_order("_ad"),
            bd=per_order("_bd"),
            cc=per_order("_c"),
            k1=per_order("_k1"),
            k2=np.array([float(s._k2) for s in steps]),
            slots=tuple(tuple(j for j, _ in s._nbrs) for s in steps),
            weights=weights,
            decay=decay,
            phi=phi,
            alpha_offset=aoff,
            quadratic=len(ode) < n,
            ode_rows=ode,
            ode_grads=tuple(steps[r]._grad for r in ode),
            beta=p.beta,
            alpha=p.alpha,
            alpha_beta=p.alpha * p.beta,
            h=p.h,
            comm=(p.c0_comm, p.c1_comm, p.gamma_comm),
            control=(p.c0, p.c1, p.gamma),
            comm_periodic=p.comm_mode == "periodic",
            control_periodic=p.control_mode == "periodic",
        )

    def y(self, x: Sequence[np.ndarray]) -> np.ndarray:
        """Every lane's output ``C x`` (n,), from the per-order ``x``."""
        y = np.empty(len(self.ids))
        for rows, cc, xo in zip(self.rows, self.cc, x, strict=True):
            y[rows] = np.vecdot(cc, xo)
        return y


@dataclass
class StackState:
    """The running state of a stack: x, one (g, m) array per plant order (the model's
    ``rows``); z, v, u and the broadcast ``(~z, ~v)`` in effect (n,); and each ODE lane's
    next trial step."""

    x: list[np.ndarray]
    z: np.ndarray
    v: np.ndarray
    u: np.ndarray
    zt: np.ndarray
    vt: np.ndarray
    ode_dt: list[float]


@dataclass(frozen=True)
class TickFlags:
    """What one stacked tick decided, per lane."""

    broadcast: np.ndarray
    control: np.ndarray
    comm_error: np.ndarray
    comm_threshold: np.ndarray
    control_error: np.ndarray
    control_threshold: np.ndarray


def stack_tick(m: StackModel, s: StackState, zj: np.ndarray, vj: np.ndarray, t: float) -> TickFlags:
    """Advance every lane over one tick ending at ``t``, with the in-neighbours' broadcasts
    ``zj, vj`` (D, n) by slot (unused slots: anything finite). Replaces the arrays of
    ``s`` (never writes into them: a lane's row handed out before stays as it was)."""
    w = m.weights
    cz = (w * (s.zt - zj)).sum(axis=0)  # slot by slot, in order: the scalar step's sum
    cv = (w * (s.vt - vj)).sum(axis=0)
    drive, v_next = generator_update(m.beta, m.alpha_beta, m.h, s.v, cz, cv)
    s.x = [
        plant_step(ad, bd, xo, s.u[rows, None])
        for rows, ad, bd, xo in zip(m.rows, m.ad, m.bd, s.x, strict=True)
    ]
    z_next = m.decay * s.z + m.phi * (drive - m.alpha_offset) if m.quadratic else s.z
    if m.ode_rows:
        z_in, d_in, z_out = s.z.tolist(), drive.tolist(), z_next.tolist()
        for q, r in enumerate(m.ode_rows):
            z_out[r], s.ode_dt[q] = integrate_z(
                m.ode_grads[q], m.alpha, d_in[r], z_in[r], m.h, s.ode_dt[q]
            )
        z_next = np.array(z_out)
    s.z, s.v = z_next, v_next
    comm_err = comm_error(s.z, s.v, s.zt, s.vt)
    comm_thr = floored(threshold(*m.comm, t), comm_scale(s.z, s.v))
    broadcast = fires(comm_err, comm_thr, m.comm_periodic)
    s.zt = np.where(broadcast, s.z, s.zt)
    s.vt = np.where(broadcast, s.v, s.vt)
    k1x = np.empty(len(m.ids))  # control_law's K1 x, per order; then + K2 z, as there
    for rows, k1, xo in zip(m.rows, m.k1, s.x, strict=True):
        k1x[rows] = np.vecdot(k1, xo)
    u_new = k1x + m.k2 * s.z
    ctrl_err = control_error(s.u, u_new)
    ctrl_thr = floored(threshold(*m.control, t), abs(u_new))
    control = fires(ctrl_err, ctrl_thr, m.control_periodic)
    s.u = np.where(control, u_new, s.u)
    return TickFlags(broadcast, control, comm_err, comm_thr, ctrl_err, ctrl_thr)


class StepStack:
    """``steps`` (all at the same tick whenever :meth:`advance` is called) as one stack."""

    def __init__(self, steps: Sequence[AgentStep]) -> None:
        self.steps = tuple(steps)
        self.model = StackModel.from_steps(self.steps)
        self._x_rows = [rows.tolist() for rows in self.model.rows]

    def advance(
        self, k: int, neighbours: Sequence[Mapping[int, tuple[float, float]]]
    ) -> list[StepOutput]:
        """Each lane's ``advance(k, neighbours[r])``, as one stacked tick."""
        m, steps = self.model, self.steps
        for s in steps:
            if s.tick != k:
                raise ValueError(f"agent {s.id}: at tick {s.tick}, the stack at {k}")
        zt = [s._zt for s in steps]
        vt = [s._vt for s in steps]
        state = StackState(
            [np.array([steps[r].x for r in rows], dtype=float) for rows in self._x_rows],
            np.array([s.z for s in steps]),
            np.array([s.v for s in steps]),
            np.array([s.u for s in steps]),
            np.array(zt),
            np.array(vt),
            [steps[r]._dt for r in m.ode_rows],
        )
        zj, vj = [], []  # by slot, then lane; an unused slot holds the lane's own
        for slot in range(m.weights.shape[0]):
            row = [
                neighbours[r][js[slot]] if slot < len(js) else (zt[r], vt[r])
                for r, js in enumerate(m.slots)
            ]
            zj.append([zv[0] for zv in row])
            vj.append([zv[1] for zv in row])
        t = (k + 1) * m.h
        shape = m.weights.shape  # (0, n) too: lanes without in-neighbours
        f = stack_tick(m, state, np.array(zj).reshape(shape), np.array(vj).reshape(shape), t)
        return self._write_back(state, f, t)

    def _write_back(self, st: StackState, f: TickFlags, t: float) -> list[StepOutput]:
        """The lanes' new state into their steps, and each lane's output."""
        m, steps = self.model, self.steps
        for q, r in enumerate(m.ode_rows):
            steps[r]._dt = st.ode_dt[q]
        xs: list = [None] * len(steps)
        for rows, xo in zip(self._x_rows, st.x, strict=True):
            for q, r in enumerate(rows):
                xs[r] = xo[q]
        cols = (
            xs,
            m.y(st.x).tolist(),  # the scalar C @ x, bit for bit (test_stack)
            st.z.tolist(),
            st.v.tolist(),
            st.u.tolist(),
            f.broadcast.tolist(),
            f.control.tolist(),
            f.comm_error.tolist(),
            f.comm_threshold.tolist(),
            f.control_error.tolist(),
            f.control_threshold.tolist(),
        )
        outs = []
        for s, (x, y, z, v, u, bc, ctl, ce, ct, ke, kt) in zip(
            steps, zip(*cols, strict=True), strict=True
        ):
            s.x, s.z, s.v, s.u, s.tick = x, z, v, u, s.tick + 1
            if bc:
                s._zt, s._vt = z, v
                s.seq += 1
            out = s._output(t, (bc, ctl), (ce, ct, ke, kt), x, y)
            outs.append(out)
        return outs
