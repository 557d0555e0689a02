"""A real rclpy process that subscribes to one etoc topic and prints ``received`` on its
first message (matched both ways, then); the test then stops it (SIGSTOP), so that it
holds its acknowledgements back.

    python -m tests.support.stalled_reader TOPIC
"""

from __future__ import annotations

import sys

import rclpy
from etoc_msgs.msg import Telemetry

from etoc_agent.ros.qos import EVENT_QOS


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("etoc_test_stalled_reader")
    seen = []

    def on_message(_data: bytes) -> None:
        if not seen:
            print("received", flush=True)
        seen.append(1)

    node.create_subscription(Telemetry, sys.argv[1], on_message, EVENT_QOS, raw=True)
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)


if __name__ == "__main__":
    main()
