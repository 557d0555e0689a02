"""An agent node's wire: its publishers, the tag checked on everything it takes in and put
on everything it sends, and who each message goes to (DDS, or the local bus for agents
of the same process).

Apart from ``agent_node.py`` so that the node holds the run's course (plan, protocol,
subscriptions) and this the bytes. :meth:`AgentIO.send` matches every ``PublishKind``:
mypy fails on one left unhandled (``assert_never``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, assert_never

from etoc_msgs.msg import Ack, ControlUpdate, StateBroadcast, Telemetry, Trajectory
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from etoc_agent.ros.auth import load_auth
from etoc_agent.ros.convert import (
    ack_bytes,
    control_bytes,
    report_msg,
    state_bytes,
    trajectory_bytes,
)
from etoc_agent.ros.qos import ACK_QOS, COMMAND_QOS, EVENT_QOS, STATE_QOS
from etoc_agent.runtime.checkpoint import CheckpointWriter
from etoc_agent.runtime.local_bus import LocalAck, LocalBus
from etoc_agent.runtime.protocol import AgentProtocol, Publish
from etoc_agent.runtime.tags import SUPERVISOR_ID
from etoc_msgs_schema import (
    ack_topic,
    control_topic,
    state_topic,
    telemetry_topic,
    trajectory_topic,
)
from etoc_msgs_schema.encode import read_state
from etoc_plant_sim.plan import RunPlan

__all__ = ["AgentIO", "close_checkpoints"]

# One checkpoint thread per agent process, made with the first checkpoint.
_checkpoints: CheckpointWriter | None = None


def close_checkpoints() -> list[str]:
    """Write what is queued and stop the thread; the writes that failed, if any."""
    global _checkpoints
    if _checkpoints is None:
        return []
    _checkpoints.close()
    errors, _checkpoints = _checkpoints.take_errors(), None
    return errors


class AgentIO:
    """Agent ``agent_id``'s publishers on ``node``; ``protocol`` is set once the plan came."""

    taken = 0  # messages every agent of this process took from DDS (agent_loop drains on it)

    def __init__(self, node: Node, agent_id: int, bus: LocalBus, run: dict[str, Any]) -> None:
        self.node, self.agent_id, self.bus, self.run = node, agent_id, bus, run
        self.protocol: AgentProtocol | None = None
        self.checkpoint: Path | None = None  # realtime, --respawn: where this agent saves
        self.auth = load_auth(run, [agent_id], [SUPERVISOR_ID, agent_id])
        self.rejected: dict[str, int] = {}  # topic -> messages that failed their check
        self._local_out: list[int] = []  # co-located out-neighbours
        self._out: list[int] = [SUPERVISOR_ID]  # who a broadcast is tagged for
        self._ack_out: list[int] = []  # who an acknowledgement is tagged for
        # The topic names, made once: py-spy found them rebuilt on every tick's path.
        self._topics = {
            "state": state_topic(agent_id),
            "control": control_topic(agent_id),
            "report": telemetry_topic(agent_id),
            "batch": trajectory_topic(agent_id),
            "ack": ack_topic(agent_id),
        }
        types = {"state": StateBroadcast, "control": ControlUpdate, "report": Telemetry}
        types |= {"batch": Trajectory, "ack": Ack}
        qos = {"state": STATE_QOS, "control": STATE_QOS, "ack": ACK_QOS}
        self._pubs = {
            kind: node.create_publisher(types[kind], topic, qos.get(kind, EVENT_QOS))
            for kind, topic in self._topics.items()
        }
        self._command_pub: Any = None  # an external plant's actuator (plant_commands)

    def plant_commands(self, topic: str) -> None:
        """Publish this agent's inputs on ``topic`` too (Float64MultiArray, data = [u])."""
        self._command_pub = self.node.create_publisher(Float64MultiArray, topic, COMMAND_QOS)

    def settle(self, deadline: float) -> list[str]:
        """Before the node goes: wait (until monotonic ``deadline``) for every reader to
        acknowledge what this agent sent. A reliable writer resends a lost sample only
        while it exists, and the FINAL report is its node's last message: a process that
        left at once lost it, and the supervisor named the agent silent (a CI run).
        Returns the topics still unacknowledged."""
        late = []
        for kind, pub in self._pubs.items():
            left = max(0.0, deadline - time.monotonic())
            try:
                if not pub.wait_for_all_acked(Duration(seconds=left)):
                    late.append(self._topics[kind])
            except _rclpy.RCLError:  # shut down meanwhile (SIGTERM): nothing more to wait for
                return late
        return late

    def route(self, plan: RunPlan, neighbours: Sequence[int]) -> list[int]:
        """Who gets this agent's messages, and how; returns the in-neighbours to subscribe
        to on DDS (the others are of this process: the local bus)."""
        i = self.agent_id
        remote = [j for j in neighbours if not self.bus.wants(i, j)]
        out = [k for k in plan.ids if k != i and i in plan.agent(k).in_weights]
        self._local_out = [k for k in out if self.bus.wants(k, i)]
        self._out = [k for k in out if k not in self._local_out] + [SUPERVISOR_ID]
        self._ack_out = self._out if self.run["record_acks"] else self._out[:-1]
        if self.auth.on:  # the neighbours' public keys are checked now that we know them
            self.auth = load_auth(self.run, [i], [SUPERVISOR_ID, *plan.ids])
        return remote

    def receive(self, topic: str, data: bytes, sender: int, decode: Callable[[bytes], Any]) -> Any:
        """``data`` decoded once it is checked, or None (counted and logged): malformed
        bytes fail like a bad tag, so nothing a process on the domain sends stops a node."""
        AgentIO.taken += 1
        try:
            msg = decode(data)
        except ValueError as exc:
            self.reject(topic, sender, f"malformed: {exc}")
            return None
        if self.auth.keys is None:  # unauthenticated runs (benchmarks): nothing to check
            return msg
        return msg if self.authentic(topic, data, sender, msg) else None

    def authentic(self, topic: str, data: bytes, sender: int, msg: Any) -> bool:
        """Check ``data`` before anything of it is used; a failure is counted and logged."""
        why = self.auth.check(topic, data, sender, msg.mac_to)
        if why is not None:
            self.reject(topic, sender, why)
        return why is None

    def reject(self, topic: str, sender: int, why: str) -> None:
        count = self.rejected[topic] = self.rejected.get(topic, 0) + 1
        if count & (count - 1) == 0:  # the 1st, 2nd, 4th, ... of a topic: named, not a flood
            self.node.get_logger().warning(f"rejected message {count} on {topic}: {why}")
        if self.protocol is not None and sender in self.protocol.inbox.links:
            self.protocol.inbox.reject(sender, "unauthenticated")

    def send(self, publishes: list[Publish]) -> None:
        """Publish what the protocol returned, each kind its own way."""
        i = self.agent_id
        incarnation = self.protocol.incarnation if self.protocol is not None else 0
        for out in publishes:
            kind, data = out.kind, out.data
            if kind == "checkpoint":
                assert self.checkpoint is not None  # the protocol checkpoints only then
                self._save(self.checkpoint, data)
                continue
            if kind == "state":
                raw = state_bytes(i, data, incarnation)
                topic = self._topics["state"]
                self._pubs["state"].publish(self.auth.seal(i, topic, raw, self._out))
                if self._local_out:
                    self.bus.post("state", i, read_state(raw), self._local_out)
            elif kind == "control":
                raw = control_bytes(i, data[0], data[1], incarnation)
                self._pubs["control"].publish(self._to_supervisor(self._topics["control"], raw))
            elif kind == "ack":
                if self._ack_out:  # else nobody reads it over DDS (co-located, not recorded)
                    raw = ack_bytes(i, data[0], data[1], incarnation)
                    topic = self._topics["ack"]
                    self._pubs["ack"].publish(self.auth.seal(i, topic, raw, self._ack_out))
                if self._local_out:
                    self.bus.post("ack", i, LocalAck(i, *data), self._local_out)
            elif kind == "batch":
                raw = trajectory_bytes(i, data, self._command_pub is not None, incarnation)
                self._pubs["batch"].publish(self._to_supervisor(self._topics["batch"], raw))
            elif kind == "report":
                msg = report_msg(i, data)
                msg.incarnation = incarnation
                self._pubs["report"].publish(self._to_supervisor(self._topics["report"], msg))
            elif kind == "command":
                self._command_pub.publish(Float64MultiArray(data=[float(data)]))
            elif kind == "dropped":
                self.node.get_logger().warning(str(data))
            else:
                assert_never(kind)

    def _save(self, path: Path, data: dict[str, Any]) -> None:
        global _checkpoints
        if _checkpoints is None:
            _checkpoints = CheckpointWriter()
        for error in _checkpoints.take_errors():
            self.node.get_logger().warning(error)
        _checkpoints.submit(path, data)

    def _to_supervisor(self, topic: str, msg: object) -> bytes:
        return self.auth.seal(self.agent_id, topic, msg, (SUPERVISOR_ID,))
