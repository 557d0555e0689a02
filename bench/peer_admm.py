"""The second peer: DISROPT's consensus ADMM (``disropt.algorithms.admm.ADMM``).

Not like for like, and more so than gradient tracking: ADMM needs an undirected graph,
so it runs on the bench digraph's edges taken both ways (each agent's neighbours are its
in- and out-neighbours). Each iteration has two dependent rounds per agent (``x_i`` with
the duals ``lambda_ij``, then ``z_i``), plus one ``z`` round to start: a "message" is one
round's send to all neighbours, so ``messages = 2 k + 1`` after ``k`` iterations. DISROPT
makes three point-to-point exchanges per neighbour per iteration (x, lambda, z): also
reported.

The local step of DISROPT's ADMM is ``x_i = argmin f_i(x) + x sum_j lambda_ij + rho/2
sum_j (x - z_j)^2`` over ``j`` in ``N_i`` and ``i``. DISROPT hands it to a generic solver
(cvxpy), which cannot take the scenarios' cost strings; here it is the root of the strictly
increasing ``f_i'(x) + sum_j lambda_ij + rho sum_j (x - z_j)``, found by bracketed Newton
(``local_argmin``), in DISROPT's own ``ADMM`` loop (``DisroptADMM``) and in the vectorised
single-process version (``consensus_admm``) that tunes the penalty.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PENALTIES", "consensus_admm", "local_argmin", "stacked_hessian", "undirected"]

# The penalty grid (rho): measured on the four bench cases, the best lay in 0.5-2 and the
# ends of the grid took 10-100 times as many iterations.
PENALTIES = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0)


def stacked_hessian(costs):
    """``s -> [f_i''(s_i)]``, one numpy call per distinct cost text (as the gradient)."""
    rows: dict[str, list[int]] = {}
    for k, c in enumerate(costs):
        rows.setdefault(c.text, []).append(k)
    groups = [(np.array(ks), costs[ks[0]].hess_np) for ks in rows.values()]

    def hess(s: np.ndarray) -> np.ndarray:
        out = np.empty(len(costs))
        for ks, h in groups:
            out[ks] = h(s[ks])
        return out

    return hess


def undirected(lap: np.ndarray) -> np.ndarray:
    """The 0/1 adjacency of the digraph's edges taken both ways (no self loops)."""
    a = (np.abs(np.asarray(lap, dtype=float)) > 0) & ~np.eye(lap.shape[0], dtype=bool)
    return (a | a.T).astype(float)


def local_argmin(grad, hess, lin, rho_deg, centre, x0, iterations: int = 60) -> np.ndarray:
    """Per agent, the root of ``grad(x) + lin + rho_deg x - centre`` (strictly increasing).

    Newton from ``x0`` kept inside a bracket (bisection when a step leaves it), so a cost
    with a steep gradient (exp) cannot throw it out; all agents at once."""
    x = np.asarray(x0, dtype=float).copy()

    def g(s):
        return grad(s) + lin + rho_deg * s - centre

    # The quadratic part alone puts the root within |grad(x_q)| / rho_deg of x_q.
    xq = (centre - lin) / rho_deg
    width = np.abs(grad(xq)) / rho_deg + 1e-12
    lo, hi = xq - width, xq + width
    for _ in range(80):  # widen until g(lo) <= 0 <= g(hi) (a convex f keeps it finite)
        glo, ghi = g(lo), g(hi)
        bad_lo, bad_hi = ~(glo <= 0), ~(ghi >= 0)
        if not (bad_lo.any() or bad_hi.any()):
            break
        lo = np.where(bad_lo, lo - 2 * width, lo)
        hi = np.where(bad_hi, hi + 2 * width, hi)
        width = 2 * width
    x = np.clip(x, lo, hi)
    for _ in range(iterations):
        gx = g(x)
        lo, hi = np.where(gx < 0, x, lo), np.where(gx > 0, x, hi)
        with np.errstate(all="ignore"):
            step = x - gx / (hess(x) + rho_deg)
        inside = np.isfinite(step) & (step > lo) & (step < hi)
        new = np.where(inside, step, 0.5 * (lo + hi))
        if np.all(np.abs(new - x) <= 1e-15 * (1 + np.abs(x))):
            return new
        x = new
    return x


def consensus_admm(adj, grad, hess, x0, rho: float, iterations: int) -> np.ndarray:
    """DISROPT's ADMM for all agents at once; rows: ``x`` after each iteration (row 0 x_0).

    ``M[i, j] = lambda_ij`` on ``N_i`` and ``i`` (zero at the start), ``z_0 = x_0``: the
    initial values DISROPT's users give. Per iteration: the local argmin, then
    ``z_i = mean(x_j) + sum_j lambda_ji / (rho (d_i + 1))``, then ``lambda_ij += rho (x_i -
    z_j)``."""
    adj = np.asarray(adj, dtype=float)
    n = adj.shape[0]
    closed = adj + np.eye(n)  # N_i and i
    deg1 = closed.sum(axis=1)
    z = np.asarray(x0, dtype=float).copy()
    x = z.copy()
    lam = np.zeros((n, n))
    out = np.empty((iterations + 1, n))
    out[0] = z
    for k in range(iterations):
        x = local_argmin(grad, hess, lam.sum(axis=1), rho * deg1, rho * (closed @ z), x)
        z = (closed @ x) / deg1 + lam.sum(axis=0) / (rho * deg1)
        lam += rho * closed * (x[:, None] - z[None, :])
        out[k + 1] = x
        if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > 1e12:
            out[k + 1 :] = np.nan
            break
    return out


def disropt_admm_class():
    """DISROPT's ``ADMM`` with the local step by ``local_argmin`` (its ``pb.solve()`` needs
    cvxpy-expressible costs); the exchanges and the updates are DISROPT's own."""
    from disropt.algorithms.admm import ADMM

    class DisroptADMM(ADMM):
        def __init__(self, agent, initial_lambda, initial_z, grad, hess, enable_log=False):
            super().__init__(agent, initial_lambda, initial_z, enable_log)
            self._grad, self._hess = grad, hess

        def iterate_run(self, rho: float, **kwargs):
            nbrs = self.agent.in_neighbors
            # (1, 1) arrays: numpy 2.4's float() takes 0-d arrays only, .item() any size 1
            centre = rho * (sum(self.z_neigh[j].item() for j in nbrs) + self.z.item())
            lin = sum(self.lambd.values()).item()
            start = self.z if self.x is None else self.x
            x = local_argmin(
                self._grad, self._hess, lin, rho * (self.degree + 1), centre,
                np.ravel(start)[:1],
            )  # fmt: skip
            x = np.reshape(x, self.x_shape)
            x_neigh = self.agent.neighbors_exchange(x)
            lambda_neigh = self.agent.neighbors_exchange(self.lambd, dict_neigh=True)
            z = (sum(x_neigh.values()) + x) / (self.degree + 1) + (
                sum(lambda_neigh.values()) + self.lambd[self.agent.id]
            ) / (rho * (self.degree + 1))
            z_neigh = self.agent.neighbors_exchange(z)
            self._update_local_solution(x, z, z_neigh, rho, **kwargs)

    return DisroptADMM
