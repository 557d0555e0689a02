"""Property tests: random plants, weight-balanced digraphs and quadratic costs converge."""

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from etoc_plant_sim.audit import audit
from etoc_plant_sim.graph import sym_laplacian_eigs
from etoc_plant_sim.plant import Plant, minimality, transmission_zero_det
from etoc_plant_sim.scenario import scenario_from_dict
from etoc_plant_sim.twin import run_twin_vectorised

POLES = [-2.0, -2.5, -3.0]
SETTINGS = settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


@st.composite
def plants(draw):
    """Controllable canonical form; a transmission zero at 0 iff c[0] = 0, so keep |c[0]| >= 0.5."""
    n = draw(st.integers(1, 3))
    coef = draw(st.lists(st.floats(-2, 2), min_size=n, max_size=n))
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = coef
    b = np.zeros(n)
    b[-1] = draw(st.floats(0.5, 2))
    c = np.array(draw(st.lists(st.floats(-2, 2), min_size=n, max_size=n)))
    c[0] = draw(st.sampled_from([-1, 1])) * draw(st.floats(0.5, 2))
    p = Plant(a, b, c)
    assume(minimality(p) == (n, n))
    assume(abs(transmission_zero_det(a, b, c)) > 0.2)
    k1 = -np.asarray(control.place(a, b.reshape(n, 1), POLES[:n])).reshape(-1)
    return {"A": a.tolist(), "B": b.tolist(), "C": c.tolist(), "K1": k1.tolist()}


@st.composite
def balanced_digraphs(draw, n):
    """Directed ring plus disjoint-edge extra cycles, unit weights: balanced, strongly connected."""
    edges = {(k + 1, (k + 1) % n + 1) for k in range(n)}
    for _ in range(draw(st.integers(0, 2))):
        cyc = draw(st.permutations(range(1, n + 1)))[: draw(st.integers(2, n))]
        new = {(cyc[k], cyc[(k + 1) % len(cyc)]) for k in range(len(cyc))}
        if not new & edges:
            edges |= new
    return [[j, i, 1.0] for j, i in sorted(edges)]


def _scenario(plant_list, edges, quads, params):
    agents = [
        dict(id=k + 1, cost=f"{q[0]} / 2 * (s - ({q[1]}))**2", **pl)
        for k, (pl, q) in enumerate(zip(plant_list, quads, strict=True))
    ]
    return scenario_from_dict(
        {
            "agents": agents,
            "graph": {"edges": edges},
            "params": params,
            "initial": {"seed": 3, "range": [-2, 2]},
        }
    )


quad = st.tuples(st.floats(0.5, 2.0), st.floats(-3, 3))


@pytest.mark.slow  # left out of the fast subset (README: Tests)
@SETTINGS
@given(data=st.data(), n=st.integers(2, 5))
def test_periodic_modes_converge(data, n):
    plant_list = [data.draw(plants()) for _ in range(n)]
    edges = data.draw(balanced_digraphs(n))
    quads = data.draw(st.lists(quad, min_size=n, max_size=n))
    # beta from Lemma 1's bound for this digraph (alpha = 1): a small beta relative to
    # alpha^2 can make the generator unstable on directed rings
    w = np.zeros((n, n))
    for j, i, a in edges:
        w[i - 1, j - 1] = a
    lam2, lam_n = sym_laplacian_eigs(w)
    beta = max(1.0, 7 * lam_n**2 / lam2**2)
    params = {
        "alpha": 1,
        "beta": beta,
        "c0": 0,
        "c1": 1,
        "gamma": 0.5,
        "c0_comm": 0,
        "c1_comm": 1,
        "gamma_comm": 0.5,
        "h": 0.25 / (beta * lam_n),
        "duration": 30,
        "modes": {"communication": "periodic", "control": "periodic"},
    }
    sc = _scenario(plant_list, edges, quads, params)
    ys = sum(a * b for a, b in quads) / sum(a for a, _ in quads)
    assert abs(sc.y_star - ys) < 1e-10
    r = run_twin_vectorised(sc, sample_every=0, record_events=False)
    assert max(abs(r.final[i]["z"] - ys) for i in r.agent_ids) < 1e-4
    assert r.max_abs_error < 1e-3


@settings(
    max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
@pytest.mark.slow  # left out of the fast subset (README: Tests)
@given(data=st.data())
def test_event_modes_converge_with_theorem1_parameters(data):
    """Two agents 1 <-> 2 (lambda_2 = lambda_N = 2) so Lemma 1's beta bound is affordable."""
    plant_list = [data.draw(plants()) for _ in range(2)]
    quads = data.draw(
        st.lists(st.tuples(st.floats(1.0, 1.1), st.floats(-2, 2)), min_size=2, max_size=2)
    )
    edges = [[1, 2, 1.0], [2, 1, 1.0]]
    h_up, h_low = max(q[0] for q in quads), min(q[0] for q in quads)
    alpha = max(1.0, 2 * 2.0 / min(h_low, 2.0), 6 * h_up**2 / (h_low * 2.0)) * 1.01
    beta = 7 * alpha**2 * 1.01
    params = {
        "alpha": alpha,
        "beta": beta,
        "c0": 0,
        "c1": 0.1,
        "gamma": 0.1,
        "c0_comm": 0,
        "c1_comm": 0.1,
        "gamma_comm": 0.9,
        "eta": 2.0,
        "h": 0.3 / (beta * 2.0),
        "duration": 1.0,
        "modes": {"communication": "event", "control": "event"},
        "audit_interval": [-5, 5],
    }
    sc = _scenario(plant_list, edges, quads, params)
    lam_p = max(a.gains.lambda_max_P for a in sc.agents)
    gamma = 0.5 * min(1.0, 1 / (2 * lam_p))
    duration = min(20.0, 4.0 / gamma)
    sc = sc.with_params(gamma=gamma, duration=duration)
    report = audit(sc)
    assert report.all_hold, report.failing()
    r = run_twin_vectorised(sc, sample_every=0, record_events=False)
    bound = 0.05
    assert r.max_abs_error < bound
    n_ticks = sc.params.n_ticks
    assert sum(r.comm_counts.values()) < 2 * (n_ticks + 1)
    assert sum(r.control_counts.values()) < 0.5 * 2 * (n_ticks + 1)
