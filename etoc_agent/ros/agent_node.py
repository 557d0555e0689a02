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
The bytes (publishers, tags, routes) are in ``agent_io.py``, the process loop in
``agent_loop.py``; this node holds one agent's course.
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Sequence
from typing import Any

from etoc_msgs.msg import Ack, Plan, StateBroadcast, Tick
from rclpy.node import Node
from rclpy.parameter import Parameter

from etoc_agent.ros.agent_io import AgentIO
from etoc_agent.ros.agent_loop import run_agents
from etoc_agent.ros.executor import cpu_seconds
from etoc_agent.ros.params import declare
from etoc_agent.ros.plant_io import plant_sensing, subscribe_sensor
from etoc_agent.ros.qos import READER_QOS
from etoc_agent.runtime.checkpoint import checkpoint_path
from etoc_agent.runtime.checkpoint import read as read_checkpoint
from etoc_agent.runtime.contracts import (
    AGENT_DEFAULTS,
    RUN_DEFAULTS,
    agent_node_name,
)
from etoc_agent.runtime.faults import parse_fault
from etoc_agent.runtime.local_bus import LocalBus
from etoc_agent.runtime.protocol import AgentProtocol
from etoc_agent.runtime.tags import SUPERVISOR_ID
from etoc_msgs_schema import PLAN_TOPIC, TICK_TOPIC, ack_topic, state_topic
from etoc_msgs_schema.encode import read_ack, read_plan, read_state, read_tick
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
        self.run = values
        self.protocol: AgentProtocol | None = None
        self.cpu_at_start: float | None = None  # CPU seconds when the run's first tick came
        self.error: str | None = None  # bad input (a plan that does not name this agent)
        self.io = AgentIO(self, agent_id, bus, values)
        # A reader that keeps all (bounded, qos.py): forged plans latched first, or many,
        # cannot push the supervisor's out of it (each writer's latched sample arrives).
        self._plan_sub = self.create_subscription(
            Plan, PLAN_TOPIC, self._on_plan, READER_QOS, raw=True
        )

    @property
    def done(self) -> bool:
        return self.error is not None or (self.protocol is not None and self.protocol.done)

    @property
    def failed(self) -> str | None:
        return self.protocol.failed if self.protocol is not None else None

    def _on_plan(self, data: bytes) -> None:
        io = self.io
        # Every plan is checked, also after ours came: a forged one is named whenever it
        # arrives (the order of latched samples from several writers is DDS's to choose).
        try:
            msg = read_plan(data)
        except ValueError as exc:
            io.reject(PLAN_TOPIC, SUPERVISOR_ID, f"malformed: {exc}")
            return
        if io.auth.on and msg.run_id != self.run["run_id"]:
            io.reject(PLAN_TOPIC, SUPERVISOR_ID, f"run id {msg.run_id!r}: not this run's")
            return
        if not io.authentic(PLAN_TOPIC, data, SUPERVISOR_ID, msg) or self.protocol is not None:
            return
        try:
            plan = RunPlan.from_json(msg.plan, PLAN_TOPIC)
            step = make_step(plan, self.agent_id)
            fault = parse_fault(str(self.run["fault"]), set(plan.ids))
            sensing = plant_sensing(plan, self.agent_id, str(self.run["clock_mode"]))
        except EtocError as exc:
            self.error = f"{self.get_name()}: {exc}"
            return
        checkpoints = str(self.run["checkpoint_dir"])
        self.protocol = p = io.protocol = AgentProtocol(
            step,
            plan.params.n_ticks,
            str(self.run["clock_mode"]),
            float(self.run["agent_timeout"]),
            fault,
            now=time.monotonic(),
            incarnation=int(self.run["incarnation"]),
            checkpointing=bool(checkpoints) and self.run["clock_mode"] == "realtime",
            sensing=sensing,
        )
        io.checkpoint = checkpoint_path(checkpoints, self.agent_id) if checkpoints else None
        if p.mine is not None:
            self.get_logger().warning(f"FAULT INJECTION: {p.mine.describe()}")
        remote = io.route(plan, p.neighbours)
        self.bus.listen(self.agent_id, self._on_local)
        self._subscribe(remote, p)
        self._plan = plan
        if sensing is None:
            self._begin(plan, p)
        else:  # x(0) is the plant's: the run starts on its first sample
            io.plant_commands(sensing.link.command_topic)
            subscribe_sensor(self, io, sensing, lambda: self._begin(plan, p))

    def _subscribe(self, remote: list[int], p: AgentProtocol) -> None:
        """The remote in-neighbours' broadcasts and acks, and the ticks."""
        for j in remote:
            topic = state_topic(j)
            self.create_subscription(
                StateBroadcast,
                topic,
                lambda data, j=j, topic=topic: self._on_state(j, topic, data),  # type: ignore[misc]
                READER_QOS,
                raw=True,
            )
        for j in remote:
            topic = ack_topic(j)
            self.create_subscription(
                Ack,
                topic,
                lambda data, j=j, topic=topic: self._on_ack(j, topic, data),  # type: ignore[misc]
                READER_QOS,
                raw=True,
            )

        def on_tick(data: bytes) -> None:
            msg = self.io.receive(TICK_TOPIC, data, SUPERVISOR_ID, read_tick)
            if msg is None:
                return
            if self.cpu_at_start is None:
                self.cpu_at_start = cpu_seconds()
            self.io.send(p.on_tick(msg, time.monotonic(), time.time()))

        self.create_subscription(Tick, TICK_TOPIC, on_tick, READER_QOS, raw=True)

    def _begin(self, plan: RunPlan, p: AgentProtocol) -> None:
        """t = 0, or (a respawned realtime agent) resume from its checkpoint if it has one."""
        # Realtime ticks: the process loop (agent_loop) wakes at p.next_due() and ticks p.
        if p.incarnation > 0 and p.clock_mode == "realtime":
            saved: dict[str, Any] | None = None
            why = "no checkpoint folder given"
            if self.io.checkpoint is not None:
                saved, why = read_checkpoint(
                    self.io.checkpoint, self.agent_id, plan.params.n_ticks, plan.params.h
                )
            how = f"resuming from {why}" if saved else f"{why}: rejoining from the initial state"
            self.get_logger().warning(
                f"agent {self.agent_id}: restarted (incarnation {p.incarnation}); {how}"
            )
            self.io.send(p.resume(time.monotonic(), saved))
        else:
            self.io.send(p.start(time.monotonic()))
        # Everything made so far (modules, rclpy, the plan) lives as long as the process:
        # out of the collector's sight, a full collection no longer walks it mid-run.
        gc.freeze()

    def next_due(self) -> float | None:
        """Realtime: the Unix time this agent's next tick falls due (None: none to come)."""
        return None if self.protocol is None else self.protocol.next_due()

    def heartbeat(self, now: float, wall: float) -> None:
        """Every HEARTBEAT_S wall seconds, from the process loop, whatever the supervisor
        does: WAITING reports, the FINAL deadline, liveness."""
        if self.protocol is not None:
            self.io.send(self.protocol.on_heartbeat(now, wall))

    def _on_state(self, j: int, topic: str, data: bytes) -> None:
        assert self.protocol is not None  # subscribed once the plan made it
        msg = self.io.receive(topic, data, j, read_state)
        if msg is not None:
            self.io.send(self.protocol.on_state(j, msg, time.monotonic()))

    def _on_ack(self, j: int, topic: str, data: bytes) -> None:
        assert self.protocol is not None
        msg = self.io.receive(topic, data, j, read_ack)
        if msg is not None:
            self.io.send(self.protocol.on_ack(j, msg, time.monotonic()))

    def _on_local(self, kind: str, sender: int, msg) -> None:
        """A co-located in-neighbour's broadcast or acknowledgement (``LocalBus``)."""
        p, now = self.protocol, time.monotonic()
        assert p is not None, "the local bus delivers only after the plan"
        self.io.send(
            p.on_state(sender, msg, now) if kind == "state" else p.on_ack(sender, msg, now)
        )


def main(args: Sequence[str] | None = None) -> int:
    return run_agents(AgentNode, args, __doc__.split("\n")[0])


if __name__ == "__main__":
    sys.exit(main())
