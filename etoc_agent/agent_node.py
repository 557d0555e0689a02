"""One rclpy node per agent: the core's per-agent step, fed by ROS messages.

The node holds the agent's generator state and plant (inside ``AgentStep``), listens
to its in-neighbours' state topics only, publishes ``(z, v)`` on its own state topic
only when the communication trigger fires and ``u`` on its control topic only when the
control trigger fires, and reports every completed tick on its telemetry topic.

Run one agent per process::

    etoc-agent --ros-args -p scenario_file:=S.yaml -p agent_id:=3 -r __node:=etoc_agent_3

or several in one process (still one node each)::

    etoc-agent --agent-ids 1,2,3 --ros-args -p scenario_file:=S.yaml
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

import rclpy
from etoc_msgs.msg import ControlUpdate, StateBroadcast, Telemetry, Tick
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from etoc_msgs_schema import (
    CLOCK_TOPIC,
    TICK_TOPIC,
    cdr,
    control_topic,
    state_topic,
    telemetry_topic,
)
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.step import AgentStep, StepOutput

from .convert import control_msg, seconds, state_msg, telemetry_msg
from .faults import parse_fault
from .inbox import Inbox
from .qos import CLOCK_QOS, EVENT_QOS, TICK_QOS
from .run_config import declare_run_parameters, make_executor, peak_rss_mib, scenario_for_run

__all__ = ["AgentNode", "main"]

# A tick waiting this long for a neighbour sends a WAITING report.
HEARTBEAT_S = 0.25
# After the stop tick, how long to wait for neighbours' last broadcasts before FINAL.
FINAL_WAIT_S = 2.0


class AgentNode(Node):
    """An agent of the scenario; ``done`` once the supervisor ends the run."""

    def __init__(self, agent_id: int | None = None) -> None:
        overrides = [Parameter("use_sim_time", value=True)]
        if agent_id is not None:
            overrides.append(Parameter("agent_id", value=agent_id))
        name = "etoc_agent" if agent_id is None else f"etoc_agent_{agent_id}"
        super().__init__(name, parameter_overrides=overrides)
        self.agent_id = int(self.declare_parameter("agent_id", 0).value)
        run = declare_run_parameters(self)
        self.clock_mode = run.clock_mode
        self.silence_timeout = run.agent_timeout * 6
        scenario = scenario_for_run(run)
        ids = {a.id for a in scenario.agents}
        if self.agent_id not in ids:
            raise EtocError(f"{run.scenario_file}: agents: no agent with id {self.agent_id}")
        fault = parse_fault(run.fault, ids)
        self.h = scenario.params.h
        self.n_ticks = scenario.params.n_ticks
        self.step = AgentStep(
            scenario.agent(self.agent_id), scenario.params, scenario.in_weights(self.agent_id)
        )
        self.neighbours = self.step.in_neighbours
        mine = fault if fault is not None and fault.agent == self.agent_id else None
        if mine is not None:
            self.get_logger().warning(f"FAULT INJECTION: {mine.describe()}")
        self.inbox = Inbox(self.neighbours, mine if mine and mine.kind != "freeze" else None)
        self.freeze_at = mine.at_time if mine and mine.kind == "freeze" else math.inf
        self.done = False
        self.failed: str | None = None
        self.comm_events = 0
        self.control_events = 0
        self._pending: Tick | None = None
        self._pending_since = 0.0
        self._stop: Tick | None = None
        self._ready_sent = False
        self._last_heard = time.monotonic()

        self._state_pub = self.create_publisher(
            StateBroadcast, state_topic(self.agent_id), EVENT_QOS
        )
        self._control_pub = self.create_publisher(
            ControlUpdate, control_topic(self.agent_id), EVENT_QOS
        )
        self._telemetry_pub = self.create_publisher(
            Telemetry, telemetry_topic(self.agent_id), EVENT_QOS
        )
        # Raw subscriptions decoded by the schema-generated CDR decoder: rclpy's Python
        # deserialisation was the largest part of the lockstep tick cost.
        decode_state = cdr.decoder("etoc_msgs/msg/StateBroadcast")
        decode_tick = cdr.decoder("etoc_msgs/msg/Tick")
        for j in self.neighbours:
            handler = self._state_handler(j)
            self.create_subscription(
                StateBroadcast,
                state_topic(j),
                lambda data, handler=handler: handler(decode_state(data)),
                EVENT_QOS,
                raw=True,
            )
        self.create_subscription(
            Tick, TICK_TOPIC, lambda data: self._on_tick(decode_tick(data)), TICK_QOS, raw=True
        )
        if self.clock_mode == "realtime":
            self.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, CLOCK_QOS)
        # Wall time: /clock stops when the supervisor does, and these must still fire.
        steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._watch_supervisor, clock=steady)
        self.create_timer(HEARTBEAT_S, self._heartbeat, clock=steady)

        self._publish(self.step.start())
        self._report_ready()

    @property
    def frozen(self) -> bool:
        return self.step.tick * self.h >= self.freeze_at

    # -- incoming ------------------------------------------------------------------------
    def _state_handler(self, sender: int):
        def handle(msg: StateBroadcast) -> None:
            why = self.inbox.offer(sender, msg.agent_id, msg.seq, msg.tick, msg.z, msg.v)
            if why is not None:
                self.get_logger().warning(
                    f"dropped a state message on agent {sender}'s topic: {why}"
                )
            if not self._ready_sent:
                self._report_ready()
            elif self._stop is not None:
                self._try_final()
            elif self._pending is not None:
                self._advance_lockstep()

        return handle

    def _on_tick(self, msg: Tick) -> None:
        self._last_heard = time.monotonic()
        if self.frozen:
            return
        if msg.stop:
            self._stop = msg
            self._stop_deadline = time.monotonic() + FINAL_WAIT_S
            self._try_final()
            return
        if self.clock_mode == "lockstep" and msg.tick == self.step.tick:
            self._pending = msg
            self._pending_since = time.monotonic()
            self._advance_lockstep()

    def _on_clock(self, msg: Clock) -> None:
        self._last_heard = time.monotonic()
        now = seconds(msg.clock)
        while self._ready_sent and self.step.tick < self.n_ticks and not self.frozen:
            if (self.step.tick + 1) * self.h > now + 1e-9:
                break
            k = self.step.tick
            values = {j: self.inbox.latest(j, k) for j in self.neighbours}
            self._advance(k, values, clock_seen=now)
            for j in self.neighbours:
                self.inbox.prune(j, k)

    # -- stepping ------------------------------------------------------------------------
    def _report_ready(self) -> None:
        if self.inbox.has_first():
            self._ready_sent = True
            self._report(Telemetry.READY, self._last_out)

    def _announced(self, tick: Tick) -> dict[int, int]:
        return dict(zip(tick.agent_ids, tick.latest_seq, strict=True))

    def _advance_lockstep(self) -> None:
        tick = self._pending
        wanted = self._announced(tick)
        if wanted.get(self.agent_id) != self.step.seq:
            self.failed = (
                f"agent {self.agent_id}: tick {tick.tick} announces my sequence number "
                f"{wanted.get(self.agent_id)}, but my latest broadcast is {self.step.seq}"
            )
            self.done = True
            return
        values = {}
        for j in self.neighbours:
            value = self.inbox.value(j, wanted[j], tick.tick)
            if value is None:
                return  # wait for that exact broadcast; a later one must not be used
            values[j] = value
        self._pending = None
        self._advance(tick.tick, values)
        for j in self.neighbours:
            self.inbox.prune(j, tick.tick)

    def _advance(
        self, k: int, values: dict[int, tuple[float, float]], clock_seen: float | None = None
    ) -> None:
        began = time.perf_counter()
        out = self.step.advance(k, values)
        self._publish(out)
        self._report(
            k, out, time.perf_counter() - began, out.t if clock_seen is None else clock_seen
        )

    def _publish(self, out: StepOutput) -> None:
        self._last_out = out
        if out.broadcast:
            self.comm_events += 1
            self._state_pub.publish(state_msg(self.agent_id, out))
        if out.control:
            self.control_events += 1
            self._control_pub.publish(control_msg(self.agent_id, self.control_events, out))

    def _report(
        self,
        tick: int,
        out: StepOutput,
        compute_seconds: float = 0.0,
        clock_seen: float = math.nan,
        waiting_for: list[int] | None = None,
    ) -> None:
        msg = telemetry_msg(
            self.agent_id,
            tick,
            out,
            (self.comm_events, self.control_events),
            compute_seconds,
            clock_seen,
        )
        links = self.inbox.links
        msg.link_from = list(self.neighbours)
        msg.link_received = [links[j].received for j in self.neighbours]
        msg.link_gaps = [links[j].gaps for j in self.neighbours]
        msg.link_invalid = [links[j].invalid for j in self.neighbours]
        msg.link_injected = [links[j].injected for j in self.neighbours]
        msg.waiting_for = waiting_for or []
        self._telemetry_pub.publish(msg)

    def _try_final(self) -> None:
        """After the stop tick: once every announced last broadcast is in, report FINAL."""
        wanted = self._announced(self._stop)
        missing = self.inbox.missing({j: wanted.get(j, 0) for j in self.neighbours})
        if missing and time.monotonic() < self._stop_deadline:
            return
        self._report(Telemetry.FINAL, self._last_out, waiting_for=missing)
        self.done = True

    def _heartbeat(self) -> None:
        """While a tick waits for a neighbour, say so: the supervisor can then tell a
        blocked agent from an unreachable one."""
        if self.frozen or self.done:
            return
        if self._stop is not None:
            self._try_final()
        elif self._pending is not None and time.monotonic() - self._pending_since > HEARTBEAT_S:
            waiting = self.inbox.missing(self._announced(self._pending))
            self._report(Telemetry.WAITING, self._last_out, waiting_for=waiting)

    def _watch_supervisor(self) -> None:
        if time.monotonic() - self._last_heard > self.silence_timeout:
            self.failed = (
                f"agent {self.agent_id}: no tick or clock from the supervisor for "
                f"{self.silence_timeout:.0f} s"
            )
            self.done = True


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
    parser.add_argument("--agent-ids", type=_agent_ids, default=None)
    options = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    nodes: list[AgentNode] = []
    executor = make_executor()
    status = 0
    try:
        for agent_id in options.agent_ids or [None]:
            node = AgentNode(agent_id)
            nodes.append(node)
            executor.add_node(node)
        while rclpy.ok() and not all(n.done for n in nodes):
            executor.spin_once(timeout_sec=0.5)
        for node in nodes:
            if node.failed:
                node.get_logger().error(node.failed)
                status = 1
        if nodes:
            nodes[0].get_logger().info(
                f"agents {[n.agent_id for n in nodes]} done: "
                f"{sum(n.comm_events for n in nodes)} broadcasts, "
                f"{sum(n.control_events for n in nodes)} control updates; "
                f"peak RSS {peak_rss_mib():.1f} MiB"
            )
    except EtocError as exc:
        print(f"etoc-agent: error: {exc}", file=sys.stderr)
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 130
    finally:
        for node in nodes:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
