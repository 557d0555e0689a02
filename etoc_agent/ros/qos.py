"""QoS of every etoc topic, in one place, and its rosbag2 ``offered_qos_profiles`` form.

Writers of state, control, telemetry and the ticks are RELIABLE and TRANSIENT_LOCAL: a
subscriber that matches late (the recorder, a neighbour that starts after the t = 0
broadcast) still gets what it missed. Their readers keep ALL (``READER_QOS``), bounded by
the Fast DDS profile every etoc process loads (``fastdds_profile.xml``,
:func:`use_dds_profile`): a full reader refuses new samples instead of dropping the oldest,
and a refused sample stays in its writer's history to be resent. So a flood of forged
samples (from any writer of the topic: readers keep one queue for all of them) cannot push
a genuine one out; it can only delay it, for as long as the writer's history holds it:
``STATE_HISTORY_DEPTH`` (500) broadcasts, control updates and acks, 5 s of one per 10-ms
tick (docs/security.md#what-a-flood-costs). Telemetry, trajectory batches and run status
keep ``HISTORY_DEPTH`` (100): in lockstep the fastest agent runs at most
``LOCKSTEP_LEAD_TICKS`` (64) ticks ahead of the slowest, a batch goes out every
``LOCKSTEP_BATCH_TICKS``, and in realtime one per simulated second.
"""

from __future__ import annotations

import os
from pathlib import Path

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
    "DDS_PROFILE",
    "EVENT_QOS",
    "PLAN_QOS",
    "READER_QOS",
    "RECORDER_SENSOR_QOS",
    "SENSOR_READER_QOS",
    "SENSOR_WRITER_QOS",
    "STATE_QOS",
    "TICK_QOS",
    "qos_dict",
    "use_dds_profile",
]

HISTORY_DEPTH = 100
STATE_HISTORY_DEPTH = 500
DDS_PROFILE = Path(__file__).with_name("fastdds_profile.xml")
"""Every etoc reader's resource limits (docs/security.md#what-a-flood-costs)."""


def use_dds_profile() -> None:
    """Call before ``rclpy.init``: Fast DDS reads the profile when the process's first
    participant is made. A profile file the user names (FASTRTPS_DEFAULT_PROFILES_FILE) is
    kept; its readers then have Fast DDS's default limits (5000 samples) unless it sets
    them."""
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(DDS_PROFILE))


EVENT_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=HISTORY_DEPTH,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)
"""Telemetry, trajectory batches and run status (writers)."""

STATE_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=STATE_HISTORY_DEPTH,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)
"""State broadcasts and control updates (writers): deep enough to outlast a flood."""

READER_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_ALL,
    depth=HISTORY_DEPTH,  # not used with KEEP_ALL: the profile's max_samples bounds it
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)
"""Every reader of an etoc topic (agents, plants, the recorder): nothing is dropped to
make room; a full queue holds new samples back at their writers."""

TICK_QOS = EVENT_QOS
"""The lockstep tick (writer): reliable and latched, so an agent that matches late gets it."""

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

ACK_QOS = STATE_QOS
"""Lockstep acknowledgements (writer): reliable and latched like the state, so a neighbour
whose subscription matches late still gets every acknowledgement it must wait for."""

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
