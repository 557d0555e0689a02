"""Per-agent step: z integrator tolerance, hand-checked tick, trigger semantics."""

import math

import numpy as np
import pytest
import scipy.integrate

from etoc_plant_sim.cost import parse_cost
from etoc_plant_sim.errors import StepError
from etoc_plant_sim.scenario import scenario_from_dict
from etoc_plant_sim.step import Z_RTOL, AgentStep, integrate_z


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
