"""Gains, regulator equations, Lyapunov P and exact ZOH."""

import numpy as np
import pytest
import scipy.integrate

from etoc_plant_sim.errors import ModelError
from etoc_plant_sim.plant import Plant, design_gains, lyapunov_p, regulator_equations, zoh

PAPER = {
    1: ([[1]], [1], [1], [-2.4142], 1.4142),
    2: ([[0, 1], [-1, 0]], [0, 1], [1, 0], [-0.4142, -1.3522], 1.4142),
    3: (
        [[0, 1, 0], [-1, 0, 1], [2, 0, 1]],
        [0, 0, 1],
        [1, 0, 0],
        [-2.7331, -2.3372, -3.5835],
        3.3166,
    ),
    4: ([[0, 1], [0, 0]], [0, 1], [1, 0], [-1.0, -1.7321], 1.0),
}


@pytest.mark.parametrize("agent", sorted(PAPER))
def test_printed_gains_reproduced_to_4_decimals(agent):
    a, b, c, k1, k2 = PAPER[agent]
    g = design_gains(Plant(a, b, c))
    np.testing.assert_array_equal(np.round(g.K1, 4), k1)
    assert round(g.K2, 4) == k2
    assert g.K1_from_lqr


def test_printed_agent3_rejected():
    plant = Plant([[0, 1, 0], [-1, 0, 1], [2, 0, 1]], [0, 1, 1], [0, 1, 0])
    with pytest.raises(ModelError, match=r"agent 3: regulator equations .* singular"):
        design_gains(plant, agent="agent 3")


def test_regulator_solution_satisfies_equations():
    a, b, c, *_ = PAPER[3]
    x, u = regulator_equations(np.array(a, float), np.array(b, float), np.array(c, float))
    np.testing.assert_allclose(np.array(a) @ x + np.array(b) * u, 0, atol=1e-12)
    assert np.array(c) @ x == pytest.approx(1.0)


def test_given_unstable_k1_rejected():
    with pytest.raises(ModelError, match="not Hurwitz"):
        design_gains(Plant([[1]], [1], [1]), np.array([0.5]))


def test_given_k1_wrong_size_rejected():
    with pytest.raises(ModelError, match="K1 has 1 entries; expected 2"):
        design_gains(Plant([[0, 1], [0, 0]], [0, 1], [1, 0]), np.array([-1.0]))


def test_lyapunov_residual():
    a, b, c, *_ = PAPER[2]
    g = design_gains(Plant(a, b, c))
    ah = np.array(a) + np.outer(b, g.K1)
    p = lyapunov_p(ah)
    np.testing.assert_allclose(ah.T @ p + p @ ah, -2 * np.eye(2), atol=1e-12)
    assert g.lambda_max_P == pytest.approx(np.max(np.linalg.eigvalsh(p)))


@pytest.mark.parametrize("agent", sorted(PAPER))
def test_zoh_matches_solve_ivp(agent):
    a, b, _c, *_ = PAPER[agent]
    a, b = np.array(a, float), np.array(b, float)
    h, u = 0.37, -1.3
    x0 = np.linspace(-1, 2, a.shape[0])
    ad, bd = zoh(a, b, h)
    sol = scipy.integrate.solve_ivp(
        lambda t, x: a @ x + b * u, (0, h), x0, rtol=1e-12, atol=1e-14, method="DOP853"
    )
    np.testing.assert_allclose(ad @ x0 + bd * u, sol.y[:, -1], rtol=1e-10, atol=1e-12)


def test_zoh_cached_per_h():
    p = Plant([[0, 1], [0, 0]], [0, 1], [1, 0])
    first = p.discretise(0.01)
    assert p.discretise(0.01) is first
    assert p.discretise(0.02) is not first


def test_lqr_gain_equals_python_controls_bit_for_bit():
    """The gains behind every published event count came from control.lqr; the scipy
    formulation that replaced it (no 0.7 s import) must not move them in the last bit."""
    import control

    from etoc_plant_sim.plant import lqr_gain, minimality

    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 4, 6):
        for _ in range(20):
            a = rng.normal(size=(n, n))
            b = rng.normal(size=n)
            c = rng.normal(size=n)
            k, _, _ = control.lqr(a, b.reshape(n, 1), np.eye(n), np.eye(1))
            assert np.array_equal(lqr_gain(a, b), -np.asarray(k, dtype=float).reshape(-1))
            ranks = (
                np.linalg.matrix_rank(control.ctrb(a, b.reshape(n, 1))),
                np.linalg.matrix_rank(control.obsv(a, c.reshape(1, n))),
            )
            assert minimality(Plant(a, b, c)) == ranks
    # A chain of integrators, as in the paper's example: uncontrollable from the top.
    a = np.diag([1.0, 1.0], k=1)
    assert minimality(Plant(a, np.array([1.0, 0, 0]), np.array([1.0, 0, 0]))) == (1, 3)
