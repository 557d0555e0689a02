"""A hostile process on a run's DDS domain: an rclpy node that forges, replays and latches."""

from __future__ import annotations

from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

from etoc_agent.ros.qos import EVENT_QOS, PLAN_QOS, use_dds_profile
from tests.support.rosenv import wait_until

__all__ = ["Intruder"]


class Intruder:
    """A node named ``name`` (an agent's name, say) on ``domain``; close it when done."""

    def __init__(self, domain: int, name: str = "etoc_intruder") -> None:
        # etoc's discovery defaults, as an attacker may well have: a participant made
        # before the run announces itself for 3 s, not 0.5, so the agents find it soon
        # (the first participant of this process reads the variable).
        use_dds_profile()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node: Node = rclpy.create_node(name, context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._pubs: dict[str, Any] = {}
        self.captured: dict[str, list[bytes]] = {}

    def publisher(self, cls: type, topic: str, qos: QoSProfile = EVENT_QOS):
        if topic not in self._pubs:
            self._pubs[topic] = self.node.create_publisher(cls, topic, qos)
        return self._pubs[topic]

    def send(self, cls: type, topic: str, msg: Any, readers: int = 1, timeout: float = 30) -> None:
        """Publish ``msg`` (a message, or raw CDR bytes) once ``readers`` have matched."""
        pub = self.publisher(cls, topic, PLAN_QOS if topic.endswith("/plan") else EVENT_QOS)
        wait_until(lambda: pub.get_subscription_count() >= readers, timeout, self.spin)
        pub.publish(msg)

    def capture(self, cls: type, topic: str) -> None:
        """Keep every raw message on ``topic`` (in ``captured[topic]``), to replay later."""
        self.captured[topic] = []
        self.node.create_subscription(cls, topic, self.captured[topic].append, EVENT_QOS, raw=True)

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
