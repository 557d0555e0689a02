"""The lockstep tick of this tree against an older one, interleaved run by run; writes JSON.

Across sessions the machine moves more than the code (the bare barrier took 0.25 ms on
one day and 0.42 ms on another), so "the bench figures do not regress" is measured here
as a ratio within one run: the same N = 4 scenario (one process per agent, 3000 ticks)
launched through each tree's own ``scripts/launch.sh``, with its own venv and message
build, in turn: old, this tree without authentication, this tree with it. Each round's
ratio against the old tree's run of the same round is kept; the medians are the result.
The per-agent CPU while ticking (from the agents' last log line) moves less than the wall
time and is reported beside it.

    git worktree add /tmp/etoc-old 96ae7f2 && /tmp/etoc-old/scripts/setup.sh
    python bench/lockstep_ab.py --old-tree /tmp/etoc-old [--rounds 10] [--ticks 3000]
                                [--out bench/results/lockstep_ab.json]

The old tree's processes run under ``env -i`` with only HOME, PATH and ROS_DOMAIN_ID, so
nothing of this tree's environment leaks into them; each reads its own bag.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
from results_io import machine, use_own_domain, write_json  # noqa: E402

from etoc_plant_sim.generate import random_scenario_dict  # noqa: E402

H = 0.01
TICKING_CPU = re.compile(r"([0-9.]+) s of it while ticking")
# Run in the tree's own environment; prints the run's wall seconds while ticking.
READ_WALL = (
    "import sys; sys.path.insert(0, '.'); "
    "from etoc_agent.records.reader import read_bag; "
    "r = read_bag(sys.argv[1]).result; print(r['wall_seconds'], r['ended'])"
)


def run(tree: Path, scenario: Path, out: Path, *options: str) -> dict:
    """One launch in ``tree``: wall seconds per tick and agent CPU per agent-tick."""
    script = (
        f"cd {tree} && source scripts/env.sh && "
        f"bash scripts/launch.sh {scenario} --out {out} --agent-timeout 30 "
        f"--startup-timeout 600 {' '.join(options)} >/dev/null 2>&1; "
        f'python -c "{READ_WALL}" {out}/bag'
    )
    env = ["env", "-i", f"HOME={os.environ['HOME']}", "PATH=/usr/local/bin:/usr/bin:/bin"]
    env.append(f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}")
    done = subprocess.run([*env, "bash", "-c", script], capture_output=True, text=True)
    if done.returncode != 0 or not done.stdout.strip():
        raise SystemExit(f"lockstep_ab: {tree}: the run failed: {done.stderr[-1500:]}")
    wall, ended = done.stdout.split()[-2:]
    if ended != "normal":
        raise SystemExit(f"lockstep_ab: {tree}: the run ended {ended} ({out})")
    ticks = round(yaml.safe_load(scenario.read_text())["params"]["duration"] / H)
    cpu = [
        float(found[-1])
        for log in (out / "logs").glob("agent_*.log")
        if (found := TICKING_CPU.findall(log.read_text()))
    ]
    return {
        "tick_s": float(wall) / ticks,
        "agent_cpu_s_per_agent_tick": sum(cpu) / len(cpu) / ticks,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--old-tree", type=Path, required=True, help="a set-up clone of a revision")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "lockstep_ab.json")
    args = parser.parse_args(argv)
    old = args.old_tree.resolve()
    if not (old / "scripts" / "launch.sh").exists() or not (old / ".venv").exists():
        print(
            f"lockstep_ab: --old-tree {old}: not a set-up etoc tree (run its scripts/setup.sh)",
            file=sys.stderr,
        )
        return 2
    use_own_domain(62)
    revision = subprocess.run(
        ["git", "-C", str(old), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    configs = {
        "old": (old, ()),
        "unauthenticated": (ROOT, ("--no-auth",)),
        "authenticated": (ROOT, ()),
    }
    rows: dict[str, list[dict]] = {name: [] for name in configs}
    with tempfile.TemporaryDirectory(prefix="etoc-ab-") as tmp:
        scenario = Path(tmp) / "n4.yaml"
        scenario.write_text(
            yaml.safe_dump(random_scenario_dict(4, seed=4, h=H, duration=args.ticks * H))
        )
        for r in range(args.rounds):
            for name, (tree, options) in configs.items():
                rows[name].append(run(tree, scenario, Path(tmp) / f"{name}_{r}", *options))
                print(f"round {r} {name}: {rows[name][-1]['tick_s'] * 1e3:.3f} ms", flush=True)

    def ratios(name: str, key: str) -> list[float]:
        return [a[key] / b[key] for a, b in zip(rows[name], rows["old"], strict=True)]

    summary = {
        name: {
            "tick_s_median": statistics.median(r["tick_s"] for r in rows[name]),
            "agent_cpu_s_per_agent_tick_median": statistics.median(
                r["agent_cpu_s_per_agent_tick"] for r in rows[name]
            ),
            **(
                {}
                if name == "old"
                else {
                    "tick_ratio_median": statistics.median(ratios(name, "tick_s")),
                    "cpu_ratio_median": statistics.median(
                        ratios(name, "agent_cpu_s_per_agent_tick")
                    ),
                    "tick_ratio_each": ratios(name, "tick_s"),
                }
            ),
            "each": rows[name],
        }
        for name in configs
    }
    doc = {
        "benchmark": "lockstep_ab",
        **machine(),
        "old_revision": revision,
        "agents": 4,
        "agents_per_process": 1,
        "ticks": args.ticks,
        "rounds": args.rounds,
        "load_average_1min": os.getloadavg()[0],
        "configs": summary,
    }
    write_json(doc, args.out, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
