"""``etoc-plant``: a stand-in for the hardware of external plants, one node per plant.

It takes the model ``x' = A x + B u`` and ``x(0)`` of each plant it hosts from the
latched ``/etoc/plan`` (checked like its agent checks it), holds the last command it got
on the plant's command topic (``std_msgs/Float64MultiArray``, ``data = [u]``) and
integrates exactly between command changes (zero-order hold through the matrix
exponential, in wall time). Until its first command it holds ``x(0)``: the stand-in is
switched on by its agent's t = 0 input. It publishes the measured state as a
``sensor_msgs/JointState`` (docs/scenario-format.md#external-plants) at its own sensing
rate, best effort, as drivers do. Noise and latency are for experiments::

    etoc-plant --agent-ids 1,2 --ros-args -p sensing_rate:=100.0 -p noise:=0.0 -p latency:=0.0

It leaves on the supervisor's stop tick, or on SIGINT / SIGTERM. Each node is named as
the scenario's ``publisher`` of that plant (default ``etoc_plant_<i>``), the name the
supervisor's graph check expects on the sensor topic.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import rclpy
from etoc_msgs.msg import Plan, Tick
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from etoc_agent.ros.agent_loop import _agent_ids
from etoc_agent.ros.auth import load_auth
from etoc_agent.ros.executor import (
    STOPPED,
    interrupted,
    make_executor,
    name_crashes,
    tight_timer_slack,
)
from etoc_agent.ros.params import declare
from etoc_agent.ros.qos import COMMAND_QOS, READER_QOS, SENSOR_WRITER_QOS, use_dds_profile
from etoc_agent.runtime.contracts import EXIT_BAD_INPUT, EXIT_INTERRUPTED, RUN_DEFAULTS
from etoc_agent.runtime.tags import SUPERVISOR_ID
from etoc_msgs_schema import PLAN_TOPIC, TICK_TOPIC
from etoc_msgs_schema.encode import read_plan, read_tick
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.external import PlantModel, joints_from_state
from etoc_plant_sim.plan import RunPlan

__all__ = ["PLANT_DEFAULTS", "main"]

PLANT_DEFAULTS: dict[str, object] = {
    # Samples per wall second: 100 Hz, the tick rate of the run's default h = 10 ms, so
    # each tick has a sample at most one tick old (bench/plant_sensing.py: 20-100 Hz).
    "sensing_rate": 100.0,
    # Standard deviation of Gaussian noise added to every published state component.
    "noise": 0.0,
    "noise_seed": 0,
    # Seconds between a measurement (its header.stamp) and its publication.
    "latency": 0.0,
}


class PlantNode(Node):
    """One plant: the model, its command reader and its sensor writer."""

    def __init__(self, name: str, agent_id: int, plan: RunPlan, settings: dict[str, Any]) -> None:
        super().__init__(name)
        a = plan.agent(agent_id)
        self.link = a.link
        self.agent_id = agent_id
        self.model = PlantModel(np.array(a.a), np.array(a.b), np.array(a.x0), 0.0)
        self.switched_on = False
        self.commands = 0
        self.rate = float(settings["sensing_rate"])
        self.noise = float(settings["noise"])
        self.latency = float(settings["latency"])
        self.rng = np.random.default_rng(int(settings["noise_seed"]) + agent_id)
        self.next_sample = time.time()
        self.outbox: collections.deque[tuple[float, JointState]] = collections.deque()
        self.pub = self.create_publisher(JointState, self.link.state_topic, SENSOR_WRITER_QOS)
        self.create_subscription(
            Float64MultiArray, self.link.command_topic, self._on_command, COMMAND_QOS
        )

    def _on_command(self, msg: Float64MultiArray) -> None:
        if len(msg.data) != 1 or not np.isfinite(msg.data[0]):
            self.get_logger().warning(f"ignored a command of {len(msg.data)} values: {msg.data}")
            return
        wall = time.time()
        if not self.switched_on:
            self.switched_on = True
            self.model.t = wall
        self.model.command(wall, float(msg.data[0]))
        self.commands += 1

    def due(self) -> float:
        return min(self.next_sample, self.outbox[0][0] if self.outbox else float("inf"))

    def on_due(self, wall: float) -> None:
        if wall >= self.next_sample:
            x = self.model.advance(wall) if self.switched_on else self.model.x
            if self.noise > 0:
                x = x + self.rng.normal(0.0, self.noise, size=x.shape)
            names, position, velocity = joints_from_state(x, self.link.joints)
            msg = JointState(name=names, position=position, velocity=velocity)
            ns = round(wall * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
            self.outbox.append((wall + self.latency, msg))
            # Absolute due times: no drift; after a stall, resume from now (no burst).
            self.next_sample += 1.0 / self.rate
            if self.next_sample < wall:
                self.next_sample = wall + 1.0 / self.rate
        while self.outbox and self.outbox[0][0] <= wall:
            self.pub.publish(self.outbox.popleft()[1])


class PlantHost(Node):
    """The process's plan and stop reader; makes the plant nodes once the plan came."""

    def __init__(self, ids: list[int]) -> None:
        super().__init__(f"etoc_plant_host_{ids[0]}")
        self.ids = ids
        self.settings = declare(self, {**RUN_DEFAULTS, **PLANT_DEFAULTS})
        if not self.settings["sensing_rate"] > 0:
            raise EtocError(f"{self.get_name()}: parameter sensing_rate: expected > 0")
        for name in ("noise", "latency"):
            if not self.settings[name] >= 0:
                raise EtocError(f"{self.get_name()}: parameter {name}: expected >= 0")
        self.auth = load_auth(self.settings, ids, [SUPERVISOR_ID, *ids])
        self.plants: list[PlantNode] = []
        self.stopped = False
        self.error: str | None = None
        self.create_subscription(Plan, PLAN_TOPIC, self._on_plan, READER_QOS, raw=True)
        self.create_subscription(Tick, TICK_TOPIC, self._on_tick, READER_QOS, raw=True)

    def _checked(self, topic: str, data: bytes, decode: Any) -> Any:
        try:
            msg = decode(data)
        except ValueError:
            return None
        why = self.auth.check(topic, data, SUPERVISOR_ID, msg.mac_to, receiver=self.ids[0])
        if why is not None:
            self.get_logger().warning(f"ignored a message on {topic}: {why}")
            return None
        return msg

    def _on_plan(self, data: bytes) -> None:
        msg = self._checked(PLAN_TOPIC, data, read_plan)
        if msg is None or self.plants:
            return
        if self.auth.on and msg.run_id != self.settings["run_id"]:
            return
        try:
            plan = RunPlan.from_json(msg.plan, PLAN_TOPIC)
            for i in self.ids:
                if not plan.agent(i).link.external:
                    raise EtocError(f"{PLAN_TOPIC}: agent {i}: its plant is not external")
            self.plants = [
                PlantNode(plan.agent(i).link.publisher, i, plan, self.settings) for i in self.ids
            ]
        except EtocError as exc:
            self.error = f"{self.get_name()}: {exc}"

    def _on_tick(self, data: bytes) -> None:
        msg = self._checked(TICK_TOPIC, data, read_tick)
        if msg is not None and msg.stop:
            self.stopped = True


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else ["etoc-plant", *args])
    name_crashes()
    tight_timer_slack()
    use_dds_profile()
    rclpy.init(args=argv)
    parser = argparse.ArgumentParser(prog="etoc-plant", description=__doc__.split("\n")[0])
    parser.add_argument("--agent-ids", type=_agent_ids, required=True)
    options = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    executor = make_executor()
    host: PlantHost | None = None
    status = 0
    try:
        host = PlantHost(options.agent_ids)
        executor.add_node(host)
        added: set[int] = set()
        while rclpy.ok() and not host.stopped and host.error is None:
            for plant in host.plants:
                if id(plant) not in added:
                    executor.add_node(plant)
                    added.add(id(plant))
            wait = min((p.due() for p in host.plants), default=time.time() + 0.5) - time.time()
            executor.spin_once(timeout_sec=max(0.0, min(wait, 0.5)))
            wall = time.time()
            for plant in host.plants:
                if plant.due() <= wall:
                    plant.on_due(wall)
        if host.error is not None:
            raise EtocError(host.error)
        for plant in host.plants:
            plant.get_logger().info(
                f"plant of agent {plant.agent_id} done: {plant.commands} commands"
            )
    except EtocError as exc:
        print(f"etoc-plant: error: {exc}", file=sys.stderr)
        status = EXIT_BAD_INPUT
    except STOPPED as exc:
        if not interrupted(exc):
            raise
        status = EXIT_INTERRUPTED
    finally:
        if host is not None:
            for plant in host.plants:
                plant.destroy_node()
            host.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
