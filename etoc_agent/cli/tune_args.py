"""``etoc tune``'s arguments, apart from the command (``tune_cmd``) so that building
``etoc``'s parser imports neither scipy nor sympy: every ``etoc`` command, ``etoc keys``
(twice per ``launch.sh``) among them, paid 1.6 s of imports for them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from etoc_plant_sim.tune_bounds import DEFAULT_BOUNDS, TUNABLE

__all__ = ["add_parser"]


def add_parser(sub: Any) -> None:
    """The ``tune`` subcommand's arguments (numbers checked in :func:`run`, one line each)."""
    bounds = ", ".join(f"{n} [{lo:g}, {hi:g}]" for n, (lo, hi) in DEFAULT_BOUNDS.items())
    tun = sub.add_parser(
        "tune",
        help="search trigger parameters for the fewest broadcasts to a tolerance",
        description=(
            "A local search from the scenario's own parameters plus global Halton points, "
            f"in batches through a fast batched evaluator, over log-uniform bounds: {bounds}. "
            "The best few are checked by the reference twin, whose figures are written."
        ),
    )
    tun.add_argument("scenario", help="scenario YAML file")
    tun.add_argument("--tol", required=True, help="tolerance on max_i |y_i - y*|")
    tun.add_argument("--horizon", required=True, help="time T (s) by which a run must settle")
    tun.add_argument("--seeds", default="1", help="initial conditions K (default 1)")
    tun.add_argument("--budget", default="200", help="at most N evaluations (default 200)")
    tun.add_argument("--theorem", action="store_true", help="meet Theorem 1's conditions")
    tun.add_argument("--free", default=",".join(TUNABLE), help="parameters to vary")
    tun.add_argument("--seed", default="0", help="optimiser seed (default 0)")
    tun.add_argument("--workers", default="2", help="processes (default 2)")
    tun.add_argument("--out", type=Path, help="write the tuned scenario YAML here")
    tun.add_argument("--plot", type=Path, metavar="DIR", help="write trials.png into DIR")
    tun.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    tun.add_argument("--time-limit", metavar="S", help="stop searching after about S seconds")
    tun.add_argument(
        "--max-control-ratio",
        metavar="R",
        help="control updates to settling at most R x those of the scenario's own params",
    )
    tun.add_argument(
        "--pareto", action="store_true", help="show the broadcasts / control updates front"
    )
