"""In-process twin: all agents, same ticks, same order; plus a vectorised fast variant.

``run_twin`` is the oracle: it drives exactly the ``AgentStep`` the ROS node uses.
``run_twin_vectorised`` steps all agents at once with numpy, for sweeps and benchmarks,
through ``stack.py``'s ``stack_tick`` (the one stacked step a realtime agent process
uses too): the formula functions of ``step.py`` (plant, generator, triggers, control
law) on arrays of agents, the plant's products per plant order, the same exact linear
z update for every quadratic cost (``linear_z_terms``, made per agent from the same
floats), and the same ``integrate_z`` per agent (its own adaptive step) for every other
cost; its coupling sums add the same terms in the same order. So the vectorised run is
the reference run, bit for bit (``tests/unit/test_twin.py``).

Wall time (best of 4 on the shared 2-core machine, 2026-12-22, ``sample_every=0``,
``record_events=False``; the machine was slower that day: ``bench/twin_throughput.py``'s
reference twin ran at 70 000 agent-steps/s against 118 000 when its JSON was made before):

    scenario                                reference twin   vectorised twin
    paper_example.yaml, h = 10 ms, 30 s     0.26 s           0.28 s
    paper_example_theorem.yaml, h = 1 ms,   0.18 s           0.19 s
      1 s simulated (stiff: alpha = 1000)

Every agent here but agent 1 has a non-quadratic cost, so both twins spend most of a tick
in ``integrate_z``, and the paper's plants have three orders, three plant stacks. Taking
the plant per order (``stack.py``) cost the vectorised twin 25 % at N = 4 and 10 % at
N = 64 in the bench (old and new code in one session); it is now the reference bit for bit
at mixed orders, which zero-padding was not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .scenario import Scenario
from .stack import StackModel, StackState, stack_tick
from .step import AgentStep, StepOutput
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

    Plants, coupling, triggers and control laws are array operations on a stack of
    agents (``stack.py``), bit for bit those of the reference step. The z ODE: agents
    with a quadratic cost take the exact linear update over one tick, every other agent
    ``integrate_z`` with its own adaptive step, exactly as ``AgentStep`` does: event for
    event the reference run.
    """
    sc = scenario.with_overrides(duration, h)
    p = sc.params
    n_ticks = p.n_ticks
    ids = tuple(a.id for a in sc.agents)
    res = TwinResult(sc.name, sc.y_star, p.h, n_ticks, ids)
    rec = _Recorder(res, record_events, sample_every)
    steps = [AgentStep(a, p, sc.in_weights(a.id)) for a in sc.agents]
    m = StackModel.from_steps(steps)
    row = {i: r for r, i in enumerate(ids)}
    # Slot s of lane r: its s-th in-neighbour's row; unused slots the lane itself (weight 0).
    nb_rows = np.tile(np.arange(len(ids)), (m.weights.shape[0], 1))
    for r, slots in enumerate(m.slots):
        for slot, j in enumerate(slots):
            nb_rows[slot, r] = row[j]
    x = [np.array([sc.agents[r].x0 for r in rows.tolist()], dtype=float) for rows in m.rows]
    z = np.array([float(a.z0) for a in sc.agents])
    v = np.array([float(a.v0) for a in sc.agents])
    u = np.array([s.start().u for s in steps])  # u = K1 x0 + K2 z0, the scalar steps' own
    st = StackState(x, z, v, u, z, v, [p.h] * len(m.ode_rows))

    def state() -> tuple:
        xs: list = [None] * len(ids)
        for rows, xo in zip(m.rows, st.x, strict=True):
            for q, r in enumerate(rows.tolist()):
                xs[r] = xo[q]
        return xs, m.y(st.x).tolist(), st.z.tolist(), st.v.tolist(), st.u.tolist()

    ones = np.ones(len(ids), dtype=bool)
    rec.record(0, ones, ones, state)
    stride = max(1, n_ticks // 100)
    for k in range(n_ticks):
        f = stack_tick(m, st, st.zt[nb_rows], st.vt[nb_rows], (k + 1) * p.h)
        rec.record(k + 1, f.broadcast, f.control, state)
        if progress is not None and (k + 1) % stride == 0:
            progress(k + 1, n_ticks)
    return rec.finish()
