"""Communication digraph: edges ``j -> i`` (i receives j), Laplacian, Assumption 2 checks."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import networkx as nx
import numpy as np

from .errors import GraphError

__all__ = [
    "BALANCE_TOL",
    "Graph",
    "balance_defect",
    "check_assumption2",
    "is_strongly_connected",
    "laplacian",
    "sym_laplacian_eigs",
]

BALANCE_TOL = 1e-9  # |in-degree - out-degree| allowed per node, relative to max weight


@dataclass(frozen=True, eq=False)
class Graph:
    """Weighted digraph over agent ids; ``W[i, j] = a_ij > 0`` iff i receives j.

    Rows/columns follow ``ids`` (ascending agent ids).
    """

    ids: tuple[int, ...]
    W: np.ndarray

    @classmethod
    def from_edges(cls, ids: Sequence[int], edges: Sequence[tuple[int, int, float]]) -> Graph:
        """Build from ``(j, i, a_ij)`` triples; duplicates, self-loops, unknown ids raise."""
        order = tuple(sorted(ids))
        index = {a: k for k, a in enumerate(order)}
        w = np.zeros((len(order), len(order)))
        for j, i, weight in edges:
            for end in (j, i):
                if end not in index:
                    raise GraphError(f"graph.edges: edge {j} -> {i} names unknown agent {end}")
            if i == j:
                raise GraphError(f"graph.edges: self-loop {j} -> {i} is not allowed")
            if not weight > 0 or not np.isfinite(weight):
                raise GraphError(f"graph.edges: edge {j} -> {i}: expected weight > 0, got {weight}")
            if w[index[i], index[j]] != 0.0:
                raise GraphError(f"graph.edges: duplicate edge {j} -> {i}")
            w[index[i], index[j]] = float(weight)
        return cls(ids=order, W=w)

    def in_weights(self, agent: int) -> dict[int, float]:
        """``{j: a_ij}`` for the in-neighbours j of ``agent``, ascending j."""
        row = self.W[self.ids.index(agent)]
        return {self.ids[k]: float(row[k]) for k in range(len(self.ids)) if row[k] != 0.0}

    @property
    def L(self) -> np.ndarray:
        """Laplacian ``diag(W 1) - W``."""
        return laplacian(self.W)

    def edges(self) -> list[tuple[int, int, float]]:
        """``(j, i, a_ij)`` for every edge ``j -> i``."""
        n = len(self.ids)
        return [
            (self.ids[j], self.ids[i], float(self.W[i, j]))
            for i in range(n)
            for j in range(n)
            if self.W[i, j] != 0.0
        ]


def laplacian(w: np.ndarray) -> np.ndarray:
    """``L = diag(W 1) - W`` (row sums are in-degrees)."""
    return np.diag(w.sum(axis=1)) - w


def is_strongly_connected(w: np.ndarray) -> bool:
    """Strong connectivity of the digraph with adjacency ``W`` (edge j -> i iff W[i, j] > 0)."""
    g = nx.DiGraph()
    g.add_nodes_from(range(w.shape[0]))
    g.add_edges_from((j, i) for i, j in zip(*np.nonzero(w), strict=True))
    return w.shape[0] > 0 and nx.is_strongly_connected(g)


def balance_defect(w: np.ndarray) -> float:
    """``max_i |in-degree_i - out-degree_i|`` (0 for a weight-balanced digraph)."""
    return float(np.max(np.abs(w.sum(axis=1) - w.sum(axis=0)))) if w.size else 0.0


def check_assumption2(graph: Graph, source: str = "graph") -> None:
    """Raise ``GraphError`` unless the graph is strongly connected and weight-balanced."""
    if not is_strongly_connected(graph.W):
        raise GraphError(
            f"{source}: expected a strongly connected digraph (Assumption 2), got one that is not"
        )
    scale = max(1.0, float(np.max(graph.W)))
    defect = balance_defect(graph.W)
    if defect > BALANCE_TOL * scale:
        ins, outs = graph.W.sum(axis=1), graph.W.sum(axis=0)
        k = int(np.argmax(np.abs(ins - outs)))
        raise GraphError(
            f"{source}: expected a weight-balanced digraph (Assumption 2), got agent "
            f"{graph.ids[k]} with in-degree {ins[k]:g} != out-degree {outs[k]:g}"
        )


def sym_laplacian_eigs(w: np.ndarray | Mapping) -> tuple[float, float]:
    """``(lambda_2, lambda_N)`` of ``Sym(L) = (L + L^T)/2``."""
    lap = laplacian(np.asarray(w))
    eig = np.sort(np.linalg.eigvalsh(0.5 * (lap + lap.T)))
    return (float(eig[1]) if eig.size > 1 else 0.0), float(eig[-1])
