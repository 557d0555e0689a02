"""In-process twin: all agents, same ticks, same order; plus a vectorised fast variant.

``run_twin`` is the oracle (it drives exactly the ``AgentStep`` the ROS node uses);
``run_twin_vectorised`` steps all agents at once with numpy for sweeps and benchmarks and
agrees with it on totals and trajectories, not event for event (DESIGN.md sec. 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse

from .scenario import Scenario
from .step import Z_ATOL, Z_RTOL, AgentStep, StepOutput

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
        return {
            "scenario": self.scenario,
            "y_star": self.y_star,
            "t_final": self.t_final,
            "max_abs_error": self.max_abs_error,
            "agents": [
                {
                    "id": i,
                    "comm_events": self.comm_counts[i],
                    "control_events": self.control_counts[i],
                    "y": self.final[i]["y"],
                    "z": self.final[i]["z"],
                    "min_comm_interval": self.min_comm_interval[i],
                    "min_control_interval": self.min_control_interval[i],
                }
                for i in self.agent_ids
            ],
        }


class _Recorder:
    """Counts and min intervals per agent, with optional full event/trajectory lists."""

    def __init__(self, res: TwinResult, h: float, record_events: bool, sample_every: int):
        self.res = res
        self.h = h
        self.record_events = record_events
        self.sample_every = sample_every
        self.last: dict[tuple[int, str], int] = {}
        self.min_gap: dict[tuple[int, str], int] = {}
        for i in res.agent_ids:
            res.comm_counts[i] = 0
            res.control_counts[i] = 0

    def event(self, tick: int, agent: int, kind: str, z: float, v: float, u: float) -> None:
        key = (agent, kind)
        if key in self.last:
            gap = tick - self.last[key]
            self.min_gap[key] = min(self.min_gap.get(key, gap), gap)
        self.last[key] = tick
        counts = self.res.comm_counts if kind == "comm" else self.res.control_counts
        counts[agent] += 1
        if self.record_events:
            self.res.events.append(
                {
                    "tick": tick,
                    "t": tick * self.h,
                    "agent": agent,
                    "kind": kind,
                    "z": z,
                    "v": v,
                    "u": u,
                }
            )

    def sample(self, tick: int, agent: int, x: np.ndarray, y: float, z: float, v: float, u: float):
        row = {
            "tick": tick,
            "t": tick * self.h,
            "agent": agent,
            "x": [float(q) for q in x],
            "y": y,
            "z": z,
            "v": v,
            "u": u,
        }
        self.res.final[agent] = row
        if self.sample_every and (tick % self.sample_every == 0 or tick == self.res.n_ticks):
            self.res.trajectory.append(row)

    def finish(self) -> TwinResult:
        for i in self.res.agent_ids:
            for kind, target in (
                ("comm", self.res.min_comm_interval),
                ("control", self.res.min_control_interval),
            ):
                gap = self.min_gap.get((i, kind))
                target[i] = None if gap is None else gap * self.h
        return self.res


def _resolve(scenario: Scenario, duration: float | None, h: float | None) -> Scenario:
    changes = {}
    if duration is not None:
        changes["duration"] = float(duration)
    if h is not None:
        changes["h"] = float(h)
    return scenario.with_params(**changes) if changes else scenario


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
    sc = _resolve(scenario, duration, h)
    p = sc.params
    n_ticks = p.n_ticks
    ids = tuple(a.id for a in sc.agents)
    res = TwinResult(sc.name, sc.y_star, p.h, n_ticks, ids)
    rec = _Recorder(res, p.h, record_events, sample_every)
    steps = [AgentStep(a, p, sc.in_weights(a.id)) for a in sc.agents]
    nbrs = [s.in_neighbours for s in steps]

    def note(s: AgentStep, out: StepOutput) -> None:
        if out.broadcast:
            rec.event(out.tick, s.id, "comm", out.z, out.v, out.u)
        if out.control:
            rec.event(out.tick, s.id, "control", out.z, out.v, out.u)
        rec.sample(out.tick, s.id, out.x, out.y, out.z, out.v, out.u)

    for s in steps:
        note(s, s.start())
    stride = max(1, n_ticks // 100)
    for k in range(n_ticks):
        snap = {s.id: s.broadcast_value for s in steps}
        for s, nb in zip(steps, nbrs, strict=True):
            note(s, s.advance(k, {j: snap[j] for j in nb}))
        if progress is not None and (k + 1) % stride == 0:
            progress(k + 1, n_ticks)
    return rec.finish()


class _GradGroups:
    """Vectorised ``grad f_i`` over all agents: quadratics by coefficients, others by text."""

    def __init__(self, scenario: Scenario):
        costs = [a.cost for a in scenario.agents]
        quad = [k for k, c in enumerate(costs) if c.quadratic is not None]
        self.q_idx = np.array(quad, dtype=int)
        self.q_a = np.array([2.0 * costs[k].quadratic[0] for k in quad])
        self.q_b = np.array([costs[k].quadratic[1] for k in quad])
        self.all_quadratic = len(quad) == len(costs)
        by_text: dict[str, list[int]] = {}
        for k, c in enumerate(costs):
            if c.quadratic is None:
                by_text.setdefault(c.text, []).append(k)
        self.others = [(np.array(ks), costs[ks[0]].grad_np) for ks in by_text.values()]
        self.n = len(costs)

    def __call__(self, z: np.ndarray) -> np.ndarray:
        if self.all_quadratic:
            return self.q_a * z + self.q_b
        g = np.empty(self.n)
        if self.q_idx.size:
            g[self.q_idx] = self.q_a * z[self.q_idx] + self.q_b
        for idx, fn in self.others:
            g[idx] = fn(z[idx])
        return g


def _dp5_vector(rhs, z: np.ndarray, h: float, dt: float) -> tuple[np.ndarray, float]:
    """Common-step adaptive Dormand-Prince over all agents (error = max over agents)."""
    from . import step as st

    done = 0.0
    dt = min(dt, h)
    k1 = rhs(z)
    proposal = dt
    while done < h:
        s = min(dt, h - done)
        k2 = rhs(z + s * (st._A21 * k1))
        k3 = rhs(z + s * (st._A31 * k1 + st._A32 * k2))
        k4 = rhs(z + s * (st._A41 * k1 + st._A42 * k2 + st._A43 * k3))
        k5 = rhs(z + s * (st._A51 * k1 + st._A52 * k2 + st._A53 * k3 + st._A54 * k4))
        k6 = rhs(z + s * (st._A61 * k1 + st._A62 * k2 + st._A63 * k3 + st._A64 * k4 + st._A65 * k5))
        zn = z + s * (st._B1 * k1 + st._B3 * k3 + st._B4 * k4 + st._B5 * k5 + st._B6 * k6)
        k7 = rhs(zn)
        e = s * (st._E1 * k1 + st._E3 * k3 + st._E4 * k4 + st._E5 * k5 + st._E6 * k6 + st._E7 * k7)
        err = float(np.max(np.abs(e) / (Z_ATOL + Z_RTOL * np.maximum(np.abs(z), np.abs(zn)))))
        if not math.isfinite(err):
            err = 1e10
        if err <= 1.0:
            z, k1 = zn, k7
            done = h if h - (done + s) <= 1e-12 * h else done + s
            proposal = s * (5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err**-0.2)))
            dt = proposal
        else:
            dt = s * max(0.1, 0.9 * err**-0.2)
    return z, proposal


def run_twin_vectorised(
    scenario: Scenario,
    duration: float | None = None,
    h: float | None = None,
    progress: Progress | None = None,
    *,
    sample_every: int = 1,
    record_events: bool = True,
) -> TwinResult:
    """All agents at once with numpy: padded plants, sparse Laplacian, common-step z solver.

    With only quadratic costs the z ODE is linear per tick and solved exactly.
    """
    sc = _resolve(scenario, duration, h)
    p = sc.params
    n_ticks = p.n_ticks
    hh = p.h
    ids = tuple(a.id for a in sc.agents)
    n = len(ids)
    res = TwinResult(sc.name, sc.y_star, hh, n_ticks, ids)
    rec = _Recorder(res, hh, record_events, sample_every)
    nmax = max(a.plant.order for a in sc.agents)
    ad = np.zeros((n, nmax, nmax))
    bd = np.zeros((n, nmax))
    cc = np.zeros((n, nmax))
    k1 = np.zeros((n, nmax))
    x = np.zeros((n, nmax))
    for r, a in enumerate(sc.agents):
        m = a.plant.order
        ad[r, :m, :m], bd[r, :m] = a.plant.discretise(hh)
        cc[r, :m] = a.plant.C
        k1[r, :m] = a.gains.K1
        x[r, :m] = a.x0
    k2 = np.array([a.gains.K2 for a in sc.agents])
    lap = scipy.sparse.csr_matrix(sc.graph.L)
    grad = _GradGroups(sc)
    alpha, beta, ab = p.alpha, p.beta, p.alpha * p.beta
    z = np.array([a.z0 for a in sc.agents])
    v = np.array([a.v0 for a in sc.agents])
    zt, vt = z.copy(), v.copy()
    u = np.einsum("ij,ij->i", k1, x) + k2 * z
    comm_periodic = p.comm_mode == "periodic"
    ctrl_periodic = p.control_mode == "periodic"
    exact = grad.all_quadratic
    if exact:
        qa = grad.q_a
        decay = np.exp(-alpha * qa * hh)
        # integral of exp(-alpha a s) over [0, h]; h for a == 0
        phi = np.where(qa > 0, (1 - decay) / np.where(qa > 0, alpha * qa, 1.0), hh)
    dt = hh
    counters = _VectorCounters(n)

    def record(tick: int, bmask: np.ndarray, cmask: np.ndarray) -> None:
        counters.update(tick, bmask, cmask)
        if record_events:
            for r in np.flatnonzero(bmask):
                rec.event(tick, ids[r], "comm", float(z[r]), float(v[r]), float(u[r]))
            for r in np.flatnonzero(cmask):
                rec.event(tick, ids[r], "control", float(z[r]), float(v[r]), float(u[r]))
        if (sample_every and tick % sample_every == 0) or tick == n_ticks:
            y = np.einsum("ij,ij->i", cc, x)
            for r, a in enumerate(sc.agents):
                rec.sample(
                    tick,
                    ids[r],
                    x[r, : a.plant.order],
                    float(y[r]),
                    float(z[r]),
                    float(v[r]),
                    float(u[r]),
                )

    ones = np.ones(n, dtype=bool)
    record(0, ones, ones)
    stride = max(1, n_ticks // 100)
    c_thr = [p.c0_comm, p.c1_comm, p.gamma_comm]
    u_thr = [p.c0, p.c1, p.gamma]
    for k in range(n_ticks):
        cz = lap @ zt
        cv = lap @ vt
        drive = -beta * cz - cv
        x = np.einsum("nij,nj->ni", ad, x) + bd * u[:, None]
        if exact:
            # z' = -alpha (a z + b) + drive is linear: exact over one tick
            z = decay * z + phi * (drive - alpha * grad.q_b)
        else:
            z, dt = _dp5_vector(lambda q, d=drive: -alpha * grad(q) + d, z, hh, dt)
        v = v + hh * (ab * cz)
        t = (k + 1) * hh
        if comm_periodic:
            bmask = ones
        else:
            bmask = np.hypot(z - zt, v - vt) >= c_thr[0] + c_thr[1] * math.exp(-c_thr[2] * t)
        zt = np.where(bmask, z, zt)
        vt = np.where(bmask, v, vt)
        u_new = np.einsum("ij,ij->i", k1, x) + k2 * z
        if ctrl_periodic:
            cmask = ones
        else:
            cmask = np.abs(u - u_new) >= u_thr[0] + u_thr[1] * math.exp(-u_thr[2] * t)
        u = np.where(cmask, u_new, u)
        record(k + 1, bmask, cmask)
        if progress is not None and (k + 1) % stride == 0:
            progress(k + 1, n_ticks)
    counters.store(res, hh)
    return res


class _VectorCounters:
    """Event counts and minimum inter-event ticks per agent, updated with array ops."""

    def __init__(self, n: int):
        self.count = {"comm": np.zeros(n, dtype=np.int64), "control": np.zeros(n, dtype=np.int64)}
        self.last = {
            "comm": np.full(n, -1, dtype=np.int64),
            "control": np.full(n, -1, dtype=np.int64),
        }
        big = np.iinfo(np.int64).max
        self.gap = {
            "comm": np.full(n, big, dtype=np.int64),
            "control": np.full(n, big, dtype=np.int64),
        }

    def update(self, tick: int, bmask: np.ndarray, cmask: np.ndarray) -> None:
        for kind, mask in (("comm", bmask), ("control", cmask)):
            if not mask.any():
                continue
            self.count[kind] += mask
            last = self.last[kind]
            seen = mask & (last >= 0)
            if seen.any():
                self.gap[kind] = np.where(
                    seen, np.minimum(self.gap[kind], tick - last), self.gap[kind]
                )
            self.last[kind] = np.where(mask, tick, last)

    def store(self, res: TwinResult, h: float) -> None:
        big = np.iinfo(np.int64).max
        for r, i in enumerate(res.agent_ids):
            res.comm_counts[i] = int(self.count["comm"][r])
            res.control_counts[i] = int(self.count["control"][r])
            g = self.gap["comm"][r]
            res.min_comm_interval[i] = None if g == big else int(g) * h
            g = self.gap["control"][r]
            res.min_control_interval[i] = None if g == big else int(g) * h
