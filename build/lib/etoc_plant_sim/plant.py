"""LTI SISO plants: gains (LQR, regulator equations, K2), Lyapunov P, exact ZOH stepping.

No python-control at run time: importing it cost the supervisor 0.7 s of its 1.4 s
plan resolution (``python -X importtime``, most of it matplotlib and scipy.signal), and
the supervisor resolves the plan on the start-up's critical path. ``lqr_gain`` runs the
operations python-control 0.10's ``lqr`` runs without slycot, so the gains are the same
bit for bit (``tests/test_plant.py`` compares them with ``control.lqr``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .errors import ModelError

__all__ = [
    "Gains",
    "Plant",
    "design_gains",
    "lqr_gain",
    "lyapunov_p",
    "minimality",
    "regulator_equations",
    "transmission_zero_det",
    "zoh",
]

HURWITZ_MARGIN = 1e-9  # max Re(eig(A + B K1)) must be below -HURWITZ_MARGIN


def zoh(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation through expm of the augmented matrix.

    ``expm([[A, B], [0, 0]] h) = [[Ad, Bd], [0, 1]]`` gives ``x+ = Ad x + Bd u`` exactly for
    a held ``u``, without inverting ``A`` (which may be singular, e.g. integrators).
    """
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n] = b
    e = scipy.linalg.expm(m * h)
    return np.ascontiguousarray(e[:n, :n]), np.ascontiguousarray(e[:n, n])


@dataclass(eq=False)
class Plant:
    """``x' = A x + B u``, ``y = C x`` with a per-step-size cache of the ZOH matrices."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    _cache: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.A = np.atleast_2d(np.asarray(self.A, dtype=float))
        self.B = np.asarray(self.B, dtype=float).reshape(-1)
        self.C = np.asarray(self.C, dtype=float).reshape(-1)

    @property
    def order(self) -> int:
        """State dimension n_i."""
        return int(self.A.shape[0])

    def discretise(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """ZOH matrices ``(Ad, Bd)`` for step ``h``, computed once per distinct ``h``."""
        key = float(h)
        if key not in self._cache:
            self._cache[key] = zoh(self.A, self.B, key)
        return self._cache[key]

    def output(self, x: np.ndarray) -> float:
        """``y = C x``."""
        return float(self.C @ x)


@dataclass(frozen=True, eq=False)
class Gains:
    """Controller gains of one agent: ``u = K1 x + K2 z`` and the Lyapunov data of Theorem 1."""

    K1: np.ndarray
    K2: float
    X: np.ndarray
    U: float
    P: np.ndarray
    lambda_max_P: float
    K1_from_lqr: bool


def lqr_gain(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """LQR gain with Q = I, R = 1, in the paper's sign convention ``u = K1 x``."""
    n = a.shape[0]
    # As python-control's lqr -> care(method="scipy"): the stabilising solution X of the
    # continuous-time ARE, then K = R^-1 B^T X.
    a2 = np.array(a, ndmin=2, dtype=float)
    b2 = np.array(b.reshape(n, 1), ndmin=2, dtype=float)
    r = np.eye(1)
    x = scipy.linalg.solve_continuous_are(a2, b2, np.eye(n), r)
    k = np.linalg.solve(r, b2.T @ x)
    return -np.asarray(k, dtype=float).reshape(-1)


def transmission_zero_det(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """``det [[A, B], [C, 0]]``; zero iff a transmission zero sits at the origin (SISO)."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n] = b
    m[n, :n] = c
    return float(np.linalg.det(m))


def regulator_equations(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, *, agent: object = "plant"
) -> tuple[np.ndarray, float]:
    """Solve ``0 = A X + B U``, ``1 = C X`` for ``(X, U)``; singular -> ``ModelError``."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n] = b
    m[n, :n] = c
    rhs = np.zeros(n + 1)
    rhs[n] = 1.0
    cond = np.linalg.cond(m)
    if not np.isfinite(cond) or cond > 1e12:
        raise ModelError(
            f"{agent}: regulator equations 0 = A X + B U, 1 = C X are singular "
            f"(det [[A, B], [C, 0]] = {transmission_zero_det(a, b, c):.3g}: transmission zero "
            "at the origin, Assumption 3 violated); expected a nonsingular system"
        )
    sol = np.linalg.solve(m, rhs)
    return sol[:n], float(sol[n])


def lyapunov_p(a_hat: np.ndarray) -> np.ndarray:
    """P of ``Ahat^T P + P Ahat = -2 I`` (scipy solves ``a X + X a^H = q``)."""
    n = a_hat.shape[0]
    p = scipy.linalg.solve_continuous_lyapunov(a_hat.T, -2.0 * np.eye(n))
    return 0.5 * (p + p.T)


def design_gains(plant: Plant, k1: np.ndarray | None = None, *, agent: object = "plant") -> Gains:
    """Gains of the embedded design: K1 (LQR unless given), (X, U), K2 = U - K1 X, P."""
    a, b, c = plant.A, plant.B, plant.C
    x_reg, u_reg = regulator_equations(a, b, c, agent=agent)
    from_lqr = k1 is None
    k1v = lqr_gain(a, b) if k1 is None else np.asarray(k1, dtype=float).reshape(-1)
    if k1v.shape != (plant.order,):
        raise ModelError(
            f"{agent}: K1 has {k1v.size} entries; expected {plant.order} (the plant order)"
        )
    a_hat = a + np.outer(b, k1v)
    re_max = float(np.max(np.linalg.eigvals(a_hat).real))
    if not re_max < -HURWITZ_MARGIN:
        raise ModelError(
            f"{agent}: A + B K1 is not Hurwitz (max Re eig = {re_max:.6g}); "
            "expected a stabilising K1"
        )
    k2 = float(u_reg - k1v @ x_reg)
    p = lyapunov_p(a_hat)
    return Gains(
        K1=k1v,
        K2=k2,
        X=x_reg,
        U=u_reg,
        P=p,
        lambda_max_P=float(np.max(np.linalg.eigvalsh(p))),
        K1_from_lqr=from_lqr,
    )


def minimality(plant: Plant) -> tuple[int, int]:
    """Ranks of the controllability and observability matrices (minimal iff both = n)."""
    a, b, c = plant.A, plant.B, plant.C
    n = plant.order
    ctrb = np.empty((n, n))  # [B, AB, ..., A^(n-1) B]
    obsv = np.empty((n, n))  # [C; CA; ...; C A^(n-1)]
    ctrb[:, 0], obsv[0] = b, c
    for k in range(1, n):
        ctrb[:, k] = a @ ctrb[:, k - 1]
        obsv[k] = obsv[k - 1] @ a
    return int(np.linalg.matrix_rank(ctrb)), int(np.linalg.matrix_rank(obsv))
