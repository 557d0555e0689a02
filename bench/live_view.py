"""The live view's cost (launch.sh --live): realtime N = 16 (4 agents per process), with
no live view, with one and no client, with a client that reads every channel, and with
a client that subscribes to every channel and then reads nothing for 30 s behind a 4 KiB
socket buffer. Per run: the lag the supervisor recorded, its CPU per agent-tick while
ticking, and what the live view sent and held back. The four kinds alternate within
each repeat, so a machine that slows down in the hour slows them all.

    python bench/live_view.py [--agents 16] [--agents-per-process 4] [--seconds 40]
                              [--stuck-seconds 30] [--repeat 2] [--out FILE] [--smoke]
"""

from __future__ import annotations

import argparse
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from discovery import launch_to_end, random_scenario  # noqa: E402
from results_io import machine, use_own_domain, write_json  # noqa: E402

from etoc_agent.records.reader import read_bag  # noqa: E402
from tests.support.foxglove_client import FoxgloveClient  # noqa: E402

KINDS = ("off", "no_client", "reading", "stuck_30s")
STUCK_S = 30.0  # how long the stuck viewer reads nothing (--stuck-seconds)


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _viewer(kind: str, port: int, channels: int, got: dict, stop: threading.Event) -> None:
    """A client in a thread of the bench: connects once the supervisor serves, subscribes
    to everything, then reads (or, stuck, reads nothing for STUCK_S first)."""
    options = {"receive_buffer": 4096, "max_queue": 4} if kind == "stuck_30s" else {}
    client = None
    while client is None and not stop.is_set():
        try:
            client = FoxgloveClient(f"ws://127.0.0.1:{port}", **options)
        except OSError:
            stop.wait(0.2)
    if client is None:
        return
    try:
        deadline = time.monotonic() + 20
        while len(client.channels) < channels and time.monotonic() < deadline:
            client.pump(0.2)  # every channel advertised (they come in several messages)
        got["channels_subscribed"] = len(client.channels)
        client.subscribe(*client.channels)
        if kind == "stuck_30s":
            client.pump(1.0)
            got["before_stop"] = sum(len(m) for m in client.messages.values())
            stop.wait(got["stuck_s"])
        while not stop.is_set() and not client.closed:
            client.pump(0.2)
        got["received"] = sum(len(m) for m in client.messages.values())
    finally:
        client.close()


def one_run(
    kind: str, agents: int, per_process: int, seconds: float, stuck_s: float, workdir: Path, k: int
) -> dict:
    out = workdir / f"{kind}_{k}"
    options = ["--clock", "realtime", "--agents-per-process", str(per_process)]
    port = _port()
    if kind != "off":
        options += ["--live", str(port), "--live-rate", "20"]
    got: dict = {"stuck_s": stuck_s} if kind == "stuck_30s" else {}
    stop = threading.Event()
    viewer = None
    if kind in ("reading", "stuck_30s"):
        served = 3 * agents + 4  # state, control, trajectory; /clock, tick, status, diagnostics
        viewer = threading.Thread(target=_viewer, args=(kind, port, served, got, stop), daemon=True)
        viewer.start()
    try:
        launch_to_end(random_scenario(agents, seconds, workdir), out, *options)
    finally:
        stop.set()
        if viewer is not None:
            viewer.join(timeout=30)
    result = read_bag(out / "bag").result
    ticks = result["ticks_completed"] * agents
    return {
        "kind": kind,
        "agents": agents,
        "agents_per_process": per_process,
        "simulated_s": seconds,
        "ended": result["ended"],
        "lag_s": result["realtime"]["lag_s"],
        "skew_s": result["realtime"]["skew_s"],
        "supervisor_cpu_s_per_agent_tick": result["supervisor_cpu_s_ticking"] / ticks,
        "live_view": result.get("live_view"),
        "client": got or None,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=16)
    parser.add_argument("--agents-per-process", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=40.0)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--stuck-seconds", type=float, default=STUCK_S)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "live_view.json")
    parser.add_argument("--smoke", action="store_true", help="N = 4, 8 s runs, stuck 3 s (CI)")
    args = parser.parse_args()
    if args.smoke:
        args.agents, args.seconds, args.stuck_seconds, args.repeat = 4, 8.0, 3.0, 1
    if args.seconds < args.stuck_seconds + 5:
        raise SystemExit("live_view.py: --seconds: at least --stuck-seconds + 5")
    use_own_domain(41)
    with tempfile.TemporaryDirectory(prefix="etoc-live-") as tmp:
        rows = [
            one_run(
                kind, args.agents, args.agents_per_process, args.seconds, args.stuck_seconds,
                Path(tmp), k,
            )
            for k in range(args.repeat) for kind in KINDS
        ]  # fmt: skip
    doc = {"benchmark": "live_view", **machine(), "stuck_s": args.stuck_seconds, "runs": rows}
    write_json(doc, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
