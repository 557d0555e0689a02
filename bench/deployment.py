"""Lockstep tick cost against the rclpy round trip, measured in one run; writes JSON.

For N agents (random weight-balanced digraphs, mixed 1st-3rd order plants, quadratic
costs, h = 10 ms) it launches the real deployment through ``scripts/launch.sh`` and
reads from the bag's result record the wall time of the ticking phase (tick cost and
real-time factor) and the start-up time; from the logs, each process's peak memory.
In the same run it measures the round trip of one message between two rclpy processes,
and realtime runs whose bag gives the traffic that is not events, per simulated second
(``etoc_agent.records.inspect.traffic``), and the clock skew and lag the supervisor recorded.
The floor under the N = 4 tick comes from the same graph's barrier alone
(``bench/barrier_peer.py``: bare, with busy work per tick, with the agents' step), with
what a sleep and wake-up costs a thread on this machine.

    python bench/deployment.py [--sizes 4,16,64,128] [--ticks 500] [--realtime 4,16]
                               [--one-process 4] [--record-acks 4,64]
                               [--realtime-seconds 10] [--barrier-ticks 3000]
                               [--out FILE] [--smoke]
    python bench/deployment.py --realtime-only --realtime 16,64,128:60 [--repeat 3]
                               [--realtime-seconds 10] [--soak-seconds 600]
                               # -> bench/results/realtime.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import machine_pauses  # noqa: E402
from results_io import log_tails, machine, use_own_domain, write_json  # noqa: E402

from etoc_agent.records.inspect import traffic  # noqa: E402
from etoc_agent.records.reader import read_bag  # noqa: E402
from etoc_agent.runtime import cpu_split  # noqa: E402
from etoc_plant_sim.generate import random_scenario_dict  # noqa: E402

H = 0.01
PEAK = re.compile(r"peak RSS ([0-9.]+) MiB")
TICKING_CPU = re.compile(r"([0-9.]+) s of it while ticking")


def round_trip(samples: int) -> dict:
    """Median and spread of a publish -> echo -> receive loop between two processes."""
    import rclpy
    from etoc_msgs.msg import StateBroadcast

    from etoc_agent.ros.executor import cpu_seconds, make_executor
    from etoc_agent.ros.qos import EVENT_QOS

    echo = subprocess.Popen([sys.executable, str(ROOT / "bench" / "rtt_echo.py")])
    rclpy.init()
    executor = make_executor()
    node = rclpy.create_node("etoc_bench_rtt")
    ping = node.create_publisher(StateBroadcast, "/etoc_bench/ping", EVENT_QOS)
    stop = node.create_publisher(StateBroadcast, "/etoc_bench/stop", EVENT_QOS)
    got: list[int] = []
    node.create_subscription(
        StateBroadcast, "/etoc_bench/pong", lambda m: got.append(m.seq), EVENT_QOS
    )
    executor.add_node(node)
    deadline = time.monotonic() + 60
    while ping.get_subscription_count() == 0 or node.count_publishers("/etoc_bench/pong") == 0:
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            raise RuntimeError("echo peer never matched")
    times = []
    cpu_began = 0.0
    for seq in range(1, samples + 21):
        if seq == 21:  # the first round trips warm up discovery and allocation
            cpu_began = cpu_seconds()
        began = time.perf_counter()
        ping.publish(StateBroadcast(seq=seq))
        while not got or got[-1] != seq:
            executor.spin_once(timeout_sec=1.0)
        if seq > 20:
            times.append(time.perf_counter() - began)
    cpu_per_round_trip = (cpu_seconds() - cpu_began) / samples
    stop.publish(StateBroadcast(seq=0))
    echo.wait(timeout=30)
    node.destroy_node()
    rclpy.shutdown()
    return {
        "samples": samples,
        "median_s": statistics.median(times),
        "p10_s": statistics.quantiles(times, n=10)[0],
        "p90_s": statistics.quantiles(times, n=10)[-1],
        # This process's CPU seconds per round trip: one publish and one delivery taken
        # (what a message costs the processes at either end; the tick pays it per link).
        "cpu_s_per_round_trip": cpu_per_round_trip,
    }


def wake_costs(scenario_path: Path, agents: int, samples: int = 2000) -> dict:
    """What a tick's sleeps cost on this machine: the thread CPU of one sleep and wake-up
    (an agent's threads sleep between the messages of every tick), and the agents' step
    taken hot (back to back) against right after such a wake-up."""
    from barrier_peer import agent_tick

    ticks = [agent_tick(str(scenario_path), i) for i in range(1, agents + 1)]

    def loop(with_step: bool, sleep_s: float) -> float:
        began = time.thread_time()
        for k in range(samples):
            if with_step:
                ticks[k % agents]()
            if sleep_s:
                time.sleep(sleep_s)
        return (time.thread_time() - began) / samples

    sleep_only = loop(False, 3e-4)
    return {
        "sleep_s": 3e-4,
        "cpu_s_per_sleep_wake": sleep_only,
        "step_cpu_s_hot": loop(True, 0.0),
        "step_cpu_s_after_wake": loop(True, 3e-4) - sleep_only,
    }


def _barrier(senders: dict[int, list[int]], ticks: int, warmup: int, *options: str) -> dict:
    peers = [
        subprocess.Popen(
            [
                sys.executable,
                str(ROOT / "bench" / "barrier_peer.py"),
                *("--id", str(i), "--in", ",".join(map(str, senders[i]))),
                *("--ticks", str(ticks), "--warmup", str(warmup), *options),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        for i in senders
    ]
    try:
        lines = [p.communicate(timeout=600)[0] for p in peers]
    finally:
        for p in peers:  # a peer that failed leaves the others waiting: stop them by pid
            if p.poll() is None:
                p.kill()
                p.wait()
    if any(p.returncode for p in peers):
        raise RuntimeError(f"barrier peers exited {[p.returncode for p in peers]}")
    results = [json.loads(line.splitlines()[-1]) for line in lines]
    cpu = sum(r["cpu_s_per_tick"] for r in results)
    return {"tick_cost_s": max(r["tick_s"] for r in results), "cpu_s_per_tick": cpu}


def barrier_floor(
    n: int, ticks: int, round_trip_s: float, work_us: list[float], workdir: Path
) -> dict:
    """The decentralised barrier with nothing but its acknowledgements on the wire: one
    ``bench/barrier_peer.py`` process per agent of the N-agent bench scenario's graph. Its
    tick is the least a lockstep tick with one process per agent can cost here; the rows
    with busy work per tick show what each microsecond of an agent's own work adds, and
    the row with the step what the agents' real step adds, without their protocol."""
    scenario = random_scenario_dict(n, seed=n, h=H, duration=ticks * H)
    path = workdir / f"barrier_n{n}.yaml"
    path.write_text(yaml.safe_dump(scenario))
    edges = scenario["graph"]["edges"]
    senders = {i: sorted(j for j, k, _ in edges if k == i) for i in range(1, n + 1)}
    warmup = min(200, ticks // 5)

    def ratio(row: dict) -> dict:
        return {**row, "tick_cost_over_round_trip": row["tick_cost_s"] / round_trip_s}

    bare = _barrier(senders, ticks, warmup)
    with_work = [
        {
            **ratio(_barrier(senders, ticks, warmup, "--work-us", str(w))),
            "work_s_per_tick": w * 1e-6,
        }
        for w in work_us
    ]
    return {
        "agents": n,
        "processes": n,
        "ticks": ticks - warmup,
        "tick_cost_s": bare["tick_cost_s"],
        "tick_cost_over_round_trip": bare["tick_cost_s"] / round_trip_s,
        # All peers' CPU per tick together, and what it takes in wall time on every core.
        "cpu_s_per_tick": bare["cpu_s_per_tick"],
        "cpu_bound_tick_s": bare["cpu_s_per_tick"] / os.cpu_count(),
        "with_work": with_work,
        "with_step": ratio(_barrier(senders, ticks, warmup, "--scenario", str(path))),
        "wake_costs": wake_costs(path, n, 200 if ticks < 1000 else 2000),
        "load_average_1min": os.getloadavg()[0],
    }


def _launch(
    n: int,
    ticks: int,
    per_process: int,
    workdir: Path,
    *options: str,
    agent_timeout: str = "30",
    may_fail: bool = False,
) -> tuple[Path, float, float]:
    """Run launch.sh on a random scenario; (out dir, start Unix time, total wall seconds).
    ``may_fail``: a run that ends in a fault is a result (realtime: ``ended``), not an error."""
    scenario = workdir / f"bench_n{n}.yaml"
    scenario.write_text(yaml.safe_dump(random_scenario_dict(n, seed=n, h=H, duration=ticks * H)))
    out = workdir / f"run_n{n}_k{per_process}{'_'.join(('', *options)).replace('-', '')}"
    base = out.name
    for repeat in range(2, 1000):  # a repeated run gets a folder of its own
        if not out.exists():
            break
        out = out.with_name(f"{base}_{repeat}")
    began, began_unix = time.perf_counter(), time.time()
    proc = subprocess.run(
        [
            "bash",
            str(ROOT / "scripts" / "launch.sh"),
            str(scenario),
            "--out",
            str(out),
            "--agents-per-process",
            str(per_process),
            "--agent-timeout",
            agent_timeout,
            "--startup-timeout",
            "600",
            *options,
        ],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0 and not (may_fail and (out / "bag").exists()):
        raise RuntimeError(
            f"N={n}: launch.sh exited {proc.returncode}: {proc.stderr[-2000:]}{log_tails(out)}"
        )
    return out, began_unix, time.perf_counter() - began


def _peaks(out: Path) -> tuple[list[float], float | None]:
    agent_peaks, supervisor_peak = [], None
    for log in sorted((out / "logs").glob("*.log")):
        found = PEAK.findall(log.read_text())
        if found and log.name == "supervisor.log":
            supervisor_peak = float(found[-1])
        elif found:
            agent_peaks.append(float(found[-1]))
    return agent_peaks, supervisor_peak


def _cpu_busy(window: float = 1.0) -> float:
    """The machine's busy fraction (all cores, /proc/stat) over ``window`` seconds."""

    def sample() -> tuple[int, int]:
        with open("/proc/stat") as stat:
            fields = [int(f) for f in stat.readline().split()[1:]]
        return sum(fields), fields[3] + fields[4]  # idle + iowait

    total0, idle0 = sample()
    time.sleep(window)
    total1, idle1 = sample()
    return 1.0 - (idle1 - idle0) / max(1, total1 - total0)


def wait_idle(threshold: float = 0.10, timeout: float = 60.0) -> float:
    """Until a 1 s window finds the machine at most ``threshold`` busy (the issue: lag on
    an otherwise idle machine; a run just ended can still be tearing its processes down),
    or ``timeout``; returns the last window's busy fraction, recorded beside the lag."""
    deadline = time.monotonic() + timeout
    while True:
        busy = _cpu_busy()
        if busy <= threshold or time.monotonic() > deadline:
            return busy


def realtime(
    n: int, seconds: float, per_process: int, workdir: Path, arithmetic_us: float = 0.0
) -> dict:
    """A realtime run at the default agent_timeout: how it ended, the traffic that is not
    events per simulated second, each tick's lag on its agent's own clock and the skew
    estimates (the result record's bounded summaries), and the CPU per agent-tick (and where
    it went: ``arithmetic_us``, the step's arithmetic per lane, for the floor)."""
    ticks = round(seconds / H)
    busy_before = wait_idle()
    load_before = os.getloadavg()[0]
    with machine_pauses.watching(workdir, f"realtime_n{n}_{time.time_ns()}") as pauses:
        out, _, total = _launch(
            n, ticks, per_process, workdir, "--clock", "realtime", agent_timeout="5", may_fail=True
        )
    rec = read_bag(out / "bag")
    result = rec.result or {}

    def worst(key: str) -> float | None:
        spreads = (result.get(key) or {}).values()
        return max((max(abs(s["max"]), abs(s["min"])) for s in spreads), default=None)

    figures = result.get("realtime") or {}
    logs = sorted((out / "logs").glob("agent_*.log"))
    ticking = [m[-1] for log in logs if (m := TICKING_CPU.findall(log.read_text()))]
    # A process that never wrote its CPU line (a faulted run's starved ones) leaves the
    # figure unknown: a sum of the others' read 0.0 us per agent-tick (2026-12-25).
    agent_cpu = sum(map(float, ticking)) if logs and len(ticking) == len(logs) else None
    done = int(result.get("ticks_completed") or 0)
    return {
        "agents": n,
        "agents_per_process": per_process,
        "processes": -(-n // per_process),
        "simulated_s": seconds,
        "cpu_split_us_per_agent_tick": _cpu_split(out, n * done, arithmetic_us),
        "h_s": H,
        "launch_total_s": total,
        "traffic": traffic(rec),
        "max_abs_clock_skew_s": worst("clock_skew_seconds"),
        "max_abs_lag_s": worst("lag_seconds"),
        # How the run ended ("normal" | "fault" | ...) and why.
        "ended": result.get("ended", "cut short"),
        "detail": result.get("detail"),
        "ticks_completed": done,
        # Over every agent and tick (etoc_agent/runtime/lag.py: within 2 %; max exact).
        "lag_s": figures.get("lag_s"),
        "skew_s": figures.get("skew_s"),
        # The agent processes' CPU seconds while ticking, per agent and tick; and the
        # supervisor's per agent-tick.
        "cpu_s_per_agent_tick": agent_cpu / (n * done) if done and agent_cpu else None,
        "supervisor_cpu_s_per_agent_tick": (
            result.get("supervisor_cpu_s_ticking", 0.0) / (n * done) if done else None
        ),
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "cpu_busy_before": busy_before,
        **_beside_pauses(rec, pauses, 0.0, seconds + H),
    }


def _cpu_split(out: Path, agent_ticks: int, arithmetic_us: float) -> dict | None:
    """Where the agent processes' CPU went while ticking (etoc_agent/runtime/cpu_split.py),
    summed over them, in us per agent-tick. ``messages``: DDS's wake and callbacks, the
    sends and DDS's threads, what one DDS message per event and one wake per tick cost;
    ``floor_with_these_messages``: that and the step's arithmetic alone (``arithmetic_us``,
    ``stack_tick`` warm: :func:`stack_step_warm`), as if no Python surrounded them."""
    splits = [cpu_split.parse(log.read_text()) for log in (out / "logs").glob("agent_*.log")]
    if not agent_ticks or not splits or None in splits:
        return None
    total = {k: sum(s[k] for s in splits if s) * 1e6 / agent_ticks for k in splits[0] or {}}
    messages = sum(total.get(k, 0.0) for k in ("receive", "send", "dds_threads"))
    return {**total, "messages": messages, "floor_with_these_messages": messages + arithmetic_us}


def stack_step_warm(lanes: int = 16, ticks: int = 2000) -> dict:
    """One process's stacked step in a warm loop (no DDS, no wake): ``advance`` as the agents
    call it, and ``stack_tick`` (the arithmetic) within it, in us per lane and tick."""
    from etoc_plant_sim import stack
    from etoc_plant_sim.plan import RunPlan, make_step, plan_from_scenario
    from etoc_plant_sim.scenario import scenario_from_dict

    scenario = scenario_from_dict(random_scenario_dict(128, seed=128, h=H, duration=60.0))
    plan = RunPlan.from_json(plan_from_scenario(scenario).to_json())
    steps = [make_step(plan, i) for i in plan.ids[:lanes]]
    for step in steps:
        step.start()
    stacked = stack.StepStack(steps)
    values = [{j: (0.1, 0.2) for j in js} for js in stacked.model.slots]
    arithmetic = [0.0]
    tick = stack.stack_tick

    def timed(*args):
        began = time.thread_time()
        flags = tick(*args)
        arithmetic[0] += time.thread_time() - began
        return flags

    for k in range(200):  # warm-up
        stacked.advance(k, values)
    stack.stack_tick, arithmetic[0] = timed, 0.0
    try:
        began = time.thread_time()
        for k in range(200, 200 + ticks):
            stacked.advance(k, values)
        took = time.thread_time() - began
    finally:
        stack.stack_tick = tick
    per = 1e6 / (ticks * lanes)
    return {
        "lanes": lanes,
        "advance_us_per_lane": took * per,
        "stack_tick_us_per_lane": arithmetic[0] * per,
        **_after_sleep(stacked, values, 200 + ticks, max(20, ticks // 8), took * per),
        # Where the stack pays (process_clock.STACK_MIN_LANES): per lane, by lanes.
        "by_lanes": [_stack_against_scalar(plan, n, ticks // 2) for n in (2, 4, 8, 12, 16, 32)],
    }


def _after_sleep(stacked, values, k0: int, ticks: int, warm_us: float) -> dict:
    """The same ``advance`` each right after a sleep of one tick (h = 10 ms), as a realtime
    agent process takes it: what the caches and branch predictors lost meanwhile. The
    loop's own work (DDS, the protocol, the publishes) pays the same on every wake."""
    took = 0.0
    for k in range(k0, k0 + ticks):
        time.sleep(H)
        began = time.thread_time()
        stacked.advance(k, values)
        took += time.thread_time() - began
    after = took * 1e6 / (ticks * len(stacked.steps))
    # The same for plain Python (a loop of 200 additions), without numpy or the step.
    plain_warm = plain_after = 0.0
    for k in range(2 * ticks):
        if k >= ticks:
            time.sleep(H)
        began = time.thread_time()
        total = 0
        for i in range(200):
            total += i
        spent = time.thread_time() - began
        if k >= ticks:
            plain_after += spent
        else:
            plain_warm += spent
    return {
        "advance_after_sleep_us_per_lane": after,
        "after_sleep_ratio": after / warm_us if warm_us else None,
        "plain_loop_us": {
            "warm": plain_warm * 1e6 / ticks,
            "after_sleep": plain_after * 1e6 / ticks,
        },
    }


def _stack_against_scalar(plan, lanes: int, ticks: int) -> dict:
    """us per lane and tick of ``lanes`` agents as one stack and as scalar steps (warm)."""
    from etoc_plant_sim import stack
    from etoc_plant_sim.plan import make_step

    def started() -> list:
        steps = [make_step(plan, i) for i in plan.ids[:lanes]]
        for step in steps:
            step.start()
        return steps

    stacked = stack.StepStack(started())
    values = [{j: (0.1, 0.2) for j in js} for js in stacked.model.slots]
    scalar = list(zip(started(), values, strict=True))

    def run_stack(k: int) -> None:
        stacked.advance(k, values)

    def run_scalar(k: int) -> None:
        for step, v in scalar:
            step.advance(k, v)

    cost = {}
    for name, run in (("stack", run_stack), ("scalar", run_scalar)):
        for k in range(100):
            run(k)
        began = time.thread_time()
        for k in range(100, 100 + ticks):
            run(k)
        cost[name] = (time.thread_time() - began) * 1e6 / (ticks * lanes)
    return {
        "lanes": lanes,
        "stack_us_per_lane": cost["stack"],
        "scalar_us_per_lane": cost["scalar"],
    }


def _beside_pauses(rec, pauses: dict, begin: float, end: float) -> dict:
    """The machine's own pauses while the ticks due in [begin, end) simulated seconds ran
    (bench/machine_pauses.py), and the largest lag they leave unexplained."""
    start = _start_unix(rec)
    if start is None:
        return {"machine_pauses": machine_pauses.summary(pauses)}
    late = [
        (start + (k + 1) * H, lag)
        for k, lag, *_ in _tick_lags(rec)
        if begin <= (k + 1) * H < end and lag > 0.002  # a pause shorter than 2 ms explains little
    ]
    return {
        "machine_pauses": machine_pauses.summary(pauses, start + begin, start + end),
        "lag_s_max_beyond_pauses": machine_pauses.beyond_pauses(pauses, late),
    }


def _window(rec, pauses: dict, begin: float, end: float) -> dict | None:
    """One soak window: its lag figures and events, and the machine's pauses in it."""
    lags = _window_lags(rec, H, begin, end)
    return None if lags is None else {**lags, **_beside_pauses(rec, pauses, begin, end)}


def _start_unix(rec) -> float | None:
    """The run's announced t = 0 (the supervisor's tick message; rtf 1 in the benches)."""
    ticks = rec.messages.get("/etoc/tick") or []
    return next((m.start_unix for m in ticks if m.start_unix > 0), None)


def deployment(
    n: int,
    ticks: int,
    per_process: int,
    workdir: Path,
    record_acks: bool = False,
    authenticated: bool = True,
) -> dict:
    options = ("--record-acks",) if record_acks else ()
    options += () if authenticated else ("--no-auth",)
    out, began_unix, total = _launch(n, ticks, per_process, workdir, *options)
    result = read_bag(out / "bag").result
    agent_peaks, supervisor_peak = _peaks(out)
    tick_cost = result["wall_seconds"] / ticks
    agent_cpu = sum(
        float(m[-1])
        for log in (out / "logs").glob("agent_*.log")
        if (m := TICKING_CPU.findall(log.read_text()))
    )
    cpu_per_tick = (agent_cpu + result["supervisor_cpu_s_ticking"]) / ticks
    return {
        "agents": n,
        "agents_per_process": per_process,
        "processes": -(-n // per_process),
        # The supervisor also took and recorded every per-tick acknowledgement.
        "record_acks": record_acks,
        # Every message tagged and checked (launch.sh's default; --no-auth for the cost).
        "authenticated": authenticated,
        "ticks": ticks,
        "h_s": H,
        "tick_cost_s": tick_cost,
        "real_time_factor": H / tick_cost,
        # From running launch.sh to every agent ready (imports, discovery, t = 0 broadcasts).
        "startup_s": result["ready_unix_time"] - began_unix,
        "launch_total_s": total,
        # The supervisor's own view: from its start (after resolving nothing yet) to ready.
        "supervisor_startup_s": result["startup_seconds"],
        "peak_rss_mib_per_agent_process": {
            "max": max(agent_peaks, default=None),
            "median": statistics.median(agent_peaks) if agent_peaks else None,
        },
        "peak_rss_mib_supervisor": supervisor_peak,
        # CPU seconds of every process while ticking, per tick: moves much less with the
        # machine's load than the wall-clock figures; h / (that / cores) bounds the
        # real-time factor a quiet machine could reach.
        "cpu_s_per_tick": cpu_per_tick,
        "cpu_bound_real_time_factor": H / (cpu_per_tick / os.cpu_count()),
        "load_average_1min": os.getloadavg()[0],
    }


def auth_cost(sizes: list[int], ticks: int, repeats: int, workdir: Path) -> dict:
    """The lockstep tick with and without authentication, interleaved run by run (the
    tick moves between runs by more than the cost measured, so one run each says little).
    """
    rows: dict[str, list[dict]] = {}
    for _ in range(repeats):
        for n in sizes:
            for authenticated in (True, False):
                row = deployment(n, ticks, per_process(n), workdir, authenticated=authenticated)
                rows.setdefault(f"{n}_{'auth' if authenticated else 'plain'}", []).append(row)
    out = {}
    for n in sizes:
        on, off = rows[f"{n}_auth"], rows[f"{n}_plain"]
        tick_on = statistics.median(r["tick_cost_s"] for r in on)
        tick_off = statistics.median(r["tick_cost_s"] for r in off)
        cpu_on = statistics.median(r["cpu_s_per_tick"] for r in on)
        cpu_off = statistics.median(r["cpu_s_per_tick"] for r in off)
        out[str(n)] = {
            "agents": n,
            "agents_per_process": per_process(n),
            "repeats": repeats,
            "tick_cost_s": {"authenticated": tick_on, "unauthenticated": tick_off},
            "tick_cost_ratio": tick_on / tick_off,
            "real_time_factor": {"authenticated": H / tick_on, "unauthenticated": H / tick_off},
            "cpu_s_per_tick": {"authenticated": cpu_on, "unauthenticated": cpu_off},
            "cpu_per_tick_ratio": cpu_on / cpu_off,
            "tick_cost_s_each": {
                "authenticated": [r["tick_cost_s"] for r in on],
                "unauthenticated": [r["tick_cost_s"] for r in off],
            },
        }
    return out


def per_process(n: int) -> int:
    """1 up to N = 4, then 4, 8 (the issue's limit for N = 64) and 16 beyond: on 2 cores
    a lockstep tick through 16 busy processes is mostly waiting for the scheduler."""
    return 1 if n <= 4 else 4 if n <= 16 else 8 if n <= 64 else 16


def _rss_mib(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/statm") as statm:
            return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return None


def _tick_lags(rec, h: float = H) -> Iterator[tuple[int, float, float, bool, bool]]:
    """Every agent's every tick from the bag's trajectories: (tick, lag on the agent's own
    clock, its step's seconds, broadcast?, control update?)."""
    for topic, msgs in rec.messages.items():
        if not topic.endswith("/trajectory"):
            continue
        for m in msgs:
            for k, seen, took, comm, control in zip(
                m.tick, m.clock_seen, m.compute_seconds, m.comm_fired, m.control_fired, strict=True
            ):
                yield k, seen - (k + 1) * h, took, bool(comm), bool(control)


def _window_lags(rec, h: float, begin: float, end: float) -> dict[str, float] | None:
    """p50/p99/max lag of the ticks due in [begin, end) simulated seconds, every agent."""
    lags, steps = [], []
    broadcasts = controls = 0
    for k, lag, took, comm, control in _tick_lags(rec, h):
        if begin <= (k + 1) * h < end:
            lags.append(lag)
            steps.append(took)
            broadcasts += comm
            controls += control
    if not lags:
        return None
    lags.sort()
    steps.sort()
    return {
        "p50": lags[len(lags) // 2],
        "p99": lags[min(len(lags) - 1, round(0.99 * (len(lags) - 1)))],
        "max": lags[-1],
        "count": len(lags),
        # The agents' own step per tick (the same code all run long): how fast the machine
        # was in this window, beside the lag it gave.
        "step_s_p50": steps[len(steps) // 2],
        # The scenario's own work in this window: its events are messages to publish and
        # record, so a window with more of them is busier whatever the runtime does.
        "broadcasts": broadcasts,
        "control_updates": controls,
    }


# The soak's thresholds reach their floor within 14 s (c1 e^{-0.5 t} = c0 = 1e-3 at 13.8 s),
# so its load is steady after the warm-up minute: with the other benches' c0 = 0 and
# gamma = 0.1 the control updates grew from 926 to 1991 a minute over 10 minutes (a soak
# of an earlier session), the lag with them. In memory (ROS-free, same seed), these give
# 2131 -> 2367 broadcasts and 1179 -> 1346 control updates a minute from minute 2 to 10.
SOAK_PARAMS = {"c0": 1e-3, "c0_comm": 1e-3, "gamma": 0.5, "gamma_comm": 0.5}


def _run_sampling_rss(
    scenario: Path, out: Path, agents_per_process: int
) -> list[tuple[float, dict[int, float]]]:
    """A realtime launch at the default agent_timeout; every 5 s once the agents are
    ready, the RSS of each process in the run's pid file (seconds since ready, MiB)."""
    proc = subprocess.Popen(
        ["bash", str(ROOT / "scripts" / "launch.sh"), str(scenario), "--out", str(out),
         "--agents-per-process", str(agents_per_process), "--clock", "realtime",
         "--startup-timeout", "600"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    samples: list[tuple[float, dict[int, float]]] = []
    began = None
    log = out / "logs" / "supervisor.log"
    while proc.poll() is None:
        time.sleep(5.0)  # a measurement interval, not synchronisation
        if began is None and log.exists() and "agents ready" in log.read_text():
            began = time.monotonic()
        if began is not None and (out / "pids").exists():
            pids = [int(x) for x in (out / "pids").read_text().split()]
            rss = {pid: r for pid in pids if (r := _rss_mib(pid)) is not None}
            if len(rss) == len(pids):
                samples.append((time.monotonic() - began, rss))
    proc.communicate()
    return samples


def soak(n: int, seconds: float, workdir: Path, window: float = 60.0) -> dict:
    """A long realtime run (default agent_timeout): RSS of every process and the lag in
    the first and the last ``window`` simulated seconds; the issue allows 10 % growth."""
    ticks = round(seconds / H)
    scenario = workdir / f"soak_n{n}.yaml"
    scenario.write_text(
        yaml.safe_dump(random_scenario_dict(n, seed=n, h=H, duration=ticks * H, params=SOAK_PARAMS))
    )
    out = workdir / f"soak_n{n}"
    busy_before = wait_idle()
    load_before = os.getloadavg()[0]
    with machine_pauses.watching(workdir, f"soak_n{n}") as pauses:
        samples = _run_sampling_rss(scenario, out, per_process(n))
    rec = read_bag(out / "bag")
    result = rec.result or {}
    early = [s for t, s in samples if t >= window]  # after the first minute's warm-up
    first, last = (early[0], early[-1]) if early else (None, None)

    def total(s: dict[int, float] | None) -> float | None:
        return None if s is None else sum(s.values())

    rss = {"start_mib": total(first), "end_mib": total(last)}
    if first and last:
        rss["growth"] = total(last) / total(first) - 1
        rss["max_process_growth"] = max(last[p] / first[p] - 1 for p in first if p in last)
    windows = [
        _window(rec, pauses, w * window, (w + 1) * window) for w in range(int(seconds // window))
    ]
    lag_start = _window_lags(rec, H, 0.0, window)
    lag_end = _window_lags(rec, H, seconds - window, seconds + H)
    warm = windows[1] if len(windows) > 1 else None  # the first minute after the warm-up

    def growth_to_end(start: dict | None) -> dict | None:
        if not (start and lag_end):
            return None
        return {k: lag_end[k] / start[k] - 1 for k in ("p50", "p99", "max", "step_s_p50")}

    return {
        "agents": n,
        "agents_per_process": per_process(n),
        "simulated_s": seconds,
        "h_s": H,
        "ended": result.get("ended", "cut short"),
        "detail": result.get("detail"),
        "lag_s": (result.get("realtime") or {}).get("lag_s"),
        "rss_all_processes": rss,
        "rss_samples": len(samples),
        "lag_first_window_s": lag_start,
        "lag_last_window_s": lag_end,
        "lag_growth": growth_to_end(lag_start),
        # The start as the RSS figures take it: the first window after the warm-up minute
        # (the first second's 4x broadcasts, the thresholds' decay to their floor).
        "lag_after_warmup_window_s": warm,
        "lag_growth_after_warmup": growth_to_end(warm),
        "params": SOAK_PARAMS,
        # Every window of the run, to tell a trend from the machine's own swings, with the
        # machine's own pauses in it (bench/machine_pauses.py).
        "lag_by_window_s": windows,
        "window_s": window,
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "cpu_busy_before": busy_before,
    }


def _size_and_seconds(text: str, seconds: float) -> tuple[int, float, int]:
    """``N``, ``N:SECONDS`` or ``N:SECONDS:PER_PROCESS`` of ``--realtime`` (N = 128 runs
    60 s: the issue's target; N = 256 at 32 agents per process: the issue allows 16 or 32)."""
    n, _, rest = text.partition(":")
    own, _, per = rest.partition(":")
    return int(n), float(own) if own else seconds, int(per) if per else per_process(int(n))


def realtime_only(args: argparse.Namespace) -> int:
    """``--realtime-only``: the realtime rows alone (bench/results/realtime.json)."""
    use_own_domain(82)
    sizes = [_size_and_seconds(s, args.realtime_seconds) for s in args.realtime.split(",") if s]
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
    with (
        contextlib.nullcontext(str(args.keep))
        if args.keep is not None
        else tempfile.TemporaryDirectory(prefix="etoc-bench-")
    ) as tmp:
        warm = stack_step_warm()
        rows = [
            {**realtime(n, seconds, per, Path(tmp), warm["stack_tick_us_per_lane"]), "repeat": r}
            for n, seconds, per in sizes
            for r in range(args.repeat)
        ]
        soaks = [soak(16, args.soak_seconds, Path(tmp))] if args.soak_seconds else []
    out = args.out
    if out == ROOT / "bench" / "results" / "deployment.json":
        out = ROOT / "bench" / "results" / "realtime.json"
    if not sizes and out.exists():  # --realtime "": the soak alone; the file keeps its rows
        rows = json.loads(out.read_text()).get("realtime", [])
        print(f"kept the {len(rows)} realtime rows of {out}")
    if not soaks and out.exists():  # no --soak-seconds: the rows alone; the file keeps its soak
        soaks = json.loads(out.read_text()).get("soak", [])
        print(f"kept the soak of {out}")
    doc = {"benchmark": "realtime", **machine(), "realtime": rows, "soak": soaks}
    doc["stack_step_warm"] = warm
    write_json(doc, out, indent=2)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="4,16,64,128")
    parser.add_argument(
        "--realtime",
        default="4,16",
        help="N of the realtime traffic runs; with --realtime-only N[:SECONDS[:PER_PROCESS]]",
    )
    parser.add_argument(
        "--record-acks",
        default="4,64",
        help="N of extra lockstep runs whose bag also records the acknowledgements",
    )
    parser.add_argument(
        "--one-process",
        default="4",
        help="N of extra lockstep runs with every agent node in one process (local bus)",
    )
    parser.add_argument(
        "--auth-sizes", default="4,64", help="N of the interleaved runs with and without auth"
    )
    parser.add_argument("--auth-repeats", type=int, default=3)
    parser.add_argument(
        "--auth-only",
        type=Path,
        metavar="JSON",
        help="only the interleaved runs with and without authentication, into JSON",
    )
    parser.add_argument("--realtime-seconds", type=float, default=10.0)
    parser.add_argument("--ticks", type=int, default=500)
    parser.add_argument("--rtt-samples", type=int, default=1000)
    parser.add_argument(
        "--barrier-ticks", type=int, default=3000, help="ticks of the DDS-only barrier (N = 4)"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "deployment.json")
    parser.add_argument("--smoke", action="store_true", help="N = 4, 50 ticks: CI keeps it working")
    parser.add_argument(
        "--realtime-only",
        action="store_true",
        help="only the --realtime runs (no lockstep, round trip or barrier), --repeat times each",
    )
    parser.add_argument("--repeat", type=int, default=1, help="with --realtime-only")
    parser.add_argument(
        "--keep", type=Path, help="with --realtime-only: run in this folder and keep the runs"
    )
    parser.add_argument(
        "--soak-seconds",
        type=float,
        default=0.0,
        help="with --realtime-only: also a realtime run of N = 16 this long (600: the issue's)",
    )
    args = parser.parse_args(argv)
    if args.realtime_only:
        return realtime_only(args)
    sizes = [4] if args.smoke else [int(s) for s in args.sizes.split(",")]
    ticks = 50 if args.smoke else args.ticks
    use_own_domain(82)
    if args.auth_only:
        with tempfile.TemporaryDirectory(prefix="etoc-bench-") as tmp:
            sizes = [int(s) for s in args.auth_sizes.split(",") if s]
            auth = auth_cost(sizes, ticks, args.auth_repeats, Path(tmp))
        doc = {"benchmark": "auth_cost", **machine(), "load_average_1min": os.getloadavg()[0]}
        write_json({**doc, "auth_cost": auth}, args.auth_only)
        return 0
    rtt = round_trip(100 if args.smoke else args.rtt_samples)
    runs = []
    with tempfile.TemporaryDirectory(prefix="etoc-bench-") as tmp:
        floor = barrier_floor(
            4,
            100 if args.smoke else args.barrier_ticks,
            rtt["median_s"],
            [] if args.smoke else [35, 70],
            Path(tmp),
        )
        for n in sizes:
            # Several agent nodes per process beyond N = 4: 2 cores cannot switch between
            # 16 or 64 busy Python processes every tick without losing most of the time.
            runs.append(deployment(n, ticks, per_process(n), Path(tmp)))
        for n in [] if args.smoke else [int(s) for s in args.one_process.split(",") if s]:
            runs.append(deployment(n, ticks, n, Path(tmp)))
        for n in [] if args.smoke else [int(s) for s in args.record_acks.split(",") if s]:
            runs.append(deployment(n, ticks, per_process(n), Path(tmp), record_acks=True))
        realtime_sizes = [4] if args.smoke else [int(s) for s in args.realtime.split(",") if s]
        seconds = 1.0 if args.smoke else args.realtime_seconds
        warm = stack_step_warm(ticks=200 if args.smoke else 2000)
        arithmetic = warm["stack_tick_us_per_lane"]
        rt_runs = [
            realtime(n, seconds, per_process(n), Path(tmp), arithmetic) for n in realtime_sizes
        ]
        auth_sizes = [4] if args.smoke else [int(s) for s in args.auth_sizes.split(",") if s]
        auth = auth_cost(auth_sizes, ticks, 1 if args.smoke else args.auth_repeats, Path(tmp))
    for run in runs:
        run["tick_cost_over_round_trip"] = run["tick_cost_s"] / rtt["median_s"]
    single = [r for r in runs if r["agents_per_process"] == 1]
    multi = [r for r in runs if r["agents_per_process"] > 1]
    memory = None
    if single and multi:
        one = single[0]["peak_rss_mib_per_agent_process"]["max"]
        big = max(multi, key=lambda r: r["agents_per_process"])
        k = big["agents_per_process"]
        memory = {
            "single_agent_process_mib": one,
            "agents_per_process": k,
            "process_of_k_agents_mib": big["peak_rss_mib_per_agent_process"]["max"],
            "per_extra_node_mib": (big["peak_rss_mib_per_agent_process"]["max"] - one) / (k - 1),
        }
    report = {
        "benchmark": "deployment",
        "smoke": args.smoke,
        **machine(),
        "round_trip": rtt,
        "barrier_floor": floor,
        "lockstep": runs,
        "memory": memory,
        "realtime": rt_runs,
        "stack_step_warm": warm,
        "auth_cost": auth,
    }
    write_json(report, args.out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
