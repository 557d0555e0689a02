"""An agent process: ``--agent-ids``, one node each, and the one loop that spins them.

The loop empties the local bus after every spin, beats every agent's heartbeat and, in
realtime, steps every agent of the process whose tick is due (absolute due times, not a
timer per node). Apart from ``agent_node.py`` so that the node holds one agent and this
the process.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import rclpy
from rclpy.executors import Executor

from etoc_agent.ros.agent_io import AgentIO, close_checkpoints
from etoc_agent.ros.executor import (
    STOPPED,
    batch_scheduling,
    cpu_seconds,
    interrupted,
    make_executor,
    name_crashes,
    peak_rss_mib,
    serve_ready,
    tight_timer_slack,
)
from etoc_agent.ros.qos import use_dds_profile
from etoc_agent.runtime.contracts import (
    EXIT_BAD_INPUT,
    EXIT_FAULT,
    EXIT_INTERRUPTED,
    HEARTBEAT_S,
    SETTLE_S,
)
from etoc_agent.runtime.cpu_split import CpuSplit, NoBooks
from etoc_agent.runtime.local_bus import LocalBus
from etoc_agent.runtime.process_clock import STACK_MIN_LANES, ProcessClock
from etoc_plant_sim.errors import EtocError

if TYPE_CHECKING:
    from etoc_agent.ros.agent_node import AgentNode

__all__ = ["SERVE_BUDGET_S", "run_agents"]

# After each wait, the process serves what else DDS has queued for at most this long: a
# flood of forged messages leaves the ticks their turn (executor.serve_ready).
SERVE_BUDGET_S = 0.02


def _taken() -> int:
    return AgentIO.taken


def stack_min_lanes() -> int:
    """``$ETOC_STACK_MIN_LANES`` (an integer >= 2), or ``STACK_MIN_LANES``: the fewest
    lanes due on one tick that take it as one stack (a machine whose break-even differs;
    the tests, to stack a few agents)."""
    text = os.environ.get("ETOC_STACK_MIN_LANES", "")
    if not text:
        return STACK_MIN_LANES
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 2:
        raise EtocError(f"ETOC_STACK_MIN_LANES: expected an integer >= 2, got {text!r}")
    return value


def _agent_ids(text: str) -> list[int]:
    try:
        ids = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of ids: {text!r}") from None
    if not ids:
        raise argparse.ArgumentTypeError("no agent ids given")
    return ids


def run_agents(
    make_node: Callable[[int, LocalBus], AgentNode], args: Sequence[str] | None, description: str
) -> int:
    """``etoc-agent``: bad input exits 2 with one line, a failed agent 1, a signal 130."""
    argv = list(sys.argv if args is None else ["etoc-agent", *args])
    name_crashes()
    tight_timer_slack()  # realtime waits end on time (lag p50 0.31 -> 0.28 ms, N = 16)
    use_dds_profile()
    rclpy.init(args=argv)
    parser = argparse.ArgumentParser(prog="etoc-agent", description=description)
    parser.add_argument("--agent-ids", type=_agent_ids, required=True)
    options = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    nodes: list[AgentNode] = []
    executor = make_executor()
    bus = LocalBus()
    for agent_id in options.agent_ids:
        bus.host(agent_id)
    status = 0
    try:
        min_lanes = stack_min_lanes()  # a bad value: one line, before any node starts
        for agent_id in options.agent_ids:
            node = make_node(agent_id, bus)
            nodes.append(node)
            executor.add_node(node)
        if nodes[0].run["clock_mode"] == "lockstep":  # realtime waits must end on time
            batch_scheduling()
        split = _spin(nodes, executor, bus, min_lanes)
        settled = time.monotonic() + SETTLE_S
        for node in nodes:
            if late := node.io.settle(settled):
                node.get_logger().warning(f"not acknowledged before leaving: {late}")
        for node in nodes:
            if node.error:
                raise EtocError(node.error)
            if node.failed:
                node.get_logger().error(node.failed)
                status = EXIT_FAULT
        _report(nodes, split)
    except EtocError as exc:
        print(f"etoc-agent: error: {exc}", file=sys.stderr)
        status = EXIT_BAD_INPUT
    except STOPPED as exc:
        if not interrupted(exc):
            raise
        status = EXIT_INTERRUPTED
    finally:
        for error in close_checkpoints():
            print(f"etoc-agent: warning: {error}", file=sys.stderr)
        for node in nodes:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


def _spin(
    nodes: list[AgentNode], executor: Executor, bus: LocalBus, min_lanes: int
) -> CpuSplit | None:
    """Until every agent of the process is done: one loop for the process's realtime
    ticks, its agents' heartbeats (every ``HEARTBEAT_S``, not a timer per node: each timer
    was a wake of its own, 4 a second per agent) and DDS. Returns where the main thread's
    CPU went once the first tick came (realtime; None: lockstep, or no tick came)."""
    realtime = nodes[0].run["clock_mode"] == "realtime"  # lockstep: no due times
    ticks = ProcessClock(min_lanes)
    beat = time.monotonic() + HEARTBEAT_S
    split: CpuSplit | None = None
    books = CpuSplit() if realtime else NoBooks()  # the start's, dropped at the first tick
    while rclpy.ok() and not all(n.done for n in nodes):
        # Each agent's due time, once a wake: a callback in the spin below may move one
        # (a tick message, a stop), and due_tick decides from the agent's clock whether
        # its tick is due, so a stale due time at most leaves a tick to the next round,
        # whose wait is then zero.
        dues = [n.next_due() for n in nodes] if realtime else []
        due = min((d for d in dues if d is not None), default=None)
        wait = 0.5 if due is None else due - time.time()
        books.mark("due")
        before = AgentIO.taken
        executor.spin_once(timeout_sec=max(0.0, min(wait, beat - time.monotonic())))
        if AgentIO.taken != before:  # a wait that ended on a message: others may wait too
            serve_ready(executor, _taken, SERVE_BUDGET_S)
        books.mark("receive")
        # Only callbacks post to the bus: empty it before waiting on DDS again. A
        # ring of co-located agents runs here until it needs a message from outside
        # (at most the supervisor's horizon); py-spy showed a spin_once per round
        # cost more than the deliveries themselves.
        while bus.drain():
            pass
        books.mark("bus")
        if realtime and split is None and any(n.cpu_at_start is not None for n in nodes):
            split = books = CpuSplit()
        if realtime:
            # One loop steps every agent of the process whose tick is due, at the
            # absolute due times start + (k + 1) h / rtf (not a timer per node), and
            # those due on the same tick as one stack (process_clock.py).
            wall = time.time()
            ticking = [n for n, d in zip(nodes, dues, strict=True) if d is not None and d <= wall]
            protocols = [n.protocol for n in ticking if n.protocol is not None]  # all of them
            books.mark("due")
            if protocols:
                sent = ticks.on_clock(protocols, time.monotonic(), wall, time.time)
                books.mark("protocol")
                books.add("stack", ticks.take_stack_seconds(), within="protocol")
                for node, out in zip(ticking, sent, strict=True):
                    node.io.send(out)
                books.mark("send")
            while bus.drain():
                pass
            books.mark("bus")
        if (now := time.monotonic()) >= beat:
            beat = max(beat + HEARTBEAT_S, now)
            wall = time.time()
            for node in nodes:
                node.heartbeat(now, wall)
            books.mark("heartbeat")
    return split


def _report(nodes: list[AgentNode], split: CpuSplit | None) -> None:
    """The process's last log lines: where its CPU went while ticking, then events, memory
    and CPU (the benchmarks read both)."""
    if split is not None:
        nodes[0].get_logger().info(split.render())
    protocols = [n.protocol for n in nodes if n.protocol is not None]
    started = min((n.cpu_at_start for n in nodes if n.cpu_at_start is not None), default=None)
    ticking = cpu_seconds() - started if started is not None else 0.0
    nodes[0].get_logger().info(
        f"agents {[n.agent_id for n in nodes]} done: "
        f"{sum(p.comm_events for p in protocols)} broadcasts, "
        f"{sum(p.control_events for p in protocols)} control updates; "
        f"peak RSS {peak_rss_mib():.1f} MiB; CPU {cpu_seconds():.2f} s, "
        f"{ticking:.3f} s of it while ticking"
    )
