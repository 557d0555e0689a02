"""Check Assumptions 1-3 and the parameter conditions of Lemma 1 / Theorem 1, with numbers.

The audit reports; it never raises on a failed condition (an invalid scenario is already
rejected at load time). Assumption 1 is checked by sampling f_i'' on a stated interval:
``params.audit_interval`` if given, else ``[-R, R]`` with
``R = 10 + max(|initial range|, |y*|, |z0_i|, |y_i(0)|)``.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field

import numpy as np

from .cost import Cost
from .graph import balance_defect, is_strongly_connected, sym_laplacian_eigs
from .plant import minimality, transmission_zero_det
from .scenario import Scenario

__all__ = [
    "A1_SAMPLES",
    "AuditReport",
    "Condition",
    "audit",
    "audit_interval",
    "hessian_bounds",
]

A1_SAMPLES = 4001  # grid points for f'' on the interval
_GROWTH_FACTORS = (1.0, 10.0, 100.0, 1000.0)


@dataclass(frozen=True)
class Condition:
    """One checked condition: name, verdict, a one-line reason and the numbers used."""

    name: str
    holds: bool
    detail: str
    values: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "holds", bool(self.holds))  # numpy bools are not JSON


@dataclass(frozen=True)
class AuditReport:
    """All conditions of one scenario."""

    scenario: str
    interval: tuple[float, float]
    conditions: tuple[Condition, ...]

    @property
    def all_hold(self) -> bool:
        """True if every condition holds."""
        return all(c.holds for c in self.conditions)

    def failing(self) -> list[str]:
        """Names of the conditions that fail."""
        return [c.name for c in self.conditions if not c.holds]

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "scenario": self.scenario,
            "interval": list(self.interval),
            "all_hold": self.all_hold,
            "conditions": [asdict(c) for c in self.conditions],
        }


def audit_interval(scenario: Scenario) -> tuple[float, float]:
    """The interval on which Assumption 1 is sampled (see module docstring)."""
    if scenario.params.audit_interval is not None:
        return scenario.params.audit_interval
    mags = [abs(scenario.init_range[0]), abs(scenario.init_range[1]), abs(scenario.y_star)]
    for a in scenario.agents:
        mags += [abs(a.z0), abs(a.plant.output(a.x0))]
    r = 10.0 + max(mags)
    return -r, r


def hessian_bounds(cost: Cost, interval: tuple[float, float]) -> tuple[float, float, bool]:
    """``(min f'', max f'', unbounded)`` on ``interval``; ``unbounded`` if f'' keeps growing.

    Growth test: the max of f'' over the interval scaled about its centre by 10, 100, 1000
    increases strictly each time (a bounded Hessian levels off).
    """
    lo, hi = interval
    grid = np.linspace(lo, hi, A1_SAMPLES)
    vals = cost.hess_np(grid)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    peaks = []
    for k in _GROWTH_FACTORS:
        g = np.linspace(mid - k * half, mid + k * half, A1_SAMPLES)
        with np.errstate(all="ignore"):
            hv = cost.hess_np(g)
        peaks.append(float(np.nanmax(hv)) if np.isfinite(hv).any() else float("inf"))
    grows = all(b > a * (1 + 1e-6) + 1e-12 for a, b in itertools.pairwise(peaks))
    return float(np.min(vals)), float(np.max(vals)), grows


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def audit(scenario: Scenario) -> AuditReport:
    """Evaluate every condition of Assumptions 1-3, Lemma 1 and Theorem 1 (or Corollary 1)."""
    p = scenario.params
    conds: list[Condition] = []
    interval = audit_interval(scenario)
    lows, highs = [], []
    for a in scenario.agents:
        h_lo, h_hi, grows = hessian_bounds(a.cost, interval)
        lows.append(h_lo)
        highs.append(h_hi)
        note = (
            "; f'' grows without bound outside it, so A1 holds only on this interval"
            if grows
            else ""
        )
        conds.append(
            Condition(
                f"A1 agent {a.id}: {_fmt(h_lo)} <= f'' <= {_fmt(h_hi)} on "
                f"[{_fmt(interval[0])}, {_fmt(interval[1])}]",
                h_lo > 0 and np.isfinite(h_hi),
                f"h_lower = {_fmt(h_lo)}, h_upper = {_fmt(h_hi)} "
                f"(sampled, {A1_SAMPLES} points){note}",
                {"interval": list(interval), "h_lower": h_lo, "h_upper": h_hi, "unbounded": grows},
            )
        )
    w = scenario.graph.W
    sc_ok = is_strongly_connected(w)
    conds.append(Condition("A2 strongly connected", sc_ok, "networkx strong connectivity", {}))
    defect = balance_defect(w)
    conds.append(
        Condition(
            "A2 weight-balanced",
            defect <= 1e-9 * max(1.0, float(np.max(w))),
            f"max |in-degree - out-degree| = {_fmt(defect)}",
            {"defect": defect},
        )
    )
    lam2, lam_n = sym_laplacian_eigs(w)
    for a in scenario.agents:
        n = a.plant.order
        rc, ro = minimality(a.plant)
        conds.append(
            Condition(
                f"A3 agent {a.id}: minimal realisation",
                rc == n and ro == n,
                f"rank ctrb = {rc}, rank obsv = {ro}, n = {n}",
                {"rank_ctrb": rc, "rank_obsv": ro, "n": n},
            )
        )
        det = transmission_zero_det(a.plant.A, a.plant.B, a.plant.C)
        conds.append(
            Condition(
                f"A3 agent {a.id}: no transmission zero at 0",
                abs(det) > 1e-9,
                f"det [[A, B], [C, 0]] = {_fmt(det)}",
                {"det": det},
            )
        )
        re_max = float(np.max(np.linalg.eigvals(a.plant.A + np.outer(a.plant.B, a.gains.K1)).real))
        conds.append(
            Condition(
                f"agent {a.id}: A + B K1 Hurwitz",
                re_max < 0,
                f"max Re eig = {_fmt(re_max)}; lambda_max(P) = {_fmt(a.gains.lambda_max_P)}",
                {"max_re_eig": re_max, "lambda_max_P": a.gains.lambda_max_P},
            )
        )
    h_low, h_up = min(lows), max(highs)
    if p.eta is not None:
        eta, eta_note = p.eta, f"eta = {_fmt(p.eta)} (given)"
    else:
        eta = 2.0 * p.gamma_comm
        eta_note = f"eta not given; using its infimum 2 gamma_comm = {_fmt(eta)}"
    a_need = max(1.0, 2 * eta / min(h_low, lam2), 6 * h_up**2 / (h_low * lam2))
    conds.append(
        Condition(
            f"Lemma 1: alpha >= {_fmt(a_need)}",
            p.alpha >= a_need,
            f"alpha = {_fmt(p.alpha)}; max(1, 2 eta/min(h_lower, lambda_2), 6 h_upper^2/"
            f"(h_lower lambda_2)) with h_lower = {_fmt(h_low)}, h_upper = {_fmt(h_up)}, "
            f"lambda_2 = {_fmt(lam2)}, {eta_note}",
            {
                "alpha": p.alpha,
                "bound": a_need,
                "h_lower": h_low,
                "h_upper": h_up,
                "lambda_2": lam2,
                "eta": eta,
            },
        )
    )
    b_need = max(1.0, 7 * p.alpha**2 * lam_n**2 / lam2**2)
    conds.append(
        Condition(
            f"Lemma 1: beta >= {_fmt(b_need)}",
            p.beta >= b_need,
            f"beta = {_fmt(p.beta)}; max(1, 7 alpha^2 lambda_N^2 / lambda_2^2) with "
            f"lambda_2 = {_fmt(lam2)}, lambda_N = {_fmt(lam_n)}",
            {"beta": p.beta, "bound": b_need, "lambda_2": lam2, "lambda_N": lam_n},
        )
    )
    lam_p = max(a.gains.lambda_max_P for a in scenario.agents)
    if p.comm_mode == "event":
        gc_need = min(1.0, eta / 2) if p.eta is not None else 1.0
        conds.append(
            Condition(
                f"Theorem 1: 0 < gamma_comm < {_fmt(gc_need)}",
                0 < p.gamma_comm < gc_need,
                f"gamma_comm = {_fmt(p.gamma_comm)}; min(1, eta/2), {eta_note}",
                {"gamma_comm": p.gamma_comm, "bound": gc_need},
            )
        )
        conds.append(
            Condition(
                "Theorem 1: c0_comm >= 0, c1_comm >= 0, c0_comm + c1_comm > 0",
                p.c0_comm >= 0 and p.c1_comm >= 0 and p.c0_comm + p.c1_comm > 0,
                f"c0_comm = {_fmt(p.c0_comm)}, c1_comm = {_fmt(p.c1_comm)}",
                {"c0_comm": p.c0_comm, "c1_comm": p.c1_comm},
            )
        )
        g_need = min(1.0, 1 / (2 * lam_p), p.gamma_comm)
        g_what = "min(1, 1/(2 max_i lambda_max(P_i)), gamma_comm)"
        conds.append(
            Condition(
                "Theorem 1: c0 >= c0_comm",
                p.c0 >= p.c0_comm,
                f"c0 = {_fmt(p.c0)}, c0_comm = {_fmt(p.c0_comm)}",
                {"c0": p.c0, "c0_comm": p.c0_comm},
            )
        )
    else:
        g_need = min(1.0, 1 / (2 * lam_p), eta)
        g_what = "min(1, 1/(2 max_i lambda_max(P_i)), eta) (Corollary 1, periodic communication)"
    if p.control_mode == "event":
        conds.append(
            Condition(
                f"Theorem 1: 0 < gamma < {_fmt(g_need)}",
                0 < p.gamma < g_need,
                f"gamma = {_fmt(p.gamma)}; {g_what}, max lambda_max(P_i) = {_fmt(lam_p)}",
                {"gamma": p.gamma, "bound": g_need, "lambda_max_P": lam_p},
            )
        )
        conds.append(
            Condition(
                "Theorem 1: c1 >= 0, c0 + c1 > 0",
                p.c0 >= 0 and p.c1 >= 0 and p.c0 + p.c1 > 0,
                f"c0 = {_fmt(p.c0)}, c1 = {_fmt(p.c1)}",
                {"c0": p.c0, "c1": p.c1},
            )
        )
    return AuditReport(scenario.name, interval, tuple(conds))
