"""Lockstep agents' scheduling policy: set in a child process, on a thread that was there
before the call and one started after it, read back from /proc."""

from __future__ import annotations

import subprocess
import sys

CHILD = """
import threading, time
from etoc_agent.ros.executor import batch_scheduling
from tests.support.deploy import scheduling_policies
import os
stop = threading.Event()
before = threading.Thread(target=stop.wait)
before.start()
normal = scheduling_policies(os.getpid())
ok = batch_scheduling()
after = threading.Thread(target=stop.wait)  # made after the call: it inherits the policy
after.start()
print(sorted(normal), ok, sorted(scheduling_policies(os.getpid())), threading.active_count())
stop.set()
"""


def test_batch_scheduling_covers_every_thread_and_those_made_after() -> None:
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, check=True)
    normal, ok, batch, threads = out.stdout.split()
    assert normal == "[0]"  # SCHED_OTHER before
    assert ok == "True" and batch == "[3]" and threads == "3"  # SCHED_BATCH for all three
