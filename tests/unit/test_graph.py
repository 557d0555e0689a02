"""Graph construction, Laplacian, Assumption 2 checks, Sym(L) eigenvalues."""

import numpy as np
import pytest

from etoc_plant_sim.errors import GraphError
from etoc_plant_sim.graph import Graph, check_assumption2, is_strongly_connected, sym_laplacian_eigs

PAPER_EDGES = [(1, 2, 1.0), (3, 1, 1.0), (2, 3, 1.0), (3, 4, 1.0), (4, 3, 1.0)]


def test_paper_graph():
    g = Graph.from_edges([4, 2, 3, 1], PAPER_EDGES)
    assert g.ids == (1, 2, 3, 4)
    assert g.in_weights(3) == {2: 1.0, 4: 1.0}
    assert g.in_weights(1) == {3: 1.0}
    lap = g.L
    np.testing.assert_array_equal(lap.sum(axis=1), 0)
    assert lap[2, 2] == 2 and lap[2, 1] == -1
    check_assumption2(g)
    lam2, lam_n = sym_laplacian_eigs(g.W)
    assert lam2 == pytest.approx(0.719224, abs=1e-6)
    assert lam_n == pytest.approx(2.780776, abs=1e-6)


def test_not_strongly_connected():
    g = Graph.from_edges([1, 2, 3], [(1, 2, 1.0), (2, 3, 1.0)])
    assert not is_strongly_connected(g.W)
    with pytest.raises(GraphError, match="strongly connected"):
        check_assumption2(g)


def test_not_balanced():
    g = Graph.from_edges([1, 2, 3], [(1, 2, 1.0), (2, 3, 1.0), (3, 1, 1.0), (1, 3, 2.0)])
    with pytest.raises(GraphError, match=r"weight-balanced .* in-degree"):
        check_assumption2(g)


@pytest.mark.parametrize(
    ("edges", "msg"),
    [
        ([(1, 9, 1.0)], "unknown agent 9"),
        ([(1, 1, 1.0)], "self-loop"),
        ([(1, 2, 1.0), (1, 2, 1.0)], "duplicate"),
        ([(1, 2, -1.0)], "weight > 0"),
    ],
)
def test_bad_edges(edges, msg):
    with pytest.raises(GraphError, match=msg):
        Graph.from_edges([1, 2], edges)
