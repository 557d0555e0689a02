"""In-process twin: all agents, same ticks, same order; plus a vectorised fast variant.

``run_twin`` is the oracle: it drives exactly the ``AgentStep`` the ROS node uses.
``run_twin_vectorised`` steps all agents at once with numpy, for sweeps and benchmarks,
through the same formula functions of ``step.py`` (plant, generator, triggers, control
law) on zero-padded arrays of agents, the same exact linear z update for every quadratic
cost (``linear_z_terms``, made per agent from the same floats), and the same
``integrate_z`` per agent (its own adaptive step) for every other cost; its coupling sums
add the same terms in the same order. So the vectorised run is the reference run, bit for
bit (``tests/unit/test_twin.py``).

Wall time (best of 3 to 5 on the shared 2-core machine, ``sample_every=0``,
``record_events=False``; "before" is the common-step vectorised solver this replaced):

    scenario                                reference twin   vectorised twin
    paper_example.yaml, h = 10 ms, 30 s     0.15 s           0.13 s  (before: 1.30 s)
    paper_example_theorem.yaml, h = 1 ms,   0.12 s           0.10 s  (before: 2.86 s)
      1 s simulated (stiff: alpha = 1000)

Every agent here but agent 1 has a non-quadratic cost, so both twins spend most of a tick
in ``integrate_z``; the vectorised twin saves the per-agent Python around it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .cost import StackedGradient, stacked_gradient
from .scenario import Scenario
from .step import (
    AgentStep,
    StepOutput,
    comm_error,
    comm_scale,
    control_error,
    control_law,
    fires,
    floored,
    generator_update,
    in_neighbour_list,
    integrate_z,
    linear_z_terms,
    plant_step,
    threshold,
)
from .summary import agent_summary, run_summary

__all__ = ["TwinResult", "run_twin", "run_twin_vectorised"]

Progress = Callable[[int, int], None]


@dataclass
class TwinResult:
    """Events, sampled trajectory and summary numbers of one run.

    ``events``: dicts ``{tick, t, agent, kind ('comm'|'control'), z, v, u}``.
    ``trajectory``: dicts ``{tick, t, agent, x (list), y, z, v, u}`` every ``sample_every`` ticks
    (and at the last tick). ``final``: the last sample per agent.
    """

    scenario: str
    y_star: float
    h: float
    n_ticks: int
    agent_ids: tuple[int, ...]
    events: list[dict] = field(default_factory=list)
    trajectory: list[dict] = field(default_factory=list)
    final: dict[int, dict] = field(default_factory=dict)
    comm_counts: dict[int, int] = field(default_factory=dict)
    control_counts: dict[int, int] = field(default_factory=dict)
    min_comm_interval: dict[int, float | None] = field(default_factory=dict)
    min_control_interval: dict[int, float | None] = field(default_factory=dict)

    @property
    def t_final(self) -> float:
        """``n_ticks * h``."""
        return self.n_ticks * self.h

    @property
    def max_abs_error(self) -> float:
        """``max_i |y_i(t_final) - y*|``."""
        return max(abs(self.final[i]["y"] - self.y_star) for i in self.agent_ids)

    def summary(self) -> dict:
        """The JSON object of ``etoc simulate --json``."""
        agents = [
            agent_summary(
                i,
                self.comm_counts[i],
                self.control_counts[i],
                self.final[i]["y"],
                self.final[i]["z"],
                self.min_comm_interval[i],
                self.min_control_interval[i],
            )
            for i in self.agent_ids
        ]
        return run_summary(self.scenario, self.y_star, self.t_final, agents)


class _Recorder:
    """Which agent fired at which tick (a boolean matrix per kind: 2 (n_ticks + 1) N bytes),
    optional event and trajectory lists; counts and minimum intervals come from the
    matrices at the end.

    Both twins feed it one tick at a time: per-agent flags (a list or an array) and a
    callable giving the state columns ``(x rows, y, z, v, u)``, called only when needed.
    """

    def __init__(self, res: TwinResult, record_events: bool, sample_every: int):
        self.res = res
        self.record_events = record_events
        self.sample_every = sample_every
        self.fired = np.zeros((2, res.n_ticks + 1, len(res.agent_ids)), dtype=bool)

    def record(self, tick: int, broadcast, control, state: Callable[[], tuple]) -> None:
        fired = self.fired[:, tick]
        fired[0] = broadcast
        fired[1] = control
        res = self.res
        last = tick == res.n_ticks
        in_trajectory = bool(self.sample_every) and (tick % self.sample_every == 0 or last)
        events = self.record_events and bool(fired.any())
        if not (events or in_trajectory or last):
            return
        xs, ys, zs, vs, us = state()
        t = tick * res.h
        if events:
            for r in np.flatnonzero(fired.any(axis=0)).tolist():
                for kind, on in (("comm", fired[0, r]), ("control", fired[1, r])):
                    if on:
                        res.events.append(
                            {
                                "tick": tick,
                                "t": t,
                                "agent": res.agent_ids[r],
                                "kind": kind,
                                "z": zs[r],
                                "v": vs[r],
                                "u": us[r],
                            }
                        )
        if in_trajectory or last:
            for r, i in enumerate(res.agent_ids):
                row = {
                    "tick": tick,
                    "t": t,
                    "agent": i,
                    "x": xs[r].tolist(),
                    "y": ys[r],
                    "z": zs[r],
                    "v": vs[r],
                    "u": us[r],
                }
                if in_trajectory:
                    res.trajectory.append(row)
                if last:
                    res.final[i] = row

    def finish(self) -> TwinResult:
        res = self.res
        n = len(res.agent_ids)
        for fired, counts, gaps in (
            (self.fired[0], res.comm_counts, res.min_comm_interval),
            (self.fired[1], res.control_counts, res.min_control_interval),
        ):
            rows, ticks = np.nonzero(fired.T)  # by agent, then by tick
            count = np.bincount(rows, minlength=n)
            same = rows[1:] == rows[:-1]
            gap = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
            np.minimum.at(gap, rows[1:][same], np.diff(ticks)[same])
            for r, i in enumerate(res.agent_ids):
                counts[i] = int(count[r])
                gaps[i] = None if count[r] < 2 else int(gap[r]) * res.h
        return res


def _record_outputs(rec: _Recorder, tick: int, outs: list[StepOutput]) -> None:
    rec.record(
        tick,
        [o.broadcast for o in outs],
        [o.control for o in outs],
        lambda: (
            [o.x for o in outs],
            [o.y for o in outs],
            [o.z for o in outs],
            [o.v for o in outs],
            [o.u for o in outs],
        ),
    )


def run_twin(
    scenario: Scenario,
    duration: float | None = None,
    h: float | None = None,
    progress: Progress | None = None,
    *,
    sample_every: int = 1,
    record_events: bool = True,
) -> TwinResult:
    """Reference run: one ``AgentStep`` per agent, lockstep, agent-id order every tick."""
    sc = scenario.with_overrides(duration, h)
    p = sc.params
    n_ticks = p.n_ticks
    ids = tuple(a.id for a in sc.agents)
    res = TwinResult(sc.name, sc.y_star, p.h, n_ticks, ids)
    rec = _Recorder(res, record_events, sample_every)
    steps = [AgentStep(a, p, sc.in_weights(a.id)) for a in sc.agents]
    nbrs = [s.in_neighbours for s in steps]
    _record_outputs(rec, 0, [s.start() for s in steps])
    stride = max(1, n_ticks // 100)
    for k in range(n_ticks):
        snap = {s.id: s.broadcast_value for s in steps}
        outs = [s.advance(k, {j: snap[j] for j in nb}) for s, nb in zip(steps, nbrs, strict=True)]
        _record_outputs(rec, k + 1, outs)
        if progress is not None and (k + 1) % stride == 0:
            progress(k + 1, n_ticks)
    return rec.finish()


def _neighbour_slots(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """In-neighbour rows and weights, each ``(D, n)`` (D: the largest in-degree).

    Slot s holds every agent's s-th in-neighbour in ``in_neighbour_list`` order; unused
    slots point at the agent itself with weight 0 (they add 0.0). Summed over the slots
    in order, the coupling is bit for bit ``AgentStep.advance``'s per-neighbour sum.
    """
    ids = [a.id for a in sc.agents]
    row = {i: r for r, i in enumerate(ids)}
    lists = [in_neighbour_list(sc.in_weights(i)) for i in ids]
    d = max((len(nb) for nb in lists), default=0)
    rows = np.tile(np.arange(len(ids)), (d, 1))
    weights = np.zeros((d, len(ids)))
    for r, nb in enumerate(lists):
        for slot, (j, a) in enumerate(nb):
            rows[slot, r] = row[j]
            weights[slot, r] = a
    return rows, weights


def _linear_z_update(
    grad: StackedGradient, alpha: float, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(decay, phi, alpha b)`` with ``z(h) = decay z + phi (drive - alpha b)`` on the
    quadratic rows (others: zero), each made by ``linear_z_terms`` from one agent's
    floats, as ``AgentStep`` makes its own: the same bits whatever numpy's array paths."""
    decay, phi, aqb = np.zeros(grad.n), np.zeros(grad.n), np.zeros(grad.n)
    for q, r in enumerate(grad.quad_rows.tolist()):
        terms = linear_z_terms(alpha, float(grad.slope[q]), float(grad.offset[q]), h)
        decay[r], phi[r], aqb[r] = (float(t) for t in terms)
    return decay, phi, aqb


def run_twin_vectorised(
    scenario: Scenario,
    duration: float | None = None,
    h: float | None = None,
    progress: Progress | None = None,
    *,
    sample_every: int = 1,
    record_events: bool = True,
) -> TwinResult:
    """All agents at once with numpy, through the same formulas as ``AgentStep``.

    Plants, coupling, triggers and control laws are array operations on zero-padded
    agents, bit for bit those of the reference step. The z ODE: agents with a quadratic
    cost take the exact linear update over one tick, every other agent ``integrate_z``
    with its own adaptive step, exactly as ``AgentStep`` does: event for event the
    reference run.
    """
    sc = scenario.with_overrides(duration, h)
    p = sc.params
    n_ticks = p.n_ticks
    hh = p.h
    ids = tuple(a.id for a in sc.agents)
    n = len(ids)
    res = TwinResult(sc.name, sc.y_star, hh, n_ticks, ids)
    rec = _Recorder(res, record_events, sample_every)
    orders = [a.plant.order for a in sc.agents]
    nmax = max(orders)
    ad = np.zeros((n, nmax, nmax))
    bd = np.zeros((n, nmax))
    cc = np.zeros((n, nmax))
    k1 = np.zeros((n, nmax))
    x = np.zeros((n, nmax))
    for r, a in enumerate(sc.agents):
        m = orders[r]
        ad[r, :m, :m], bd[r, :m] = a.plant.discretise(hh)
        cc[r, :m] = a.plant.C
        k1[r, :m] = a.gains.K1
        x[r, :m] = a.x0
    k2 = np.array([a.gains.K2 for a in sc.agents])
    nb_rows, nb_w = _neighbour_slots(sc)
    alpha, beta, ab = p.alpha, p.beta, p.alpha * p.beta
    grad = stacked_gradient([a.cost for a in sc.agents])
    exact_rows = grad.quad_rows
    decay, phi, aqb = _linear_z_update(grad, alpha, hh)
    ode_rows = sorted(set(range(n)) - set(exact_rows.tolist()))
    ode_grads = [sc.agents[r].cost.grad for r in ode_rows]
    ode_dt = [hh] * len(ode_rows)
    z = np.array([float(a.z0) for a in sc.agents])
    v = np.array([float(a.v0) for a in sc.agents])
    held = np.stack([z, v])  # ~z, ~v
    u = control_law(k1, x, k2, z)
    comm_periodic = p.comm_mode == "periodic"
    ctrl_periodic = p.control_mode == "periodic"

    def state() -> tuple:
        ys = np.vecdot(cc, x).tolist()
        return [x[r, :m] for r, m in enumerate(orders)], ys, z.tolist(), v.tolist(), u.tolist()

    ones = np.ones(n, dtype=bool)
    rec.record(0, ones, ones, state)
    stride = max(1, n_ticks // 100)
    for k in range(n_ticks):
        cz, cv = (nb_w * (held[:, None, :] - held[:, nb_rows])).sum(axis=1)
        drive, v_next = generator_update(beta, ab, hh, v, cz, cv)
        x = plant_step(ad, bd, x, u[:, None])
        z_next = decay * z + phi * (drive - aqb) if exact_rows.size else z
        if ode_rows:
            z_in, d_in, z_out = z.tolist(), drive.tolist(), z_next.tolist()
            for q, r in enumerate(ode_rows):
                z_out[r], ode_dt[q] = integrate_z(
                    ode_grads[q], alpha, d_in[r], z_in[r], hh, ode_dt[q]
                )
            z_next = np.array(z_out)
        z, v = z_next, v_next
        t = (k + 1) * hh
        comm_thr = floored(threshold(p.c0_comm, p.c1_comm, p.gamma_comm, t), comm_scale(z, v))
        broadcast = fires(comm_error(z, v, held[0], held[1]), comm_thr, comm_periodic)
        held = np.where(broadcast, (z, v), held)
        u_new = control_law(k1, x, k2, z)
        ctrl_thr = floored(threshold(p.c0, p.c1, p.gamma, t), abs(u_new))
        control = fires(control_error(u, u_new), ctrl_thr, ctrl_periodic)
        u = np.where(control, u_new, u)
        rec.record(k + 1, broadcast, control, state)
        if progress is not None and (k + 1) % stride == 0:
            progress(k + 1, n_ticks)
    return rec.finish()
