"""For ``scripts/launch.sh``: group a scenario's agents into processes, cheaply.

``python -m etoc_agent.cli.launch_plan SCENARIO K`` prints one line per agent process, the
comma-separated ids of the agents it hosts (at most K each), or one error line and
exit status 2. ``... SCENARIO K plants all|scenario CLOCK RTF`` prints instead one line
per plant stand-in process: the agents of each agent process whose plant is external
(``all``: every agent, ``launch.sh --external-plants``), one process per agent process
that has any; external plants with a lockstep clock or a real-time factor other than 1
are refused here, before anything starts. Only the agent ids (and plant modes) are read
here (strict YAML, PyYAML only); the scenario is validated and resolved once, by the
supervisor, which then hands the numeric plan to the agents over ``/etoc/plan``.
"""

from __future__ import annotations

import sys

from etoc_agent.runtime.contracts import EXIT_BAD_INPUT, EXTERNAL_RTF, LOCKSTEP_EXTERNAL
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.scenario_yaml import agent_ids, external_agent_ids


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
        return EXIT_BAD_INPUT
    plants = args[2:3] == ["plants"]
    try:
        ids = agent_ids(path)
        external = set(ids if args[3:4] == ["all"] else external_agent_ids(path))
        if plants and external:
            clock, rtf = args[4], float(args[5])
            why = LOCKSTEP_EXTERNAL if clock != "realtime" else EXTERNAL_RTF if rtf != 1 else ""
            if why:
                raise EtocError(f"{path}: agents {sorted(external)}: {why}")
    except (EtocError, OSError) as exc:
        print(f"launch.sh: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (IndexError, ValueError):
        print("launch.sh: error: --real-time-factor: expected a number", file=sys.stderr)
        return EXIT_BAD_INPUT
    for group in groups(ids, per_process):
        if plants:
            group = [i for i in group if i in external]
        if group:
            print(",".join(map(str, group)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
