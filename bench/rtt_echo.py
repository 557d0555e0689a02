"""Echo peer for the round-trip measurement: /etoc_bench/ping -> /etoc_bench/pong, raw bytes."""

from __future__ import annotations

import sys

import rclpy
from etoc_msgs.msg import StateBroadcast

sys.path.insert(0, __file__.rsplit("/", 2)[0])
from etoc_agent.ros.executor import make_executor
from etoc_agent.ros.qos import EVENT_QOS


def main() -> None:
    rclpy.init()
    executor = make_executor()
    node = rclpy.create_node("etoc_bench_echo")
    executor.add_node(node)
    pub = node.create_publisher(StateBroadcast, "/etoc_bench/pong", EVENT_QOS)
    done = []

    def echo(data: bytes) -> None:
        pub.publish(data)

    def stop(msg: StateBroadcast) -> None:
        done.append(msg)

    node.create_subscription(StateBroadcast, "/etoc_bench/ping", echo, EVENT_QOS, raw=True)
    node.create_subscription(StateBroadcast, "/etoc_bench/stop", stop, EVENT_QOS)
    while rclpy.ok() and not done:
        executor.spin_once(timeout_sec=0.5)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
