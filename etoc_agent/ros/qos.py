"""QoS of every etoc topic, in one place, and its rosbag2 ``offered_qos_profiles`` form.

State, control and telemetry are RELIABLE and TRANSIENT_LOCAL with KEEP_LAST 100: a
subscriber that matches late (the recorder, a neighbour that starts after the t = 0
broadcast) still gets the broadcasts it missed, and reliability with a history far
deeper than what can be in flight means none is dropped. In lockstep the fastest agent
runs at most ``LOCKSTEP_LEAD_TICKS`` (64) ticks ahead of the slowest, and state and
control go out only on events, so at most that many messages per topic are outstanding
and 100 is a margin (telemetry carries only READY, FINAL and WAITING heartbeats, the
trajectory one batch per ``LOCKSTEP_BATCH_TICKS``). In realtime mode a receiver that
falls 100 ticks behind is reported as lagging by the supervisor.
"""

from __future__ import annotations

from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)

__all__ = [
    "ACK_QOS",
    "CLOCK_QOS",
    "COMMAND_QOS",
    "EVENT_QOS",
    "PLAN_QOS",
    "PLAN_READER_QOS",
    "RECORDER_SENSOR_QOS",
    "SENSOR_READER_QOS",
    "SENSOR_WRITER_QOS",
    "TICK_QOS",
    "qos_dict",
]

HISTORY_DEPTH = 100

EVENT_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=HISTORY_DEPTH,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)
"""State broadcasts, control updates, telemetry and run status."""

TICK_QOS = EVENT_QOS
"""The lockstep tick: reliable and latched, so an agent that matches late still gets it."""

CLOCK_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)
"""``/clock``: the latest value is all that matters (rclpy's time source uses depth 1)."""


def qos_dict(qos: QoSProfile) -> dict:
    """The rosbag2 (metadata version 9) description of ``qos``."""

    def duration(d) -> dict:
        ns = d.nanoseconds
        return {"sec": ns // 10**9, "nsec": ns % 10**9}

    return {
        "history": qos.history.name.lower(),
        "depth": qos.depth,
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": duration(qos.deadline),
        "lifespan": duration(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": qos.avoid_ros_namespace_conventions,
    }


PLAN_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)
"""``/etoc/plan``: published once, latched for agents that start (or restart) later."""

PLAN_READER_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=16,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)
"""An agent's reader of ``/etoc/plan``: each writer's latched plan arrives, and 16 deep, a
forged one (latched first, or many) does not push the supervisor's out before it is read."""

ACK_QOS = EVENT_QOS
"""Lockstep acknowledgements: reliable and latched like the state, so a neighbour whose
subscription matches late still gets every acknowledgement it must wait for."""

# -- an external plant's topics (docs/scenario-format.md#external-plants) ---------------
SENSOR_DEPTH = 10
SENSOR_READER_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=SENSOR_DEPTH,
    reliability=QoSReliabilityPolicy.BEST_EFFORT,
    durability=QoSDurabilityPolicy.VOLATILE,
)
"""An agent's reader of its plant's JointState: best effort matches a driver's writer of
either reliability (``qos_profile_sensor_data`` is best effort); only the newest sample
counts, 10 deep absorbs a burst between two spins."""

SENSOR_WRITER_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=QoSReliabilityPolicy.BEST_EFFORT,
    durability=QoSDurabilityPolicy.VOLATILE,
)
"""``etoc-plant``'s JointState writer: rclpy's ``qos_profile_sensor_data``, as drivers do."""

RECORDER_SENSOR_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=HISTORY_DEPTH,
    reliability=QoSReliabilityPolicy.BEST_EFFORT,
    durability=QoSDurabilityPolicy.VOLATILE,
)
"""The recorder's reader of the sensor topics: best effort (matches any writer), 100 deep."""

COMMAND_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)
"""The actuator commands: reliable (a lost command is a wrong input held until the next
control event) and latched, so a plant that (re)starts takes the input in effect. A
forward command controller's reader (reliable, volatile) matches it."""
