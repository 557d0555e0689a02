"""Realtime runs that hold, started through scripts/launch.sh: real processes, real DDS.

Each test runs on a ROS domain of its own and reads back the bag the run recorded.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from etoc_agent.records.reader import read_bag
from etoc_agent.records.summary import inspect_summary
from tests.support.deploy import FAST, launch

pytestmark = pytest.mark.ros


def test_a_realtime_run_longer_than_the_agents_patience_ends_normally(tmp_path):
    """The agents give up after 6 x agent_timeout without a tick message; the
    supervisor's realtime heartbeat keeps a run of 8 s at agent_timeout 1 s going (before
    it, every such run ended in 'stopped answering' at about 6 s)."""
    out = tmp_path / "long"
    timeout, duration = 1.0, 8.0
    assert duration > 6 * timeout
    status, output = launch(
        FAST, out, "--clock", "realtime", "--agent-timeout", str(timeout),
        "--duration", str(duration),
    )  # fmt: skip
    assert status == 0, output
    rec = read_bag(out / "bag")
    summary = inspect_summary(rec)
    assert summary["ended"] == "normal" and summary["detail"] == "run completed", summary
    assert rec.result["ticks_completed"] == round(duration / 0.01)
    logs = "".join(p.read_text() for p in (out / "logs").glob("agent_*.log"))
    assert "no tick from the supervisor" not in logs
    # The heartbeat: a tick message at least every agent_timeout / 2 of the run (+ start, stop).
    assert summary["topics"]["/etoc/tick"] >= duration / (timeout / 2)
    # Bounded lag / skew summaries, in the record and in etoc inspect (JSON and text).
    figures = rec.result["realtime"]
    assert set(figures) == {"lag_s", "skew_s"}
    for q in figures.values():
        assert set(q) == {"p50", "p99", "max"} and q["p50"] <= q["p99"] <= q["max"]
    assert rec.result["lag_seconds"]["1"]["count"] == round(duration / 0.01)
    shown = subprocess.run(
        [sys.executable, "-m", "etoc_agent.cli.main", "inspect", "--json", str(out / "bag")],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert json.loads(shown.stdout)["realtime"] == figures
    text = subprocess.run(
        [sys.executable, "-m", "etoc_agent.cli.main", "inspect", str(out / "bag")],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert "realtime: lag_s (ms) p50 " in text and "; skew_s (ms) p50 " in text
