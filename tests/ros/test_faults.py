"""Faults in real runs: injected faults, forged messages, two runs at once (a killed
supervisor: test_crash.py)."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys

import pytest

from etoc_agent.records.inspect import inspect_summary
from etoc_agent.records.reader import read_bag
from etoc_agent.runtime.contracts import EXIT_SUSPECT
from etoc_msgs_schema import telemetry_topic
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.twin import run_twin
from tests.support.deploy import (
    FAST,
    PAPER,
    ROOT,
    launch,
    start,
    still_running,
    wait_mid_run,
)
from tests.support.rosenv import fresh_domain_id, wait_until

pytestmark = pytest.mark.ros


def twin_counts(path, duration):
    twin = run_twin(load_scenario(path), duration=duration)
    return twin, {i: (twin.comm_counts[i], twin.control_counts[i]) for i in twin.agent_ids}


def counts(summary):
    return {a["id"]: (a["comm_events"], a["control_events"]) for a in summary["agents"]}


def test_dropped_broadcasts_are_accounted_and_move_sum_v(tmp_path):
    out = tmp_path / "drop"
    status, output = launch(FAST, out, "--duration", "4", "--fault", "drop:1->2:0.5:1")
    assert status == 0, output
    assert "fault injection on for this run: drop:1->2:0.5:1" in output
    summary = inspect_summary(read_bag(out / "bag"))
    assert "agent 2 drops 50% of agent 1's broadcasts" in summary["fault"]
    link = next(x for x in summary["links"] if (x["from"], x["to"]) == (1, 2))
    assert link["injected_drops"] > 0 and link["accounted"]
    assert all(x["accounted"] for x in summary["links"]) and summary["gaps"] == 0
    # Without the fault sum_i v_i is conserved; losing broadcasts breaks it (but does not
    # move the optimum: tests/ros/test_fault_effects.py).
    twin = run_twin(load_scenario(FAST), duration=4.0)
    conserved = sum(twin.final[i]["v"] for i in twin.agent_ids)
    initial = summary["sum_v"]["initial"]
    assert abs(conserved - initial) < 1e-9
    assert abs(summary["sum_v"]["final"] - initial) > 1e-6


def test_a_frozen_agent_is_named_and_no_other(tmp_path):
    out = tmp_path / "freeze"
    status, output = launch(
        PAPER, out, "--duration", "30", "--agent-timeout", "2", "--fault", "freeze:2:0.5"
    )
    assert status == 1, output
    assert "agent 2 stopped answering" in output
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["ended"] == "fault" and summary["file_complete"]
    # Its neighbours hold its last broadcast and finish their ticks: only agent 2 is named.
    assert summary["detail"].startswith("agent 2 stopped answering")
    assert not any(f"agent {i}" in summary["detail"] for i in (1, 3, 4))


# Long enough that the forged messages arrive while agent 2 still counts: the intruder
# may be matched only at a periodic discovery announcement (3 s, Fast DDS), and a 30 s
# run lasted 1.2-2.3 s of wall time on a fast machine (a fresh-clone CI run had agent 2
# report its links before they came: 0 invalid of 3).
FORGED_RUN = 90.0


def test_forged_messages_never_reach_the_generator_and_are_reported(tmp_path):
    import rclpy
    from etoc_msgs.msg import StateBroadcast

    from etoc_agent.ros.qos import EVENT_QOS

    out = tmp_path / "forged"
    domain = fresh_domain_id()
    proc = subprocess.Popen(
        [
            "bash",
            "scripts/launch.sh",
            str(PAPER),
            "--out",
            str(out),
            "--duration",
            str(FORGED_RUN),
            "--domain-id",
            str(domain),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("etoc_intruder", context=context)
        forged = node.create_publisher(StateBroadcast, "/etoc/agent_1/state", EVENT_QOS)
        stray = node.create_publisher(StateBroadcast, "/etoc/agent_99/state", EVENT_QOS)
        wait_mid_run(out, ticks=5, proc=proc)
        wait_until(lambda: forged.get_subscription_count() >= 2, 30)
        forged.publish(StateBroadcast(agent_id=9, seq=10**6, z=50.0, v=50.0))  # wrong id
        forged.publish(StateBroadcast(agent_id=1, seq=1, z=50.0, v=50.0))  # a repeat
        forged.publish(StateBroadcast(agent_id=1, seq=10**6, z=math.nan, v=0.0))  # NaN
        stray.publish(StateBroadcast(agent_id=99, seq=1))
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
        rclpy.shutdown(context=context)
    assert proc.returncode == EXIT_SUSPECT, stdout + stderr
    summary = inspect_summary(read_bag(out / "bag"))
    _, expected = twin_counts(PAPER, FORGED_RUN)
    # Untagged, all three are rejected before any check of their content, and recorded
    # apart: the state channel holds only agent 1's own broadcasts.
    assert counts(summary) == expected
    link = next(x for x in summary["links"] if (x["from"], x["to"]) == (1, 2))
    assert link["invalid"] == 3 and link["accounted"]
    rec = read_bag(out / "bag")
    assert rec.result["rejected_messages"]["/etoc/agent_1/state"]["count"] == 3
    assert "etoc_intruder" in rec.result["unexpected_publishers"]["/etoc/agent_1/state"]
    assert "etoc_intruder" in rec.result["unexpected_publishers"]["/etoc/agent_99/state"]
    assert any("/etoc/agent_99/state" in s for s in summary["suspicions"])


def test_two_runs_at_once_do_not_see_each_other(tmp_path):
    first = start(PAPER, tmp_path / "a", "--duration", "3")
    second = start(FAST, tmp_path / "b", "--duration", "3")
    outputs = [p.communicate(timeout=240) for p in (first, second)]
    assert first.returncode == 0 and second.returncode == 0, outputs
    for path, out in ((PAPER, tmp_path / "a"), (FAST, tmp_path / "b")):
        summary = inspect_summary(read_bag(out / "bag"))
        _, expected = twin_counts(path, 3.0)
        assert counts(summary) == expected
        assert not summary["unexpected_publishers"] and summary["invalid_messages"] == 0
        assert {t for t in summary["topics"] if "/agent_" in t} == {
            f"/etoc/agent_{i}/{k}"
            for i in expected
            for k in ("state", "control", "telemetry", "trajectory")  # acks: not recorded
        }


def test_a_drifting_agent_clock_is_named_in_realtime(tmp_path):
    out = tmp_path / "skew"
    status, output = launch(
        FAST, out, "--clock", "realtime", "--duration", "8", "--fault", "skew:2:-3"
    )
    assert status == 1, output
    errors = [line for line in output.splitlines() if line.startswith("etoc-supervisor: error:")]
    # +3 s, less the supervisor's own delivery delay the estimate takes out (a few ms)
    drift = re.search(r"agent 2's clock drifts: \+(\d+\.\d+) s", errors[0]) if errors else None
    assert drift and 2.9 < float(drift.group(1)) < 3.1, output
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["ended"] == "fault" and "agent 2" in summary["detail"]
    assert summary["file_complete"]


def test_an_agent_leaves_once_its_last_reports_are_acknowledged_or_names_who_did_not(tmp_path):
    # A reliable writer resends a lost sample only while it exists: an agent that left at
    # once could lose its FINAL report (a CI run: "agents [2] sent no final report"). Here
    # a reader of agent 1's telemetry stops answering; agent 1 waits SETTLE_S for it, names
    # the topic, and the run still ends normally.
    out, domain = tmp_path / "settle", fresh_domain_id()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    said = tmp_path / "reader.out"
    with said.open("w") as stdout:
        reader = subprocess.Popen(
            [sys.executable, "-m", "tests.support.stalled_reader", telemetry_topic(1)],
            stdout=stdout,
            env=env,
            cwd=ROOT,
        )
    try:
        proc = start(FAST, out, "--clock", "realtime", "--duration", "4", domain=domain)
        # Its READY report came: agent 1's writer has matched this reader.
        wait_until(lambda: "received" in said.read_text(), 60, lambda: still_running(proc))
        reader.send_signal(signal.SIGSTOP)
        stdout, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 0, stdout + stderr
    finally:
        reader.kill()
        reader.wait()
    agent_1 = (out / "logs" / "agent_1.log").read_text()
    assert f"not acknowledged before leaving: ['{telemetry_topic(1)}']" in agent_1
    for other in (2, 3):
        assert "not acknowledged" not in (out / "logs" / f"agent_{other}.log").read_text()
