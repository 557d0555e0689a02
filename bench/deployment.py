"""Lockstep tick cost against the rclpy round trip, measured in one run; writes JSON.

For N agents (random weight-balanced digraphs, mixed 1st-3rd order plants, quadratic
costs, h = 10 ms) it launches the real deployment through ``scripts/launch.sh`` and
reads from the bag's result record the wall time of the ticking phase (tick cost and
real-time factor) and the start-up time; from the logs, each process's peak memory.
In the same run it measures the round trip of one message between two rclpy processes.

    python bench/deployment.py [--sizes 4,16,64] [--ticks 500] [--out FILE] [--smoke]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from results_io import machine, write_json  # noqa: E402

from etoc_agent.recording import read_bag  # noqa: E402
from etoc_plant_sim.generate import random_scenario_dict  # noqa: E402

H = 0.01
PEAK = re.compile(r"peak RSS ([0-9.]+) MiB")


def round_trip(samples: int) -> dict:
    """Median and spread of a publish -> echo -> receive loop between two processes."""
    import rclpy
    from etoc_msgs.msg import StateBroadcast

    from etoc_agent.qos import EVENT_QOS
    from etoc_agent.run_config import make_executor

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
    for seq in range(1, samples + 21):
        began = time.perf_counter()
        ping.publish(StateBroadcast(seq=seq))
        while not got or got[-1] != seq:
            executor.spin_once(timeout_sec=1.0)
        if seq > 20:  # the first round trips warm up discovery and allocation
            times.append(time.perf_counter() - began)
    stop.publish(StateBroadcast(seq=0))
    echo.wait(timeout=30)
    node.destroy_node()
    rclpy.shutdown()
    return {
        "samples": samples,
        "median_s": statistics.median(times),
        "p10_s": statistics.quantiles(times, n=10)[0],
        "p90_s": statistics.quantiles(times, n=10)[-1],
    }


def deployment(n: int, ticks: int, per_process: int, workdir: Path) -> dict:
    scenario = workdir / f"bench_n{n}.yaml"
    scenario.write_text(yaml.safe_dump(random_scenario_dict(n, seed=n, h=H, duration=ticks * H)))
    out = workdir / f"run_n{n}"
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
            "30",
            "--startup-timeout",
            "600",
        ],
        capture_output=True,
        text=True,
    )
    total = time.perf_counter() - began
    if proc.returncode != 0:
        raise RuntimeError(f"N={n}: launch.sh exited {proc.returncode}: {proc.stderr[-2000:]}")
    result = read_bag(out / "bag").result
    agent_peaks, supervisor_peak = [], None
    for log in sorted((out / "logs").glob("*.log")):
        found = PEAK.findall(log.read_text())
        if found and log.name == "supervisor.log":
            supervisor_peak = float(found[-1])
        elif found:
            agent_peaks.append(float(found[-1]))
    tick_cost = result["wall_seconds"] / ticks
    return {
        "agents": n,
        "agents_per_process": per_process,
        "processes": -(-n // per_process),
        "ticks": ticks,
        "h_s": H,
        "tick_cost_s": tick_cost,
        "real_time_factor": H / tick_cost,
        # From running launch.sh to every agent ready (imports, discovery, t = 0 broadcasts).
        "startup_s": result["ready_unix_time"] - began_unix,
        "launch_total_s": total,
        "peak_rss_mib_per_agent_process": {
            "max": max(agent_peaks, default=None),
            "median": statistics.median(agent_peaks) if agent_peaks else None,
        },
        "peak_rss_mib_supervisor": supervisor_peak,
    }


def per_process(n: int) -> int:
    return 1 if n <= 4 else 4 if n <= 16 else 8


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="4,16,64")
    parser.add_argument("--ticks", type=int, default=500)
    parser.add_argument("--rtt-samples", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "deployment.json")
    parser.add_argument("--smoke", action="store_true", help="N = 4, 50 ticks: CI keeps it working")
    args = parser.parse_args(argv)
    sizes = [4] if args.smoke else [int(s) for s in args.sizes.split(",")]
    ticks = 50 if args.smoke else args.ticks
    os.environ.setdefault("ROS_DOMAIN_ID", str(201 + os.getpid() % 30))
    rtt = round_trip(100 if args.smoke else args.rtt_samples)
    runs = []
    with tempfile.TemporaryDirectory(prefix="etoc-bench-") as tmp:
        for n in sizes:
            # Several agent nodes per process beyond N = 4: 2 cores cannot switch between
            # 16 or 64 busy Python processes every tick without losing most of the time.
            runs.append(deployment(n, ticks, per_process(n), Path(tmp)))
    for run in runs:
        run["tick_cost_over_round_trip"] = run["tick_cost_s"] / rtt["median_s"]
    report = {
        "benchmark": "deployment",
        "smoke": args.smoke,
        **machine(),
        "round_trip": rtt,
        "lockstep": runs,
    }
    write_json(report, args.out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
