"""Helpers for tests that start real rclpy processes: domain ids and waiting on conditions."""

from __future__ import annotations

import itertools
import os
import time
import zlib
from collections.abc import Callable

_counter = itertools.count()


def fresh_domain_id() -> int:
    """A ROS_DOMAIN_ID no other test of this run uses (1..100: above, DDS's ports are in
    Linux's ephemeral range and another socket can hold one; ROS 2 docs, About Domain ID).

    Side by side (pytest-xdist, ``-n W``), worker k of W takes the ids that are k modulo W
    (W divides 100), so two tests running at once never share a domain; the run's own
    offset keeps two pytest runs on one machine apart too."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:])
    if 100 % workers:
        raise ValueError(f"-n {workers}: the worker count must divide 100 (1, 2, 4, 5, ...)")
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or str(os.getpid())
    offset = zlib.crc32(run.encode())
    slot = (offset + next(_counter)) % (100 // workers)
    return 1 + (offset * workers + slot * workers + worker) % 100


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
