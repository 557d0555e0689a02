"""What external plants cost and change in realtime runs, against internal plants; writes JSON.

For N = 4 (``scenarios/paper_example_tuned.yaml``, one agent per process) and N = 16
(``random_scenario_dict(16, seed=16)``, the scenario ``bench/deployment.py`` makes, 4 agents
per process), realtime at h = 10 ms, it runs ``scripts/launch.sh`` once with the agents'
own plants and once per sensing rate with ``--external-plants`` (one ``etoc-plant``
stand-in per agent process, JointState at that rate). From each bag: how the run ended,
max_i |y_i - y*| at the end and over the last 20 % of the run, broadcasts and control
updates (per agent), the commands the recorder took (one per control update, the t = 0
input included), the age of the sample each tick used, the model residuals, the samples
recorded; the supervisor's CPU while ticking (the recorder takes every JointState: its
added CPU against the internal run is what recording N plants costs), the agents' CPU
from their logs and the stand-ins' from /proc. The machine's load and an idle check come
before each run, as in ``bench/deployment.py``, with its own pauses during the run
(``bench/machine_pauses.py``); the in-process twin's error at the same time is the
reference for the error columns.

    python bench/plant_sensing.py [--sizes 4,16] [--rates 100,50,20] [--seconds 20]
                                  [--out FILE] [--keep DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import machine_pauses  # noqa: E402
from deployment import TICKING_CPU, _start_unix, per_process, wait_idle  # noqa: E402
from results_io import log_tails, machine, write_json  # noqa: E402

from etoc_agent.records.reader import read_bag  # noqa: E402
from etoc_plant_sim.generate import random_scenario_dict  # noqa: E402
from etoc_plant_sim.scenario import load_scenario  # noqa: E402
from etoc_plant_sim.twin import run_twin  # noqa: E402

H = 0.01
PAPER = ROOT / "scenarios" / "paper_example_tuned.yaml"
TAIL = 0.2  # the error's window: the last 20 % of the run
POLL_S = 0.25  # how often the stand-ins' CPU is read from /proc (a measurement interval)
CLK_TCK = os.sysconf("SC_CLK_TCK")


SOURCES = ("etoc_agent", "etoc_plant_sim", "etoc_msgs_schema", "scripts")


def tree_state() -> dict[str, Any]:
    """The revision, whether the runtime's sources differ from it, and a hash of those
    sources as they are now: the tree this runs on may be edited meanwhile (it is shared),
    and runs that straddle an edit do not measure one piece of code."""

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=False
        ).stdout.strip()

    files = git("ls-files", "--cached", "--others", "--exclude-standard", *SOURCES).split()
    digest = hashlib.sha256()
    for name in sorted(files):
        path = ROOT / name
        if path.is_file():
            digest.update(name.encode() + b"\0" + path.read_bytes())
    return {
        "revision": git("rev-parse", "--short", "HEAD"),
        "sources_modified": bool(git("status", "--porcelain", "--", *SOURCES)),
        "sources_sha256": digest.hexdigest()[:16],
    }


def scenario_file(n: int, seconds: float, workdir: Path) -> Path:
    """N = 4: the tuned paper example (its own 30 s cut to ``seconds`` by --duration);
    otherwise ``bench/deployment.py``'s random scenario of that size (seed = N)."""
    if n == 4:
        return PAPER
    path = workdir / f"plant_sensing_n{n}.yaml"
    path.write_text(yaml.safe_dump(random_scenario_dict(n, seed=n, h=H, duration=seconds)))
    return path


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a live process (None once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _launch(
    scenario: Path, out: Path, n_agents: int, per_proc: int, seconds: float, options: list[str]
) -> tuple[dict[int, list[tuple[float, float]]], float]:
    """One realtime launch, polling the stand-ins' CPU meanwhile (their logs give no CPU
    figure; the agents' and the supervisor's do). Returns ``{pid: [(unix time, cpu s)]}``
    and the launch's wall time. The agent groups are launch_plan's: ids in order, K each."""
    cmd = [
        "bash",
        str(ROOT / "scripts" / "launch.sh"),
        str(scenario),
        "--out",
        str(out),
        "--clock",
        "realtime",
        "--duration",
        f"{seconds:g}",
        "--agents-per-process",
        str(per_proc),
        *options,
    ]
    began = time.perf_counter()
    # To a file, not a pipe: nobody reads a pipe while the loop below polls.
    log = out.with_name(f"{out.name}.launch.log")
    with open(log, "w") as sink:
        proc = subprocess.Popen(cmd, stdout=sink, stderr=subprocess.STDOUT)
        samples = _poll_standins(proc, out / "pids", -(-n_agents // per_proc))
    wall = time.perf_counter() - began
    if proc.returncode != 0 and not (out / "bag").exists():
        raise RuntimeError(
            f"{scenario.name}: launch.sh exited {proc.returncode}: {log.read_text()[-2000:]}"
            f"{log_tails(out)}"
        )
    return samples, wall


def _poll_standins(
    proc: subprocess.Popen, pid_file: Path, agent_procs: int
) -> dict[int, list[tuple[float, float]]]:
    """Until ``proc`` ends, every ``POLL_S``: the CPU of each process listed after the
    supervisor and the ``agent_procs`` agent processes in the pid file (the stand-ins)."""
    samples: dict[int, list[tuple[float, float]]] = {}
    while proc.poll() is None:
        time.sleep(POLL_S)
        if not pid_file.exists():
            continue
        for pid in [int(p) for p in pid_file.read_text().split()][1 + agent_procs :]:
            if (cpu := _cpu_s(pid)) is not None:
                samples.setdefault(pid, []).append((time.time(), cpu))
    return samples


def _standin_cpu(
    samples: dict[int, list[tuple[float, float]]], begin: float, end: float, plants: int
) -> dict[str, Any] | None:
    """The stand-ins' CPU while ticking: per process, from its first reading at or after
    ``begin`` to its last at or before ``end`` (Unix time), as cores; summed, and per
    plant. Readings, not totals: start-up (imports, discovery) is left out on purpose."""
    cores = []
    for readings in samples.values():
        inside = [(t, c) for t, c in readings if begin <= t <= end]
        if len(inside) >= 2 and inside[-1][0] - inside[0][0] > 1.0:
            (t0, c0), (t1, c1) = inside[0], inside[-1]
            cores.append((c1 - c0) / (t1 - t0))
    if not cores:
        return None
    return {
        "processes": len(cores),
        "cores": sum(cores),
        "cores_per_plant": sum(cores) / plants,
        "poll_s": POLL_S,
    }


def _quantiles(values: np.ndarray) -> dict[str, float] | None:
    if values.size == 0:
        return None
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(values.max()), "count": values.size}


def _columns(batches: list[Any], name: str) -> np.ndarray:
    return np.concatenate([np.asarray(getattr(b, name), dtype=float) for b in batches])


def _trajectories(rec: Any, y_star: float, n_ticks: int) -> dict[str, Any]:
    """Errors, events and the plant columns from every agent's Trajectory batches. Row
    ``k`` of a batch is the state at t = (k + 1) h, so the last 20 % are the rows with
    k + 1 >= 0.8 n_ticks."""
    tail_from = round((1 - TAIL) * n_ticks)
    final_err, tail_err = [], []
    broadcasts, controls, ticks = {}, {}, {}
    ages, ticks_without, plant_ticks, samples_taken = [], 0, 0, 0
    for i, batches in sorted(rec.per_agent("trajectory").items()):
        if not batches:
            continue
        tick = _columns(batches, "tick")
        order = np.argsort(tick, kind="stable")
        tick, y = tick[order], _columns(batches, "y")[order]
        err = np.abs(y - y_star)
        final_err.append(float(err[-1]))
        tail_err.append(float(err[tick + 1 >= tail_from].max()))
        # Cumulative counts, the t = 0 events included (the agent's own "done" line).
        broadcasts[str(i)] = int(_columns(batches, "comm_events")[order][-1])
        controls[str(i)] = int(_columns(batches, "control_events")[order][-1])
        ticks[str(i)] = int(np.unique(tick).size)
        age = _columns(batches, "sample_age")
        if age.size:  # an external plant: one age per tick
            ages.append(age)
            got = _columns(batches, "samples")[order]
            samples_taken += int(got.sum())
            # Tick 0 also counts the samples between the agent's start and t = 0.
            ticks_without += int((got[1:] == 0).sum())
            plant_ticks += got.size - 1
    all_ages = np.concatenate(ages) if ages else np.empty(0)
    return {
        "error_final": max(final_err, default=None),
        "error_max_last_20pct": max(tail_err, default=None),
        "broadcasts": sum(broadcasts.values()),
        "control_updates": sum(controls.values()),
        "broadcasts_per_agent": broadcasts,
        "control_updates_per_agent": controls,
        "ticks_recorded_min": min(ticks.values(), default=0),
        "sample_age_s": _quantiles(all_ages),
        # Ticks (after tick 0) that found no sample newer than the last tick's.
        "ticks_without_new_sample": ticks_without / plant_ticks if plant_ticks else None,
        "samples_taken_by_agents": samples_taken if ages else None,
    }


def _joint_states_between(rec: Any, begin: float, end: float) -> int:
    """JointState messages in the bag stamped in [begin, end] (Unix time): the samples the
    recorder took while the supervisor's CPU was being counted."""
    count = 0
    for topic, msgs in rec.messages.items():
        if topic.endswith("/plant/joint_states"):
            for m in msgs:
                t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                count += begin <= t <= end
    return count


def run_once(
    n: int,
    rate: float | None,
    seconds: float,
    scenario: Path,
    workdir: Path,
    authenticated: bool = True,
    idle_timeout: float = 60.0,
) -> dict[str, Any]:
    """One run, internal plants (``rate`` None) or external ones sensed at ``rate`` Hz."""
    k = per_process(n)
    options = [] if rate is None else ["--external-plants", "--sensing-rate", f"{rate:g}"]
    options += [] if authenticated else ["--no-auth"]
    out = workdir / f"n{n}_{'internal' if rate is None else f'external_{rate:g}hz'}"
    for repeat in range(2, 1000):  # a repeated run (--keep) gets a folder of its own
        if not (out / "bag").exists():
            break
        out = out.with_name(f"{out.name.split('__')[0]}__{repeat}")
    busy_before = wait_idle(timeout=idle_timeout)
    load_before = os.getloadavg()
    with machine_pauses.watching(workdir, f"{out.name}_{time.time_ns()}") as pauses:
        cpu_samples, wall = _launch(scenario, out, n, k, seconds, options)
    load_after = os.getloadavg()[0]
    rec = read_bag(out / "bag")
    result = rec.result or {}
    n_ticks = round(seconds / H)
    done = int(result.get("ticks_completed") or 0)
    traj = _trajectories(rec, float(rec.run["y_star"]), n_ticks)
    plants = result.get("plants") or {}
    residual_max = max((p["residual"]["max"] for p in plants.values()), default=None)
    commands = {i: p["commands_recorded"] for i, p in plants.items()}
    supervisor_cpu = result.get("supervisor_cpu_s_ticking")
    agent_cpu = sum(
        float(m[-1])
        for log in (out / "logs").glob("agent_*.log")
        if (m := TICKING_CPU.findall(log.read_text()))
    )
    start = _start_unix(rec)
    ticking_s = result.get("wall_seconds")
    recorded_while_ticking = (
        _joint_states_between(rec, start, start + ticking_s)
        if plants and start is not None and ticking_s
        else None
    )
    mismatched = {
        i: {"commands": commands.get(i), "control_updates": c}
        for i, c in traj["control_updates_per_agent"].items()
        if plants and commands.get(i) != c
    }
    row = {
        "agents": n,
        "agents_per_process": k,
        "processes": -(-n // k),
        "plants": "internal" if rate is None else "external",
        # Every message tagged and checked (launch.sh's default), or --no-auth.
        "authenticated": authenticated,
        "sensing_rate_hz": rate,
        "simulated_s": seconds,
        "h_s": H,
        "launch_total_s": wall,
        "ended": result.get("ended", "cut short"),
        "detail": result.get("detail"),
        "ticks_completed": done,
        "wall_seconds": ticking_s,
        "y_star": rec.run.get("y_star"),
        **traj,
        # Every command the recorder took, per agent, against the agent's control updates.
        "commands_recorded": sum(commands.values()) if plants else None,
        "commands_per_agent": commands or None,
        "commands_equal_control_updates": (not mismatched) if plants else None,
        "commands_mismatched": mismatched or None,
        "residual_max": residual_max,
        "residual_bound": max((p["residual"]["bound"] for p in plants.values()), default=None),
        "residual_over_bound": sum(p["residual"]["over_bound"] for p in plants.values())
        if plants
        else None,
        "residual_samples": sum(p["residual"]["samples"] for p in plants.values())
        if plants
        else None,
        # From the recorder's start to its end (before, while and after ticking).
        "samples_recorded": sum(p["samples_recorded"] for p in plants.values()) if plants else None,
        "samples_recorded_while_ticking": recorded_while_ticking,
        "lag_s": (result.get("realtime") or {}).get("lag_s"),
        "supervisor_cpu_s_ticking": supervisor_cpu,
        "supervisor_cpu_s_per_agent_tick": supervisor_cpu / (n * done)
        if done and supervisor_cpu is not None
        else None,
        "agents_cpu_s_ticking": agent_cpu,
        "agents_cpu_s_per_agent_tick": agent_cpu / (n * done) if done else None,
        "standin_cpu_while_ticking": _standin_cpu(cpu_samples, start, start + seconds, n)
        if plants and start is not None
        else None,
        "load_average": {"before": list(load_before), "after_1min": load_after},
        "cpu_busy_before": busy_before,
        "machine_pauses": machine_pauses.summary(
            pauses, start, start + seconds if start is not None else None
        ),
    }
    age = (row["sample_age_s"] or {}).get("p99", math.nan)
    print(
        f"N={n} {row['plants']} {rate or '-'} Hz: {row['ended']}, error {row['error_final']}, "
        f"age p99 {age * 1e3:.1f} ms, supervisor {supervisor_cpu} s, {wall:.0f} s wall",
        flush=True,
    )
    return row


def _added(rows: list[dict[str, Any]]) -> None:
    """Each external run's CPU against the internal run of its size (in place): the
    supervisor's added seconds, per agent-tick and per JointState it recorded while
    ticking; the agents' added CPU per agent-tick."""
    base = next((r for r in rows if r["plants"] == "internal"), None)
    for r in rows:
        if r["plants"] != "external" or base is None:
            continue
        sup, sup0 = r["supervisor_cpu_s_ticking"], base["supervisor_cpu_s_ticking"]
        per, per0 = r["supervisor_cpu_s_per_agent_tick"], base["supervisor_cpu_s_per_agent_tick"]
        added = None if sup is None or sup0 is None else sup - sup0
        got = r["samples_recorded_while_ticking"]
        r["supervisor_added_vs_internal"] = {
            "cpu_s": added,
            "ratio": sup / sup0 if sup and sup0 else None,
            "cpu_s_per_agent_tick": None if per is None or per0 is None else per - per0,
            "cpu_s_per_sample_recorded": added / got if added is not None and got else None,
        }
        a, a0 = r["agents_cpu_s_per_agent_tick"], base["agents_cpu_s_per_agent_tick"]
        r["agents_added_cpu_s_per_agent_tick"] = None if a is None or a0 is None else a - a0


def twin_reference(scenario: Path, seconds: float) -> dict[str, Any]:
    """The reference twin (lockstep, in memory) on the same scenario and duration: the
    error a run that loses nothing to time would have, beside the realtime rows."""
    began = time.process_time()
    res = run_twin(load_scenario(scenario), duration=seconds, record_events=False)
    tail = [
        abs(row["y"] - res.y_star)
        for row in res.trajectory
        if row["tick"] >= round((1 - TAIL) * res.n_ticks)
    ]
    return {
        "error_final": res.max_abs_error,
        "error_max_last_20pct": max(tail),
        "broadcasts": sum(res.comm_counts.values()),
        "control_updates": sum(res.control_counts.values()),
        "cpu_s": time.process_time() - began,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="4,16")
    parser.add_argument("--rates", default="100,50,20", help="sensing rates (Hz) of the stand-ins")
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated (= wall) seconds")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "bench" / "results" / "plant_sensing.json"
    )
    parser.add_argument("--keep", type=Path, help="run in this folder and keep the runs")
    parser.add_argument(
        "--no-auth",
        action="store_true",
        help="every run with launch.sh --no-auth (like for like, internal and external)",
    )
    parser.add_argument(
        "--smoke", action="store_true", help="N = 4, internal and 100 Hz, 1 s: CI keeps it working"
    )
    args = parser.parse_args(argv)
    sizes = [4] if args.smoke else [int(s) for s in args.sizes.split(",") if s]
    rates = [100.0] if args.smoke else [float(r) for r in args.rates.split(",") if r]
    seconds = 1.0 if args.smoke else args.seconds
    idle = 5.0 if args.smoke else 60.0
    began = time.perf_counter()
    tree_before = tree_state()
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
    cases = []
    with (
        contextlib.nullcontext(str(args.keep))
        if args.keep is not None
        else tempfile.TemporaryDirectory(prefix="etoc-bench-")
    ) as tmp:
        workdir = Path(tmp)
        for n in sizes:
            scenario = scenario_file(n, seconds, workdir)
            rows = [
                # A smoke run waits less for an idle machine: it measures nothing.
                run_once(n, rate, seconds, scenario, workdir, not args.no_auth, idle)
                for rate in [None, *rates]
            ]
            _added(rows)
            doc = load_scenario(scenario)
            cases.append(
                {
                    "agents": n,
                    "scenario": doc.name,
                    "scenario_file": str(scenario.relative_to(ROOT))
                    if scenario.is_relative_to(ROOT)
                    else f"random_scenario_dict({n}, seed={n}, h={H}, duration={seconds:g})",
                    "twin": twin_reference(scenario, seconds),
                    "runs": rows,
                }
            )
    tree_after = tree_state()
    report = {
        "benchmark": "plant_sensing",
        "tree": tree_before,
        # False: the sources changed while the bench ran (its rows mix two versions).
        "tree_unchanged": tree_after == tree_before,
        "smoke": args.smoke,
        "authenticated": not args.no_auth,
        **machine(),
        "simulated_s": seconds,
        "h_s": H,
        "rates_hz": rates,
        "cases": cases,
        "bench_wall_s": time.perf_counter() - began,
    }
    write_json(report, args.out, indent=2)
    if tree_after != tree_before:
        print(
            f"plant_sensing: WARNING: the sources changed while it ran ({tree_before} -> "
            f"{tree_after}): rerun on a quiet tree",
            file=sys.stderr,
        )
    for case in cases:
        for r in case["runs"]:
            if r["ended"] not in ("normal", "suspect"):  # a result, not an error: say so
                print(
                    f"plant_sensing: WARNING: N = {r['agents']}, {r['plants']} "
                    f"{r['sensing_rate_hz'] or ''}: ended {r['ended']}: {r['detail']}",
                    file=sys.stderr,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
