"""The interface package: real DDS round trips between processes, and MCAP schema texts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import rclpy
import rclpy.executors
from builtin_interfaces.msg import Time
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message

from etoc_msgs_schema import definition, message_types
from tests.support.ros_echo import QOS, message_class
from tests.support.rosenv import fresh_domain_id, wait_until

pytestmark = pytest.mark.ros


def sample(type_name: str):
    """A message of each type with every field set to something non-default."""
    cls = message_class(type_name)
    msg = cls()
    for field, kind in cls.get_fields_and_field_types().items():
        value = {
            "uint32": 7,
            "float64": 0.1234567890123,
            "uint64": 123456789012,
            "int64": -3,
            "uint8": 3,
            "double": 0.1234567890123,
            "boolean": True,
            "octet": 3,
            "string": "agent 7 stopped answering",
            "builtin_interfaces/Time": Time(sec=12, nanosec=340000000),
            "sequence<double>": [1.5, -2.25, 3.0],
            "sequence<float>": [1.5, -2.25, 3.0],
            "sequence<uint32>": [1, 2, 3],
            "sequence<uint64>": [4, 5, 6],
            "sequence<int64>": [-7, 8, 9],
            "sequence<boolean>": [True, False, True],
            "sequence<uint8>": bytes(range(32)),
        }[kind]
        setattr(msg, field, value)
    return msg


def test_every_message_type_makes_a_dds_round_trip_between_processes():
    types = message_types()
    assert len(types) >= 5
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain_id()))
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    echo = subprocess.Popen(
        [sys.executable, "-m", "tests.support.ros_echo", "--count", str(len(types))],
        env=env,
        cwd=Path(__file__).resolve().parents[2],
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("etoc_test_client", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        received: dict[str, object] = {}
        pubs = {}
        for type_name in types:
            cls, short = message_class(type_name), type_name.rsplit("/", 1)[1]
            pubs[type_name] = node.create_publisher(cls, f"/etoc_test/{short}/in", QOS)
            node.create_subscription(
                cls,
                f"/etoc_test/{short}/out",
                lambda m, t=type_name: received.__setitem__(t, m),
                QOS,
            )
        spin = lambda: executor.spin_once(timeout_sec=0.05)  # noqa: E731
        wait_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 30, spin)
        sent = {t: sample(t) for t in types}
        for type_name, msg in sent.items():
            pubs[type_name].publish(msg)
        wait_until(lambda: len(received) == len(types), 30, spin)
        for type_name in types:
            assert received[type_name] == sent[type_name], type_name
        assert echo.wait(timeout=30) == 0
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()
        rclpy.shutdown(context=context)


@pytest.mark.parametrize("type_name", [*message_types(), "rosgraph_msgs/msg/Clock"])
def test_schema_text_decodes_what_rclpy_serializes(type_name):
    if type_name.startswith("rosgraph"):
        from rosgraph_msgs.msg import Clock

        msg = Clock(clock=Time(sec=3, nanosec=5))
    else:
        msg = sample(type_name)
    schema = Schema(id=1, name=type_name, encoding="ros2msg", data=definition(type_name).encode())
    decode = DecoderFactory().decoder_for("cdr", schema)
    decoded = decode(serialize_message(msg))
    for field in type(msg).get_fields_and_field_types():
        mine, theirs = getattr(msg, field), getattr(decoded, field)
        if isinstance(mine, Time):
            assert (theirs.sec, theirs.nanosec) == (mine.sec, mine.nanosec)
        elif isinstance(mine, str | int | float | bool):
            assert theirs == mine, field
        else:
            assert list(theirs) == list(mine), field


def test_definition_follows_rosbag2_layout():
    text = definition("etoc_msgs/msg/StateBroadcast")
    root, dep = text.split("=" * 80 + "\n")
    assert "float64 z" in root and "uint64 seq" in root
    assert dep.startswith("MSG: builtin_interfaces/Time\n")
    assert "int32 sec" in dep
