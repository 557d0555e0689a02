"""A real rclpy process that subscribes to one etoc topic and prints ``matched`` once its
reader is up; the test then stops it (SIGSTOP), so it holds its acknowledgements back.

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
    node.create_subscription(Telemetry, sys.argv[1], lambda _data: None, EVENT_QOS, raw=True)
    print("matched", flush=True)
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)


if __name__ == "__main__":
    main()
