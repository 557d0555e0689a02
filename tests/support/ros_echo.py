"""A real rclpy process for the message round-trip test: echoes raw bytes of every etoc type.

For each etoc message type ``T`` it subscribes to ``/etoc_test/T/in`` and republishes the
same serialized bytes on ``/etoc_test/T/out``; it exits after ``--count`` echoes.
"""

from __future__ import annotations

import argparse
import importlib

import rclpy
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

from etoc_msgs_schema import message_types

QOS = QoSProfile(
    depth=10,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)


def message_class(type_name: str) -> type:
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--count", type=int, required=True)
    count = parser.parse_args().count
    rclpy.init()
    node = rclpy.create_node("etoc_test_echo")
    echoed = [0]
    keep = []
    for type_name in message_types():
        cls = message_class(type_name)
        short = type_name.rsplit("/", 1)[1]
        pub = node.create_publisher(cls, f"/etoc_test/{short}/out", QOS)

        def echo(data: bytes, pub=pub) -> None:
            pub.publish(data)
            echoed[0] += 1

        keep.append(node.create_subscription(cls, f"/etoc_test/{short}/in", echo, QOS, raw=True))
    while rclpy.ok() and echoed[0] < count:
        rclpy.spin_once(node, timeout_sec=0.1)
    # Stay until the echoes are delivered: reliable, transient-local publishers keep them.
    for _ in range(20):
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
