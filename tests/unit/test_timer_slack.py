"""The agent process's timer slack: set in a child process (it is per process and
inherited), read back with prctl(PR_GET_TIMERSLACK)."""

from __future__ import annotations

import subprocess
import sys

CHILD = """
import ctypes
from etoc_agent.ros.executor import tight_timer_slack
prctl = ctypes.CDLL(None).prctl
before = prctl(30, 0, 0, 0, 0)
ok = tight_timer_slack()
print(before, ok, prctl(30, 0, 0, 0, 0), tight_timer_slack(0))
"""


def test_tight_timer_slack_sets_one_nanosecond() -> None:
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, check=True)
    before, ok, after, refused = out.stdout.split()
    assert int(before) != 1  # the kernel's default is 50 us
    assert ok == "True" and int(after) == 1
    assert refused == "False"  # 0 would mean "the default again": not ours to ask
