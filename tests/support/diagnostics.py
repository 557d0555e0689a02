"""A /diagnostics subscriber in the test's own process, as a ROS tool would be: every
DiagnosticArray it receives, with when it came (monotonic)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from etoc_agent.ros.operations import DIAGNOSTICS_QOS
from etoc_agent.ros.qos import use_dds_profile
from etoc_msgs_schema import DIAGNOSTICS_TOPIC

__all__ = ["DiagnosticsWatch", "Seen"]


@dataclass(frozen=True)
class Seen:
    at: float  # monotonic
    level: int
    message: str
    values: dict[str, str]


class DiagnosticsWatch:
    """``seen[name]``: each status of that name received, in order; close it when done."""

    def __init__(self, domain: int) -> None:
        use_dds_profile()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("etoc_test_diagnostics", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.seen: dict[str, list[Seen]] = {}
        self.node.create_subscription(
            DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_array, DIAGNOSTICS_QOS
        )

    def _on_array(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for s in msg.status:
            values = {kv.key: kv.value for kv in s.values}
            level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
            self.seen.setdefault(s.name, []).append(Seen(now, level, s.message, values))

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.05)

    def first(self, name: str, after: float, levels: set[int]) -> Seen | None:
        """The first status of ``name`` received after ``after`` at one of ``levels``."""
        return next(
            (s for s in self.seen.get(name, []) if s.at > after and s.level in levels), None
        )

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
