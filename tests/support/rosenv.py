"""Helpers for tests that start real rclpy processes: domain ids and waiting on conditions."""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable

_counter = itertools.count()


def fresh_domain_id() -> int:
    """A ROS_DOMAIN_ID no other test of this run uses (1..101: above, DDS's ports are in
    Linux's ephemeral range and another socket can hold one; ROS 2 docs, About Domain ID)."""
    return 1 + (os.getpid() * 13 + next(_counter)) % 101


def wait_until(
    condition: Callable[[], object], timeout: float, poll: Callable[[], object] | None = None
) -> object:
    """Poll ``condition`` (running ``poll`` between tries) until it is truthy or time runs out."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"condition not met within {timeout} s")
        if poll is not None:
            poll()
