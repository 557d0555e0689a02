"""The supervisor process: rclpy up, signals taken, the node spun until the run ends,
the bag finished on every exit path, and the exit status (``contracts.EXIT_*``).

Apart from ``supervisor_node.py`` so that the node holds the run and this the process.
"""

from __future__ import annotations

import gc
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import rclpy
from rclpy.executors import ExternalShutdownException

from etoc_agent.ros.discovery import become_super_client
from etoc_agent.ros.executor import cpu_seconds, make_executor, name_crashes, peak_rss_mib
from etoc_agent.ros.qos import use_dds_profile
from etoc_agent.runtime.contracts import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    EXIT_SUSPECT,
    STOP_LINGER_MAX_S,
    STOP_LINGER_S,
)
from etoc_plant_sim.errors import EtocError

if TYPE_CHECKING:
    from etoc_agent.ros.supervisor_node import SupervisorNode

__all__ = ["run_supervisor"]


def run_supervisor(make_node: Callable[[], SupervisorNode], args: Sequence[str] | None) -> int:
    """``etoc-supervisor``: bad input exits 2 with one line, a signal ends the run cleanly."""
    argv = list(sys.argv if args is None else ["etoc-supervisor", *args])
    name_crashes()
    use_dds_profile()
    become_super_client()
    rclpy.init(args=argv, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    interrupted: list[str] = []
    signal.signal(signal.SIGINT, lambda *_: interrupted.append("SIGINT"))
    signal.signal(signal.SIGTERM, lambda *_: interrupted.append("SIGTERM"))
    # launch.sh: an agent process died with no restart to come. A silent agent is then
    # named after agent_timeout, without the grace a restart gets (it waited 30 s) or the
    # start-up's longer patience.
    given_up: list[int] = []
    signal.signal(signal.SIGUSR1, lambda *_: given_up.append(1))
    node = None
    try:
        node = make_node()
        executor = make_executor()
        executor.add_node(node)
        # The scenario, the plan and the modules (sympy, scipy, networkx: 113 000 objects)
        # live as long as the process: out of the collector's sight, a full collection no
        # longer walks them (160 ms each; py-spy put 14 % of the supervisor's samples at
        # N = 64 in the allocations that set them off).
        gc.freeze()
        while node.exit_code is None and not interrupted:
            executor.spin_once(timeout_sec=0.2)
            if given_up:
                given_up.clear()
                node.clock.respawn_grace = 0.0
                node.clock.died |= _died(str(node.run["died_file"]))
        if interrupted and node.exit_code is None:
            node.close(EXIT_INTERRUPTED, f"interrupted by {interrupted[0]}")
        # Let the stop tick and the last messages reach everyone before leaving: after a
        # fault, longer while live agents have not said FINAL (contracts.STOP_LINGER_S).
        began = time.monotonic()
        while (spent := time.monotonic() - began) < STOP_LINGER_S or (
            spent < STOP_LINGER_MAX_S and node.clock.awaiting_final(time.monotonic())
        ):
            executor.spin_once(timeout_sec=0.05)
        node.close()
        return _report(node)
    except EtocError as exc:
        print(f"etoc-supervisor: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ExternalShutdownException:
        if node is not None:
            node.close(EXIT_INTERRUPTED, "shut down from outside")
        return EXIT_INTERRUPTED
    finally:
        if node is not None:
            node.bag.finish()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def _died(path: str) -> set[int]:
    """The agents of the processes launch.sh saw die for good (its ``died_file``)."""
    try:
        text = Path(path).read_text() if path else ""
    except OSError:
        return set()
    return {int(i) for line in text.split() for i in line.split(",") if i.isdigit()}


def _report(node: SupervisorNode) -> int:
    """The last log line, the bag's path on stdout, a non-zero ending on stderr."""
    counts = node.bag.counts()
    node.get_logger().info(
        f"run ended ({node.result['ended']}): {node.detail}; bag {node.bag.directory} "
        f"with {sum(counts.values())} messages; peak RSS {peak_rss_mib():.1f} MiB; "
        f"CPU {cpu_seconds():.2f} s"
    )
    print(f"etoc-supervisor: bag: {node.bag.directory}", flush=True)
    if node.ops.server.words:  # the run went on; what comes next would not find its peers
        print(f"etoc-supervisor: warning: {node.ops.server.words}", file=sys.stderr, flush=True)
    overloaded = node.result.get("overloaded")
    if overloaded and not node.exit_code:  # a failed run's detail leads with it
        print(f"etoc-supervisor: warning: {overloaded}", file=sys.stderr, flush=True)
    if node.exit_code:
        what = "warning" if node.exit_code == EXIT_SUSPECT else "error"
        print(f"etoc-supervisor: {what}: {node.detail}", file=sys.stderr, flush=True)
    return node.exit_code or 0
