"""For ``scripts/launch.sh``: check the scenario and group its agents into processes.

``python -m etoc_agent.launch_plan SCENARIO K`` prints one line per agent process, the
comma-separated ids of the agents it hosts (at most K each), or one error line and
exit status 2.
"""

from __future__ import annotations

import sys

from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.scenario import load_scenario


def groups(ids: list[int], per_process: int) -> list[list[int]]:
    return [ids[n : n + per_process] for n in range(0, len(ids), per_process)]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    try:
        path, per_process = args[0], int(args[1])
        if per_process < 1:
            raise ValueError
    except (IndexError, ValueError):
        print(
            "launch.sh: error: --agents-per-process: expected a positive integer", file=sys.stderr
        )
        return 2
    try:
        scenario = load_scenario(path)
    except (EtocError, OSError) as exc:
        print(f"launch.sh: error: {exc}", file=sys.stderr)
        return 2
    for group in groups([a.id for a in scenario.agents], per_process):
        print(",".join(map(str, group)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
