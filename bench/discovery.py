"""Discovery: simple (multicast) against a Fast DDS discovery server; writes JSON.

On one host, for N = 16 and 64 (4 and 8 agents per process, lockstep, a short run): the
start-up time, from launch to every agent ready (the result record's ``ready_unix_time``
less the launch's start) and the supervisor's own ``startup_seconds``, and the CPU the
processes report in their last log lines. Runs of the two kinds alternate, so a
machine that slows down in the hour slows both.

Across network namespaces (``tests/support/netns.py``: a bridge and hosts h0..h4, the
supervisor on h0 and four agents, one per process, on each other host; root needed), at
N = 16: the bytes on the veths up to every agent ready (discovery, the plan and the
t = 0 broadcasts) and over the whole run, simple discovery on a LAN that passes
multicast against ``--discovery-server auto`` on one that passes none.

    python bench/discovery.py [--sizes 16,64] [--repeat 3] [--netns 16] [--out FILE] [--smoke]
"""

from __future__ import annotations

import argparse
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

from results_io import log_tails, machine, use_own_domain, write_json  # noqa: E402

from etoc_agent.records.reader import read_bag  # noqa: E402
from etoc_plant_sim.generate import random_scenario_dict  # noqa: E402
from tests.support import netns  # noqa: E402

H = 0.01
TICKS = 50
CPU = re.compile(r"CPU ([0-9.]+) s")
MODES = {"simple": [], "server": ["--discovery-server", "auto"]}


def per_process(n: int) -> int:
    return 4 if n <= 16 else 8


def random_scenario(n: int, seconds: float, workdir: Path) -> Path:
    """The bench's random scenario of ``n`` agents (seed n, h = 10 ms), ``seconds`` long."""
    path = workdir / f"random_n{n}_{seconds:g}s.yaml"
    path.write_text(yaml.safe_dump(random_scenario_dict(n, seed=n, h=H, duration=seconds)))
    return path


def _cpu_s(out: Path) -> float:
    """CPU seconds every etoc process of the run reports on its last log lines."""
    total = 0.0
    for log in (out / "logs").glob("*.log"):
        found = CPU.findall(log.read_text())
        if found:
            total += float(found[-1])
    return total


def launch_to_end(scenario: Path, out: Path, *options: str, watch=None) -> tuple[float, float]:
    """launch.sh to the end; (its start, Unix time; total wall seconds). ``watch(proc)``
    runs while it does."""
    began, began_unix = time.perf_counter(), time.time()
    proc = subprocess.Popen(
        ["bash", str(ROOT / "scripts" / "launch.sh"), str(scenario), "--out", str(out),
         "--startup-timeout", "300", *options],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    if watch is not None:
        watch(proc, out)
    _, stderr = proc.communicate(timeout=900)
    if proc.returncode != 0:
        raise RuntimeError(
            f"{out.name}: launch.sh exited {proc.returncode}: {stderr[-2000:]}{log_tails(out)}"
        )
    return began_unix, time.perf_counter() - began


def one_host(n: int, mode: str, workdir: Path, k: int) -> dict:
    out = workdir / f"n{n}_{mode}_{k}"
    began_unix, wall = launch_to_end(
        random_scenario(n, TICKS * H, workdir),
        out,
        "--agents-per-process",
        str(per_process(n)),
        *MODES[mode],
    )
    result = read_bag(out / "bag").result
    return {
        "agents": n,
        "mode": mode,
        "ended": result["ended"],
        "ready_after_launch_s": result["ready_unix_time"] - began_unix,
        "supervisor_startup_s": result["startup_seconds"],
        "launch_total_s": wall,
        "cpu_s_all_processes": _cpu_s(out),
    }


def across_namespaces(n: int, mode: str, workdir: Path, k: int) -> dict:
    hosts = ["h0", "h1", "h2", "h3", "h4"]
    options = ["--netns", "supervisor={h0}"]
    for i in range(1, n + 1):
        options += ["--netns", f"{i}={{h{1 + (i - 1) * 4 // n}}}"]
    out = workdir / f"netns_n{n}_{mode}_{k}"
    at_ready: dict[str, int] = {}

    def bytes_now() -> dict[str, int]:
        return {h: netns.bridge_bytes(h) for h in hosts}

    def watch(proc: subprocess.Popen, out: Path) -> None:
        log = out / "logs" / "supervisor.log"
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and "agents ready" in log.read_text():
                at_ready.update(bytes_now())
                return
            time.sleep(0.05)

    with netns.hosts(hosts, multicast=mode == "simple") as spaces:
        named = [o.format(**spaces) for o in options]
        began_unix, wall = launch_to_end(
            random_scenario(n, TICKS * H, workdir), out, *named, *MODES[mode], watch=watch
        )
        at_end = bytes_now()
    result = read_bag(out / "bag").result
    return {
        "agents": n,
        "mode": mode,
        "multicast_passes": mode == "simple",
        "ended": result["ended"],
        "ready_after_launch_s": result["ready_unix_time"] - began_unix,
        "bytes_on_veths_to_ready": sum(at_ready.values()) if at_ready else None,
        "bytes_on_veths_whole_run": sum(at_end.values()),
        "bytes_per_host_to_ready": at_ready or None,
        "launch_total_s": wall,
    }


def _medians(rows: list[dict], keys: list[str]) -> dict:
    out: dict = {}
    for n, mode in sorted({(r["agents"], r["mode"]) for r in rows}):
        some = [r for r in rows if (r["agents"], r["mode"]) == (n, mode)]
        out[f"n{n}_{mode}"] = {
            k: statistics.median(r[k] for r in some if r[k] is not None) for k in keys
        }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="16,64")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--netns", type=int, default=16, help="agents across namespaces (0: none)")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "discovery.json")
    parser.add_argument("--smoke", action="store_true", help="N = 4 only, once (CI)")
    args = parser.parse_args()
    if args.smoke:
        args.sizes, args.repeat, args.netns = "4", 1, 4
    use_own_domain(61)
    sizes = [int(s) for s in args.sizes.split(",") if s]
    with tempfile.TemporaryDirectory(prefix="etoc-discovery-") as tmp:
        work = Path(tmp)
        rows = [
            one_host(n, mode, work, k)
            for n in sizes for k in range(args.repeat) for mode in MODES
        ]  # fmt: skip
        netns_rows = []
        if args.netns:
            reason = netns.unavailable_reason()
            if reason is not None:
                raise SystemExit(f"discovery.py: --netns: {reason}")
            netns_rows = [
                across_namespaces(args.netns, mode, work, k)
                for k in range(args.repeat) for mode in MODES
            ]  # fmt: skip
    doc = {
        "benchmark": "discovery",
        **machine(),
        "ticks": TICKS,
        "one_host": rows,
        "one_host_medians": _medians(
            rows, ["ready_after_launch_s", "supervisor_startup_s", "cpu_s_all_processes"]
        ),
        "across_namespaces": netns_rows,
        "across_namespaces_medians": _medians(
            netns_rows,
            ["ready_after_launch_s", "bytes_on_veths_to_ready", "bytes_on_veths_whole_run"],
        ),
    }
    write_json(doc, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
