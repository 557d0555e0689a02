"""The tuner's fast evaluator: many parameter sets x initial conditions in one numpy run.

Every lane (one parameter set on one initial condition) runs the formulas of ``step.py``
(plant, generator, floored triggers, control law) on arrays of shape (lanes, agents). The
z ODE is the one float-level difference from the reference twin: quadratic costs take the
exact linear update over a tick, every other cost a fixed number of classical RK4
substeps (so that ``alpha f'' h / substeps <= STIFF_STEP`` on the initial range, for the
largest alpha of the batch), not Dormand-Prince to 1e-10. So counts agree with the
reference twin closely but not event for event; the tuner checks its best few by the
reference twin and writes only the reference's figures.

Lanes do not interact, so a lane's result does not depend on which other lanes share its
batch, up to numpy's SIMD paths; the tuner fixes the chunks itself, never by the number of
processes. Plain functions; no ROS, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import sympy

from .cost import _NUMPY_EXTRAS, S
from .scenario import Scenario
from .step import NOISE_FLOOR, linear_z_terms

__all__ = ["BatchResult", "run_batch"]

_PARAMS = ("alpha", "beta", "c0", "c1", "gamma", "c0_comm", "c1_comm", "gamma_comm")
STIFF_STEP = 1.0  # alpha f'' h per RK4 substep at most (RK4 is stable below 2.78)
MAX_SUBSTEPS = 64
# A lane is lost once a z leaves 4 x the initial range (_span): on 96 random points of a
# generated 5-agent mixed-cost box, 20 of the 21 that settled with no such rule settled
# with it too, and the batch took 5.8 s instead of 47.8 (the one lost took 9x the fewest
# broadcasts).
LOST_SPAN = 4.0
CURVATURE_MARGIN = 2.0  # f'' may grow within a tick: twice the curvature at its start


@dataclass(frozen=True)
class BatchResult:
    """Per lane: the settling tick (-1: never), events to it and over the whole run."""

    settle_tick: np.ndarray
    broadcasts: np.ndarray  # summed over agents, ticks <= settling tick
    control_updates: np.ndarray
    broadcasts_run: np.ndarray  # whole run
    control_updates_run: np.ndarray
    final_error: np.ndarray
    h: float
    n_ticks: int

    def steady(self, lane: int) -> tuple[float, float] | None:
        """Events per simulated second after the settling tick, or ``None`` (no room)."""
        k = int(self.settle_tick[lane])
        span = (self.n_ticks - k) * self.h
        if k < 0 or span <= 0:
            return None
        return (
            float(self.broadcasts_run[lane] - self.broadcasts[lane]) / span,
            float(self.control_updates_run[lane] - self.control_updates[lane]) / span,
        )


def _raw_grad(expr: sympy.Expr):
    """The numpy gradient without ``Cost.grad_np``'s per-call checks (a third of a tick):
    a value that is not real comes out NaN or complex, and either fails the band test."""
    fn = sympy.lambdify(S, expr, modules=[_NUMPY_EXTRAS, "numpy"])

    def grad(s: np.ndarray) -> np.ndarray:
        out = fn(s)
        return out if np.ndim(out) else np.full(s.shape, float(out))

    return grad


def _lane_scales(
    scales: Sequence[dict[str, np.ndarray]] | None, n_sets: int, k_ic: int, n: int
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Per-lane, per-agent threshold multipliers (1.0, a float, when there are none)."""
    if not scales or not any(scales):
        return 1.0, 1.0
    if len(scales) != n_sets:
        raise ValueError(f"scales: {len(scales)} entries for {n_sets} parameter sets")
    out = []
    for kind in ("comm", "control"):
        rows = [np.broadcast_to(np.asarray(s.get(kind, 1.0), dtype=float), (n,)) for s in scales]
        out.append(np.repeat(np.array(rows), k_ic, axis=0))
    return out[0], out[1]


def _neighbour_slots(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's in-neighbours as slots ``(index, weight)``, ascending ``j``, padded with
    the agent itself at weight 0 (a term that adds +0)."""
    n = len(w)
    rows = [np.flatnonzero(w[i]) for i in range(n)]
    width = max(1, *(len(r) for r in rows))
    nbr = np.tile(np.arange(n)[:, None], (1, width))
    wts = np.zeros((n, width))
    for i, r in enumerate(rows):
        nbr[i, : len(r)], wts[i, : len(r)] = r, w[i, r]
    return nbr, wts


def _coupling(held: np.ndarray, nbr: np.ndarray, wts: np.ndarray) -> np.ndarray:
    """``sum_j a_ij (held_i - held_j)`` over lanes, added as ``step.py`` adds it (ascending
    ``j``, one product at a time). Not ``held @ w.T``: that goes to OpenBLAS, whose
    kernel, and so the last bits, depends on the CPU, and event counts are chaotic in those
    bits (``kernels.py``: the step's own products still go there, and the tuner pins)."""
    total = np.zeros_like(held)
    for s in range(nbr.shape[1]):
        total += wts[:, s] * (held - held[:, nbr[:, s]])
    return total


def _span(runs: Sequence[Scenario]) -> float:
    """How far z can start from 0: the initial range, every run's z0, and y*."""
    sc = runs[0]
    return 1.0 + max(
        *(abs(b) for b in sc.init_range),
        *(abs(float(a.z0)) for r in runs for a in r.agents),
        abs(float(sc.y_star)),
    )


def _substeps(zo: np.ndarray, alpha_o: np.ndarray, hessians: list, h: float) -> int:
    """RK4 substeps for this tick: ``alpha f''(z) h / n <= STIFF_STEP`` at the lanes' z now,
    with ``CURVATURE_MARGIN`` for the tick's own motion. It was the worst curvature over the
    whole initial range, for the whole run: with a cosh or quartic cost that was 64
    substeps on every tick, 96 % of a 7-agent tuning's CPU (py-spy, issue 27), where
    near the optimum one or two do."""
    worst = 0.0
    for q, hess in enumerate(hessians):
        curv = np.abs(hess(zo[:, q])) * alpha_o[:, 0]
        curv = curv[np.isfinite(curv)]  # a lane that blew up is lost whatever the steps
        worst = max(worst, float(np.max(curv)) if curv.size else 0.0)
    return int(min(MAX_SUBSTEPS, max(1, math.ceil(CURVATURE_MARGIN * worst * h / STIFF_STEP))))


def run_batch(
    runs: Sequence[Scenario],
    params: Sequence[dict[str, float]],
    tol: float,
    n_ticks: int,
    scales: Sequence[dict[str, np.ndarray]] | None = None,
) -> BatchResult:
    """Every parameter set of ``params`` on every initial condition of ``runs``.

    Lane ``p * len(runs) + r`` is ``params[p]`` on ``runs[r]``. ``runs`` share agents,
    graph and h (they differ in initial values only). A lane whose values blow up counts as
    never settled. ``scales[p]`` may hold per-agent multipliers (``"comm"``, ``"control"``:
    one per agent) of set p's thresholds ``c0 + c1 exp(-gamma t)``: what bench/
    message_floor.py measures per-agent thresholds with; the agents have none.
    """
    sc0 = runs[0]
    h = sc0.params.h
    n = len(sc0.agents)
    k_ic = len(runs)
    lanes = len(params) * k_ic
    par = {
        name: np.repeat(np.array([float(p[name]) for p in params]), k_ic)[:, None]
        for name in _PARAMS
    }
    orders = [a.plant.order for a in sc0.agents]
    m = max(orders)
    ad = np.zeros((n, m, m))
    bd = np.zeros((n, m))
    cc = np.zeros((n, m))
    k1 = np.zeros((n, m))
    for i, a in enumerate(sc0.agents):
        o = orders[i]
        ad[i, :o, :o], bd[i, :o] = a.plant.discretise(h)
        cc[i, :o] = a.plant.C
        k1[i, :o] = a.gains.K1
    k2 = np.array([a.gains.K2 for a in sc0.agents])
    x = np.zeros((lanes, n, m))
    z = np.zeros((lanes, n))
    v = np.zeros((lanes, n))
    for r, sc in enumerate(runs):
        for i, a in enumerate(sc.agents):
            x[r::k_ic, i, : orders[i]] = a.x0
            z[r::k_ic, i] = float(a.z0)
            v[r::k_ic, i] = float(a.v0)
    ids = [a.id for a in sc0.agents]
    row = {j: r for r, j in enumerate(ids)}
    w = np.zeros((n, n))  # w[i, j] = a_ij
    for i, aid in enumerate(ids):
        for j, a_ij in sc0.in_weights(aid).items():
            w[i, row[j]] = a_ij
    nbr, wts = _neighbour_slots(w)
    quad = [i for i, a in enumerate(sc0.agents) if a.cost.quadratic is not None]
    other = [i for i in range(n) if i not in quad]
    slope = np.array([2.0 * sc0.agents[i].cost.quadratic[0] for i in quad])
    offset = np.array([sc0.agents[i].cost.quadratic[1] for i in quad])
    grads = [_raw_grad(sc0.agents[i].cost.grad_expr) for i in other]
    hessians = [_raw_grad(sc0.agents[i].cost.hess_expr) for i in other]
    alpha, beta = par["alpha"], par["beta"]
    ab = alpha * beta
    if quad:
        decay, phi, aqb = linear_z_terms(alpha, slope, offset, h)  # (lanes, nq): step.py's
    alpha_o = alpha[:, 0][:, None]
    lost_at = LOST_SPAN * _span(runs)

    def rhs(zo: np.ndarray, drive_o: np.ndarray) -> np.ndarray:
        g = np.empty_like(zo)
        for q, grad in enumerate(grads):
            g[:, q] = grad(zo[:, q])
        return -alpha_o * g + drive_o

    y_star = sc0.y_star
    held_z, held_v = z.copy(), v.copy()
    u = np.vecdot(k1, x) + k2 * z
    err = np.empty(n_ticks + 1)
    errs = np.empty((n_ticks + 1, lanes))
    bc_cum = np.empty((n_ticks + 1, lanes), dtype=np.int32)
    ctl_cum = np.empty((n_ticks + 1, lanes), dtype=np.int32)
    bc = np.full(lanes, n, dtype=np.int32)
    ctl = np.full(lanes, n, dtype=np.int32)
    y = np.vecdot(cc, x)
    errs[0] = np.max(np.abs(y - y_star), axis=1)
    bc_cum[0], ctl_cum[0] = bc, ctl
    c0c, c1c, gc = par["c0_comm"], par["c1_comm"], par["gamma_comm"]
    c0, c1, g = par["c0"], par["c1"], par["gamma"]
    scale_comm, scale_ctl = _lane_scales(scales, len(params), k_ic, n)
    del err
    with np.errstate(all="ignore"):
        for k in range(n_ticks):
            cz = _coupling(held_z, nbr, wts)
            cv = _coupling(held_v, nbr, wts)
            drive = -beta * cz - cv
            v_next = v + h * (ab * cz)
            x = np.matvec(ad, x) + bd * u[:, :, None]
            z_next = np.empty_like(z)
            if quad:
                z_next[:, quad] = decay * z[:, quad] + phi * (drive[:, quad] - aqb)
            if other:
                zo = z[:, other]
                do = drive[:, other]
                n_sub = _substeps(zo, alpha_o, hessians, h)
                dt = h / n_sub
                for _ in range(n_sub):
                    s1 = rhs(zo, do)
                    s2 = rhs(zo + 0.5 * dt * s1, do)
                    s3 = rhs(zo + 0.5 * dt * s2, do)
                    s4 = rhs(zo + dt * s3, do)
                    zo = zo + (dt / 6.0) * (s1 + 2.0 * s2 + 2.0 * s3 + s4)
                z_next[:, other] = zo
            # A lane whose z left LOST_SPAN x the initial range will not settle: it is
            # dropped (NaN), so its growing curvature does not set every lane's substeps.
            lost = ~(np.abs(z_next) <= lost_at).all(axis=1)
            if lost.any():
                z_next[lost], v_next[lost], x[lost] = np.nan, np.nan, np.nan
            z, v = z_next, v_next
            t = (k + 1) * h
            thr = np.maximum(
                scale_comm * (c0c + c1c * np.exp(-gc * t)), NOISE_FLOOR * (1.0 + abs(z) + abs(v))
            )
            fire = np.hypot(z - held_z, v - held_v) >= thr
            held_z = np.where(fire, z, held_z)
            held_v = np.where(fire, v, held_v)
            u_new = np.vecdot(k1, x) + k2 * z
            thr_u = np.maximum(
                scale_ctl * (c0 + c1 * np.exp(-g * t)), NOISE_FLOOR * (1.0 + abs(u_new))
            )
            fire_u = abs(u - u_new) >= thr_u
            u = np.where(fire_u, u_new, u)
            bc += fire.sum(axis=1, dtype=np.int32)
            ctl += fire_u.sum(axis=1, dtype=np.int32)
            bc_cum[k + 1], ctl_cum[k + 1] = bc, ctl
            y = np.vecdot(cc, x)
            errs[k + 1] = np.max(np.abs(y - y_star), axis=1)
    bad = ~(errs <= tol)  # NaN counts as outside the band
    # settling tick: one past the last tick outside the band (0 if never outside)
    last_bad = np.where(bad.any(axis=0), n_ticks - np.argmax(bad[::-1], axis=0), 0)
    settled = ~bad[-1]
    settle = np.where(settled, last_bad, -1)
    idx = np.clip(settle, 0, n_ticks)
    lane = np.arange(lanes)
    return BatchResult(
        settle_tick=settle,
        broadcasts=np.where(settled, bc_cum[idx, lane], -1),
        control_updates=np.where(settled, ctl_cum[idx, lane], -1),
        broadcasts_run=bc_cum[-1].copy(),
        control_updates_run=ctl_cum[-1].copy(),
        final_error=np.where(np.isfinite(errs[-1]), errs[-1], np.inf),
        h=h,
        n_ticks=n_ticks,
    )
