"""A process with a publisher on one etoc topic and nothing else, until it is stopped:
``python -m tests.support.impostor TOPIC`` (the environment says the domain and the
discovery). Under a discovery server a plain client like this one is known only to the
nodes that share its topic; the supervisor must name it all the same."""

from __future__ import annotations

import signal
import sys

import rclpy
from etoc_msgs.msg import Ack

from etoc_agent.ros.qos import ACK_QOS, use_dds_profile


def main() -> None:
    topic = sys.argv[1]
    use_dds_profile()
    rclpy.init()
    node = rclpy.create_node("etoc_impostor")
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
