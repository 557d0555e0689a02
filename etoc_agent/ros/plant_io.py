"""An agent's external plant on the wire: its sensing state made from the plan, and the
JointState subscription that feeds it (best effort: it matches what a driver offers).

Apart from ``agent_node.py`` so that the node holds the run's course; the mapping and the
checks of a sample are the core's (``etoc_plant_sim.external``, ``runtime/sensing.py``).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from etoc_agent.ros.agent_io import AgentIO
from etoc_agent.ros.qos import SENSOR_READER_QOS
from etoc_agent.runtime.contracts import LOCKSTEP_EXTERNAL
from etoc_agent.runtime.sensing import Sensing
from etoc_msgs_schema import cdr
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.plan import RunPlan

__all__ = ["plant_sensing", "subscribe_sensor"]


def plant_sensing(plan: RunPlan, agent_id: int, clock_mode: str) -> Sensing | None:
    """Agent ``agent_id``'s sensing of its external plant (None: internal)."""
    a = plan.agent(agent_id)
    link = a.link
    if not link.external:
        return None
    if clock_mode != "realtime":
        raise EtocError(f"agent {agent_id}: {LOCKSTEP_EXTERNAL}")
    return Sensing(agent_id, link, len(a.x0), np.array(a.a), np.array(a.b))


def subscribe_sensor(
    node: Node, io: AgentIO, sensing: Sensing, on_first: Callable[[], None]
) -> None:
    """Samples into ``sensing``; rejected ones counted and logged by ``io``; ``on_first``
    once the first one is in (the agent's x(0))."""
    decode = cdr.decoder("sensor_msgs/msg/JointState")
    topic = sensing.link.state_topic
    waiting = time.monotonic()

    def on_sample(data: bytes) -> None:
        wall = time.time()
        try:
            msg = decode(data)
        except ValueError as exc:
            io.reject(topic, -1, f"malformed: {exc}")
            return
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        before = sensing.received
        why = sensing.offer(stamp, msg.name, msg.position, msg.velocity, wall)
        if why is not None:
            io.reject(topic, -1, why)
        elif before == 0 and sensing.received == 1:
            node.get_logger().info(
                f"first state of its plant on {topic} after {time.monotonic() - waiting:.2f} s"
            )
            on_first()

    node.create_subscription(JointState, topic, on_sample, SENSOR_READER_QOS, raw=True)
