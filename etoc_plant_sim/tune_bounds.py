"""The tuner's parameters and their search bounds, apart from the search itself so that
``etoc``'s parser (which names them in ``etoc tune --help``) can be built without
importing scipy and sympy: every ``etoc`` command paid 1.6 s for them, and
``launch.sh`` runs ``etoc keys`` twice per launch."""

from __future__ import annotations

__all__ = ["DEFAULT_BOUNDS", "TUNABLE"]

TUNABLE = ("alpha", "beta", "c1", "gamma", "c1_comm", "gamma_comm")
# Log-uniform search bounds. beta * lambda_N * h must stay well below 2 for the held
# coupling to be stable (lambda_N = 2.78 for the paper's graph: beta <= 50 at h = 10 ms
# gives 1.4); alpha above 20 makes the paper's stiff costs need many z substeps per tick.
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "alpha": (0.1, 20.0),
    "beta": (0.5, 50.0),
    "c1": (1e-3, 10.0),
    "gamma": (1e-2, 2.0),
    "c1_comm": (1e-3, 10.0),
    "gamma_comm": (1e-2, 2.0),
}
