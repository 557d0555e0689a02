"""One rclpy node per agent: the protocol state machine (``protocol.py``) wired to rclpy.

The node needs only its id. It takes the resolved run from the supervisor's latched
``/etoc/plan`` topic, so no scenario file (and no sympy, python-control, scipy or
networkx) is needed on the agent's host. It then listens to its in-neighbours' state
topics and the tick topic, and publishes what the protocol returns: ``(z, v)`` on its
state topic only on a communication event, ``u`` on its control topic only on a control
event, a small acknowledgement per lockstep tick on its ack topic (which its
out-neighbours wait for: the lockstep barrier is decentralised), batches of per-tick
reports on its trajectory topic, and READY / WAITING / FINAL on its telemetry topic.

Run one agent per process, or several in one process (still one node each)::

    etoc-agent --agent-ids 1,2,3 [--ros-args -p clock_mode:=realtime ...]

Nodes of one process take each other's broadcasts and acknowledgements straight from the
sender (``local_bus.py``), not through DDS; they still publish everything on DDS.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Any, assert_never

import rclpy
from etoc_msgs.msg import Ack, ControlUpdate, Plan, StateBroadcast, Telemetry, Tick, Trajectory
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from etoc_agent.ros.auth import load_auth
from etoc_agent.ros.convert import ack_bytes, control_msg, report_msg, state_bytes, trajectory_msg
from etoc_agent.ros.executor import cpu_seconds, make_executor, peak_rss_mib
from etoc_agent.ros.params import declare
from etoc_agent.ros.qos import ACK_QOS, EVENT_QOS, PLAN_READER_QOS, TICK_QOS
from etoc_agent.runtime.checkpoint import checkpoint_path
from etoc_agent.runtime.checkpoint import read as read_checkpoint
from etoc_agent.runtime.checkpoint import write as write_checkpoint
from etoc_agent.runtime.contracts import (
    AGENT_DEFAULTS,
    EXIT_BAD_INPUT,
    EXIT_FAULT,
    EXIT_INTERRUPTED,
    HEARTBEAT_S,
    RUN_DEFAULTS,
    agent_node_name,
)
from etoc_agent.runtime.faults import parse_fault
from etoc_agent.runtime.keys import SUPERVISOR_ID
from etoc_agent.runtime.local_bus import LocalAck, LocalBus
from etoc_agent.runtime.protocol import AgentProtocol, Publish
from etoc_msgs_schema import (
    PLAN_TOPIC,
    TICK_TOPIC,
    ack_topic,
    cdr,
    control_topic,
    state_topic,
    telemetry_topic,
    trajectory_topic,
)
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.plan import RunPlan, make_step

__all__ = ["AgentNode", "main"]


class AgentNode(Node):
    """An agent of the run; ``done`` once the supervisor ends the run (or it fails)."""

    def __init__(self, agent_id: int, bus: LocalBus) -> None:
        super().__init__(
            agent_node_name(agent_id), parameter_overrides=[Parameter("agent_id", value=agent_id)]
        )
        values = declare(self, {**AGENT_DEFAULTS, **RUN_DEFAULTS})
        self.agent_id = agent_id
        self.bus = bus  # the other agents of this process
        self._local_out: list[int] = []  # co-located out-neighbours
        self.run = values
        self.protocol: AgentProtocol | None = None
        self.cpu_at_start: float | None = None  # CPU seconds when the run's first tick came
        self.error: str | None = None  # bad input (a plan that does not name this agent)
        self.auth = load_auth(values, [agent_id], [SUPERVISOR_ID, agent_id])
        self.rejected: dict[str, int] = {}  # topic -> messages that failed their check
        self._out: list[int] = [SUPERVISOR_ID]  # who a broadcast is tagged for
        self._ack_out: list[int] = []  # who an acknowledgement is tagged for
        self._decode_state = cdr.decoder("etoc_msgs/msg/StateBroadcast")
        self._pubs = {
            "state": self.create_publisher(StateBroadcast, state_topic(agent_id), EVENT_QOS),
            "control": self.create_publisher(ControlUpdate, control_topic(agent_id), EVENT_QOS),
            "report": self.create_publisher(Telemetry, telemetry_topic(agent_id), EVENT_QOS),
            "batch": self.create_publisher(Trajectory, trajectory_topic(agent_id), EVENT_QOS),
            "ack": self.create_publisher(Ack, ack_topic(agent_id), ACK_QOS),
        }
        decode_plan = cdr.decoder("etoc_msgs/msg/Plan")
        # A deeper reader queue than the writer's: a forged plan latched first cannot push
        # the supervisor's out of it (each writer's latched sample arrives on its own).
        self._plan_sub = self.create_subscription(
            Plan,
            PLAN_TOPIC,
            lambda data: self._on_plan(data, decode_plan(data)),  # type: ignore[arg-type]
            PLAN_READER_QOS,
            raw=True,
        )

    @property
    def done(self) -> bool:
        return self.error is not None or (self.protocol is not None and self.protocol.done)

    @property
    def failed(self) -> str | None:
        return self.protocol.failed if self.protocol is not None else None

    def _authentic(self, topic: str, data: bytes, sender: int, msg) -> bool:
        """Check ``data`` before anything of it is used; a failure is counted and logged."""
        why = self.auth.check(topic, data, sender, msg.mac_to)
        if why is not None:
            self._reject(topic, sender, why)
        return why is None

    def _reject(self, topic: str, sender: int, why: str) -> None:
        count = self.rejected[topic] = self.rejected.get(topic, 0) + 1
        if count & (count - 1) == 0:  # the 1st, 2nd, 4th, ... of a topic: named, not a flood
            self.get_logger().warning(f"rejected message {count} on {topic}: {why}")
        if self.protocol is not None and sender in self.protocol.inbox.links:
            self.protocol.inbox.reject(sender, "unauthenticated")

    def _on_plan(self, data: bytes, msg) -> None:
        # Every plan is checked, also after ours came: a forged one is named whenever it
        # arrives (the order of latched samples from several writers is DDS's to choose).
        if self.auth.on and msg.run_id != self.run["run_id"]:
            self._reject(PLAN_TOPIC, SUPERVISOR_ID, f"run id {msg.run_id!r}: not this run's")
            return
        if not self._authentic(PLAN_TOPIC, data, SUPERVISOR_ID, msg) or self.protocol is not None:
            return
        try:
            plan = RunPlan.from_json(msg.plan, PLAN_TOPIC)
            step = make_step(plan, self.agent_id)
            fault = parse_fault(str(self.run["fault"]), set(plan.ids))
        except EtocError as exc:
            self.error = f"{self.get_name()}: {exc}"
            return
        checkpoints = str(self.run["checkpoint_dir"])
        self.protocol = AgentProtocol(
            step,
            plan.params.n_ticks,
            str(self.run["clock_mode"]),
            float(self.run["agent_timeout"]),
            fault,
            now=time.monotonic(),
            incarnation=int(self.run["incarnation"]),
            checkpointing=bool(checkpoints) and self.run["clock_mode"] == "realtime",
        )
        p = self.protocol
        self._checkpoint = checkpoint_path(checkpoints, self.agent_id) if checkpoints else None
        if p.mine is not None:
            self.get_logger().warning(f"FAULT INJECTION: {p.mine.describe()}")
        i = self.agent_id
        remote = [j for j in p.neighbours if not self.bus.wants(i, j)]
        out = [k for k in plan.ids if k != i and i in plan.agent(k).in_weights]
        self._local_out = [k for k in out if self.bus.wants(k, i)]
        self._out = [k for k in out if k not in self._local_out] + [SUPERVISOR_ID]
        self._ack_out = self._out if self.run["record_acks"] else self._out[:-1]
        if self.auth.on:  # the neighbours' public keys are checked now that we know them
            self.auth = load_auth(self.run, [i], [SUPERVISOR_ID, *plan.ids])
        self.bus.listen(i, self._on_local)
        for j in remote:
            self.create_subscription(
                StateBroadcast,
                state_topic(j),
                lambda data, j=j: self._on_state(j, data),  # type: ignore[misc]
                EVENT_QOS,
                raw=True,
            )
        decode_ack = cdr.decoder("etoc_msgs/msg/Ack")
        for j in remote:
            self.create_subscription(
                Ack,
                ack_topic(j),
                lambda data, j=j: self._on_ack(j, data, decode_ack(data)),  # type: ignore[misc]
                ACK_QOS,
                raw=True,
            )
        decode_tick = cdr.decoder("etoc_msgs/msg/Tick")

        def on_tick(data: bytes) -> None:
            msg = decode_tick(data)
            if not self._authentic(TICK_TOPIC, data, SUPERVISOR_ID, msg):
                return
            if self.cpu_at_start is None:
                self.cpu_at_start = cpu_seconds()
            self._send(p.on_tick(msg, time.monotonic(), time.time()))

        self.create_subscription(Tick, TICK_TOPIC, on_tick, TICK_QOS, raw=True)
        # Wall time: these must fire whatever the supervisor does.
        steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(
            HEARTBEAT_S,
            lambda: self._send(p.on_heartbeat(time.monotonic(), time.time())),
            clock=steady,
        )
        # Realtime ticks: the process loop (main) wakes at p.next_due() and calls on_due.
        if p.incarnation > 0 and p.clock_mode == "realtime":
            saved: dict[str, Any] | None = None
            why = "no checkpoint folder given"
            if self._checkpoint is not None:
                saved, why = read_checkpoint(
                    self._checkpoint, self.agent_id, plan.params.n_ticks, plan.params.h
                )
            how = f"resuming from {why}" if saved else f"{why}: rejoining from the initial state"
            self.get_logger().warning(f"agent {i}: restarted (incarnation {p.incarnation}); {how}")
            self._send(p.resume(time.monotonic(), saved))
        else:
            self._send(p.start(time.monotonic()))

    def next_due(self) -> float | None:
        """Realtime: the Unix time this agent's next tick falls due (None: none to come)."""
        return None if self.protocol is None else self.protocol.next_due()

    def on_due(self, wall: float) -> None:
        """Realtime: take every tick due by ``wall`` on this agent's own clock."""
        assert self.protocol is not None
        self._send(self.protocol.on_clock(time.monotonic(), wall))

    def _on_state(self, j: int, data: bytes) -> None:
        msg = self._decode_state(data)
        assert self.protocol is not None  # subscribed once the plan made it
        if self._authentic(state_topic(j), data, j, msg):
            self._send(self.protocol.on_state(j, msg, time.monotonic()))

    def _on_ack(self, j: int, data: bytes, msg) -> None:
        assert self.protocol is not None
        if self._authentic(ack_topic(j), data, j, msg):
            self._send(self.protocol.on_ack(j, msg, time.monotonic()))

    def _on_local(self, kind: str, sender: int, msg) -> None:
        """A co-located in-neighbour's broadcast or acknowledgement (``LocalBus``)."""
        p, now = self.protocol, time.monotonic()
        assert p is not None, "the local bus delivers only after the plan"
        self._send(p.on_state(sender, msg, now) if kind == "state" else p.on_ack(sender, msg, now))

    def _send(self, publishes: list[Publish]) -> None:
        i = self.agent_id
        incarnation = self.protocol.incarnation if self.protocol is not None else 0
        for out in publishes:
            kind, data = out.kind, out.data
            if kind == "checkpoint":
                assert self._checkpoint is not None  # the protocol checkpoints only then
                write_checkpoint(self._checkpoint, data)
                continue
            if kind == "state":
                raw = state_bytes(i, data, incarnation)
                self._pubs["state"].publish(self.auth.seal(i, state_topic(i), raw, self._out))
                if self._local_out:
                    self.bus.post("state", i, self._decode_state(raw), self._local_out)
            elif kind == "control":
                msg = control_msg(i, data[0], data[1])
                msg.incarnation = incarnation
                self._pubs["control"].publish(self._to_supervisor(control_topic(i), msg))
            elif kind == "ack":
                raw = ack_bytes(i, data[0], data[1], incarnation)
                self._pubs["ack"].publish(self.auth.seal(i, ack_topic(i), raw, self._ack_out))
                if self._local_out:
                    self.bus.post("ack", i, LocalAck(i, *data), self._local_out)
            elif kind == "batch":
                msg = trajectory_msg(i, data)
                msg.incarnation = incarnation
                self._pubs["batch"].publish(self._to_supervisor(trajectory_topic(i), msg))
            elif kind == "report":
                msg = report_msg(i, data)
                msg.incarnation = incarnation
                self._pubs["report"].publish(self._to_supervisor(telemetry_topic(i), msg))
            elif kind == "dropped":
                self.get_logger().warning(str(data))
            else:
                assert_never(kind)

    def _to_supervisor(self, topic: str, msg) -> bytes:
        return self.auth.seal(self.agent_id, topic, msg, (SUPERVISOR_ID,))


def _wait(nodes: list[AgentNode], longest: float = 0.5) -> float:
    """How long the process may wait on DDS: until its next realtime tick falls due."""
    dues = [d for n in nodes if (d := n.next_due()) is not None]
    if not dues:
        return longest
    return min(longest, max(0.0, min(dues) - time.time()))


def _agent_ids(text: str) -> list[int]:
    try:
        ids = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of ids: {text!r}") from None
    if not ids:
        raise argparse.ArgumentTypeError("no agent ids given")
    return ids


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else ["etoc-agent", *args])
    rclpy.init(args=argv)
    parser = argparse.ArgumentParser(prog="etoc-agent", description=__doc__.split("\n")[0])
    parser.add_argument("--agent-ids", type=_agent_ids, required=True)
    options = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    nodes: list[AgentNode] = []
    executor = make_executor()
    bus = LocalBus()
    for agent_id in options.agent_ids:
        bus.host(agent_id)
    status = 0
    try:
        for agent_id in options.agent_ids:
            node = AgentNode(agent_id, bus)
            nodes.append(node)
            executor.add_node(node)
        realtime = nodes[0].run["clock_mode"] == "realtime"  # lockstep: no due times
        while rclpy.ok() and not all(n.done for n in nodes):
            executor.spin_once(timeout_sec=_wait(nodes) if realtime else 0.5)
            # Only callbacks post to the bus: empty it before waiting on DDS again. A
            # ring of co-located agents runs here until it needs a message from outside
            # (at most the supervisor's horizon); py-spy showed a spin_once per round
            # cost more than the deliveries themselves.
            while bus.drain():
                pass
            if not realtime:
                continue
            # Realtime: one loop steps every agent of the process whose tick is due, at
            # the absolute due times start + (k + 1) h / rtf (not a timer per node).
            wall = time.time()
            for node in nodes:
                due = node.next_due()
                if due is not None and due <= wall:
                    node.on_due(wall)
            while bus.drain():
                pass
        for node in nodes:
            if node.error:
                raise EtocError(node.error)
            if node.failed:
                node.get_logger().error(node.failed)
                status = EXIT_FAULT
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
    except EtocError as exc:
        print(f"etoc-agent: error: {exc}", file=sys.stderr)
        status = EXIT_BAD_INPUT
    except (KeyboardInterrupt, ExternalShutdownException):
        status = EXIT_INTERRUPTED
    finally:
        for node in nodes:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
