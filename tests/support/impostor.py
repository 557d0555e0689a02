"""A process with a publisher on each topic it is given and nothing else, until it is
stopped: ``python -m tests.support.impostor TOPIC...`` (an agent's ack topic, or
``/diagnostics``; the environment says the domain and the discovery). Under a discovery
server a plain client like this one is known only to the nodes that share its topic;
the supervisor must name it all the same."""

from __future__ import annotations

import signal
import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from etoc_msgs.msg import Ack

from etoc_agent.ros.operations import DIAGNOSTICS_QOS
from etoc_agent.ros.qos import ACK_QOS, use_dds_profile
from etoc_msgs_schema import DIAGNOSTICS_TOPIC


def main() -> None:
    use_dds_profile()
    rclpy.init()
    node = rclpy.create_node("etoc_impostor")
    for topic in sys.argv[1:]:
        if topic == DIAGNOSTICS_TOPIC:
            node.create_publisher(DiagnosticArray, topic, DIAGNOSTICS_QOS)
        else:
            node.create_publisher(Ack, topic, ACK_QOS)
    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    print("impostor: publishing", flush=True)
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
