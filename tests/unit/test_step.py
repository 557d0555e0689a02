"""Per-agent step: z integrator tolerance, hand-checked tick, trigger semantics."""

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.integrate

from etoc_plant_sim.cost import parse_cost
from etoc_plant_sim.errors import StepError
from etoc_plant_sim.scenario import scenario_from_dict
from etoc_plant_sim.step import (
    Z_RTOL,
    AgentStep,
    comm_error,
    control_error,
    control_law,
    fires,
    generator_update,
    integrate_z,
    linear_z_terms,
    plant_step,
    threshold,
)


@pytest.mark.parametrize("alpha", [1.0, 1000.0])
def test_integrate_z_meets_tolerance(alpha):
    c = parse_cost("s**2*log(1+s**2)+(s+1)**2")
    z1, _ = integrate_z(c.grad, alpha, 3.0, 1.7, 0.05, 0.05)
    sol = scipy.integrate.solve_ivp(
        lambda t, z: [-alpha * c.grad(z[0]) + 3.0],
        (0, 0.05),
        [1.7],
        method="Radau",
        rtol=1e-13,
        atol=1e-13,
    )
    assert z1 == pytest.approx(sol.y[0, -1], rel=100 * Z_RTOL, abs=100 * Z_RTOL)


@pytest.mark.parametrize("alpha", [1.0, 1000.0, 1e-9])
def test_the_exact_update_of_a_quadratic_cost_is_the_ode_solution(alpha):
    """``f = 1.3 (s - 0.4)^2``: ``f' = 2.6 s - 1.04``. One tick of the closed form against
    Dormand-Prince to 1e-10 and against Radau to 1e-13; ``alpha -> 0`` (phi -> h) too."""
    c = parse_cost("1.3 * (s - 0.4)**2")
    slope, offset = 2 * c.quadratic[0], c.quadratic[1]
    assert (slope, offset) == pytest.approx((2.6, -1.04))
    decay, phi, alpha_offset = (float(t) for t in linear_z_terms(alpha, slope, offset, 0.05))
    exact = decay * 1.7 + phi * (3.0 - alpha_offset)
    dopri, _ = integrate_z(c.grad, alpha, 3.0, 1.7, 0.05, 0.05)
    sol = scipy.integrate.solve_ivp(
        lambda t, z: [-alpha * c.grad(z[0]) + 3.0], (0, 0.05), [1.7],
        method="Radau", rtol=1e-13, atol=1e-13,
    )  # fmt: skip
    assert exact == pytest.approx(sol.y[0, -1], rel=1e-12, abs=1e-12)
    assert exact == pytest.approx(dopri, rel=100 * Z_RTOL, abs=100 * Z_RTOL)


def test_a_quadratic_cost_takes_the_exact_update_and_others_dormand_prince(two_agent):
    """The step's path per cost (the twin and the agents share the step)."""
    data = two_agent()  # two quadratic costs
    data["agents"][0]["cost"] = "s**2*log(1+s**2)+(s+1)**2"
    steps = _steps(scenario_from_dict(data))
    assert steps[1]._linear_z is None and steps[2]._linear_z is not None


def _steps(sc):
    return {a.id: AgentStep(a, sc.params, sc.in_weights(a.id)) for a in sc.agents}


def test_start_fires_both(two_agent):
    sc = scenario_from_dict(two_agent())
    s = _steps(sc)[1]
    out = s.start()
    a = sc.agent(1)
    assert out.tick == 0 and out.t == 0.0 and out.broadcast and out.control and out.seq == 1
    assert out.u == pytest.approx(float(a.gains.K1 @ a.x0) + a.gains.K2 * a.z0)
    assert s.broadcast_value == (a.z0, a.v0)


def test_hand_checked_tick(two_agent):
    sc = scenario_from_dict(two_agent(alpha=1.5, beta=2.0, c1_comm=100, c1=100))
    steps = _steps(sc)
    for s in steps.values():
        s.start()
    s1 = steps[1]
    a = sc.agent(1)
    u0 = s1.u
    out = s1.advance(0, {2: steps[2].broadcast_value})
    h, alpha, beta = 0.01, 1.5, 2.0
    cz = 1.0 * (0.0 - 1.0)
    cv = 0.0
    drive = -beta * cz - cv
    # z' = -alpha*2(z-1) + drive, exact: z_eq = 1 + drive/(2 alpha)
    z_eq = 1 + drive / (2 * alpha)
    z_exact = z_eq + (0.0 - z_eq) * math.exp(-2 * alpha * h)
    assert out.z == pytest.approx(z_exact, abs=1e-9)
    assert out.v == pytest.approx(0.0 + h * alpha * beta * cz, abs=1e-15)
    x_exact = math.exp(-h) * a.x0[0] + (1 - math.exp(-h)) * u0
    assert out.x[0] == pytest.approx(x_exact, abs=1e-14)
    assert out.tick == 1 and out.t == h
    assert out.comm_error == pytest.approx(math.hypot(out.z - 0.0, out.v - 0.0))
    assert out.comm_threshold == pytest.approx(100 * math.exp(-0.1 * h))
    assert not out.broadcast and out.seq == 1  # far below threshold
    assert not out.control and out.u == u0
    assert s1.broadcast_value == (0.0, 0.0)


def test_broadcast_iff_error_reaches_threshold(two_agent):
    sc = scenario_from_dict(two_agent(c1_comm=0.05, c1=0.05, gamma_comm=0.5, gamma=0.5))
    steps = _steps(sc)
    for s in steps.values():
        s.start()
    fired = 0
    for k in range(200):
        snap = {i: s.broadcast_value for i, s in steps.items()}
        for i, s in steps.items():
            seq_before = s.seq
            out = s.advance(k, {j: snap[j] for j in s.in_neighbours})
            assert out.broadcast == (out.comm_error >= out.comm_threshold)
            assert out.control == (out.control_error >= out.control_threshold)
            assert out.seq == seq_before + out.broadcast
            if out.broadcast:
                fired += 1
                assert s.broadcast_value == (out.z, out.v)
            if out.control:
                assert out.u == pytest.approx(
                    float(sc.agent(i).gains.K1 @ out.x) + sc.agent(i).gains.K2 * out.z
                )
    assert 0 < fired < 400


def test_periodic_fires_every_tick(two_agent):
    sc = scenario_from_dict(
        two_agent(c1_comm=1e9, c1=1e9, modes={"communication": "periodic", "control": "periodic"})
    )
    steps = _steps(sc)
    for s in steps.values():
        s.start()
    for k in range(10):
        snap = {i: s.broadcast_value for i, s in steps.items()}
        for s in steps.values():
            out = s.advance(k, {j: snap[j] for j in s.in_neighbours})
            assert out.broadcast and out.control and out.seq == k + 2


def test_protocol_errors(two_agent):
    sc = scenario_from_dict(two_agent())
    s = _steps(sc)[1]
    s.start()
    with pytest.raises(StepError, match="expected broadcasts from in-neighbours"):
        s.advance(0, {3: (0.0, 0.0)})
    with pytest.raises(StepError, match="at tick 0"):
        s.advance(5, {2: (0.0, 0.0)})
    with pytest.raises(StepError, match="start"):
        s.start()


def test_state_is_numpy_copy(two_agent):
    sc = scenario_from_dict(two_agent())
    s = _steps(sc)[2]
    out = s.start()
    out.x[0] = 99.0
    assert s.x[0] != 99.0
    assert isinstance(out.x, np.ndarray)


def test_output_types_are_plain(two_agent):
    sc = scenario_from_dict(two_agent())
    steps = _steps(sc)
    outs = [s.start() for s in steps.values()]
    outs.append(steps[1].advance(0, {2: steps[2].broadcast_value}))
    for out in outs:
        assert type(out.broadcast) is bool and type(out.control) is bool
        for f in ("y", "z", "v", "u", "comm_error", "comm_threshold", "control_error"):
            assert type(getattr(out, f)) is float, f
    with pytest.raises(dataclasses.FrozenInstanceError):
        outs[0].z = 1.0


def test_formulas_give_the_same_bits_on_one_agent_and_on_a_stack():
    """What lets the vectorised twin reproduce AgentStep to the last bit."""
    rng = np.random.default_rng(0)
    orders = [1, 2, 3, 2, 3]
    n, m = len(orders), max(orders)
    ad, bd, k1, x = (np.zeros((n, m, m)), np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m)))
    one = []
    for r, o in enumerate(orders):
        agent = (
            rng.normal(size=(o, o)),
            rng.normal(size=o),
            rng.normal(size=o),
            rng.normal(size=o),
        )
        ad[r, :o, :o], bd[r, :o], k1[r, :o], x[r, :o] = agent
        one.append(agent)
    z, v, zt, vt, u, k2 = rng.normal(size=(6, n))
    x_next = plant_step(ad, bd, x, u[:, None])
    u_new = control_law(k1, x, k2, z)
    err = comm_error(z, v, zt, vt)
    for r, (a, b, k, xr) in enumerate(one):
        assert np.array_equal(plant_step(a, b, xr, float(u[r])), x_next[r, : orders[r]])
        assert float(control_law(k, xr, float(k2[r]), float(z[r]))) == u_new[r]
        assert float(comm_error(*(float(q[r]) for q in (z, v, zt, vt)))) == err[r]
    drive, v_next = generator_update(10.0, 3.0, 0.01, v, zt, vt)
    assert (float(drive[1]), float(v_next[1])) == generator_update(
        10.0, 3.0, 0.01, float(v[1]), float(zt[1]), float(vt[1])
    )
    thr = threshold(0.0, 1.0, 0.5, 2.0)
    assert fires(err, thr, False).tolist() == [bool(fires(float(e), thr, False)) for e in err]
    assert fires(err, thr, True).all() and fires(control_error(u, u), 1e-300, False).sum() == 0


def test_step_module_imports_no_sympy_or_scipy():
    """Agent processes import the step; it must not pull the symbolic or scenario layers."""
    code = (
        "import sys, etoc_plant_sim.step; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('sympy', 'scipy')"
        " or m in ('etoc_plant_sim.scenario', 'etoc_plant_sim.cost')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
