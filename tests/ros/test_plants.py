"""External plants (docs/scenario-format.md#external-plants): agents that read their state
from a JointState topic and command a Float64MultiArray one, with ``etoc-plant`` standing
in for the hardware, all started through ``launch.sh`` as a user starts them."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from sensor_msgs.msg import JointState

from etoc_agent.records.inspect import inspect_summary
from etoc_agent.records.model import suspicions
from etoc_agent.records.reader import read_bag
from etoc_agent.ros.qos import SENSOR_WRITER_QOS
from etoc_agent.runtime.contracts import EXIT_SUSPECT
from etoc_plant_sim.external import (
    RESIDUAL_SUSPECT_SHARE,
    default_joints,
    joints_from_state,
    sensor_topic,
)
from etoc_plant_sim.scenario import load_scenario
from tests.support import netns
from tests.support.deploy import ROOT, launch, pids, start, still_running, wait_mid_run
from tests.support.intruder import Intruder
from tests.support.rosenv import fresh_domain_id, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.ros]

TUNED = ROOT / "scenarios" / "paper_example_tuned.yaml"
EXTERNAL = ("--clock", "realtime", "--external-plants")
# Measured (docs/scenario-format.md#external-plants): with 100 Hz sensing every output of
# the tuned example ends within 1.2e-4 of y* after 30 s (lockstep, internal: 7.3e-5) and
# stays within 5.9e-4 over the last 5 s; this leaves a machine twice as slow room.
TOLERANCE = 2e-3


def finish(proc: subprocess.Popen, timeout: float) -> tuple[int, str]:
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        stop(proc)
        raise
    return proc.returncode, stdout + stderr


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM: launch.sh stops the supervisor, then every child, by pid."""
    if proc.poll() is None:
        proc.terminate()
        proc.communicate(timeout=30)


def commands_and_controls(bag: Path) -> dict[int, tuple[int, int]]:
    """Per agent: messages on its actuator topic, control updates on its control topic."""
    rec = read_bag(bag)
    controls = rec.per_agent("control")
    return {
        int(i): (len(rec.messages[p["command_topic"]]), len(controls[int(i)]))
        for i, p in rec.result["plants"].items()
    }


def test_the_tuned_example_with_external_plants_ends_at_the_optimum(tmp_path: Path):
    status, output = launch(TUNED, tmp_path / "run", *EXTERNAL, timeout=240)
    assert status == 0, output
    rec = read_bag(tmp_path / "run" / "bag")
    summary = inspect_summary(rec)
    assert summary["ended"] == "normal", summary["detail"]
    assert summary["max_abs_error"] <= TOLERANCE, summary["agents"]
    pairs = commands_and_controls(tmp_path / "run" / "bag")
    assert set(pairs) == {1, 2, 3, 4}
    for i, (commands, controls) in pairs.items():
        assert commands == controls > 0, (i, commands, controls)
    for a in summary["agents"]:
        plant = a["plant"]
        assert plant["mode"] == "external" and plant["commands"] == a["control_events"]
        assert plant["samples"] > 1000, plant  # 100 Hz for 30 s
        # A lone late command under load may put a sample beyond the bound: counted, but
        # within RESIDUAL_SUSPECT_SHARE (the run ended normal, asserted above).
        r = plant["residual"]
        assert r["over_bound"] <= RESIDUAL_SUSPECT_SHARE * r["samples"], plant
        assert 0 < plant["sample_age_s"]["p50"] < 0.1, plant
    shown = subprocess.run(
        ["etoc", "inspect", str(tmp_path / "run" / "bag")], capture_output=True, text=True
    )
    assert shown.returncode == 0 and " external " in shown.stdout, shown.stdout


def test_a_killed_plant_ends_the_run_within_its_sensor_timeout(tmp_path: Path):
    # Agent 2's plant keeps the default 0.5 s; the others' stand-ins get 3 s. On a starved
    # CI host (2026-12-25) agent 1's stand-in went 0.54 s without a sample and was named
    # first: a true fault, but not the one this test makes.
    data = yaml.safe_load(TUNED.read_text())
    for agent in data["agents"]:
        agent["plant"] = {"mode": "external", "sensor_timeout": 0.5 if agent["id"] == 2 else 3.0}
    scenario = tmp_path / "killed_plant.yaml"
    scenario.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    proc = start(scenario, out, *EXTERNAL, "--duration", "60")
    try:
        wait_mid_run(out, ticks=3, timeout=120, proc=proc)
        plant_2 = pids(out)[-3]  # supervisor, agents 1-4, then the stand-ins of 1-4
        assert "--agent-ids 2" in Path(f"/proc/{plant_2}/cmdline").read_text().replace("\0", " ")
        os.kill(plant_2, signal.SIGKILL)
        killed = time.time()
        status, output = finish(proc, timeout=30)
    finally:
        stop(proc)
    assert status == 1, output
    assert "agent 2's plant: no state for" in output, output
    rec = read_bag(out / "bag")
    assert rec.result["ended"] == "fault"
    assert "agent 2's plant: no state for" in rec.result["detail"]
    assert "/etoc/agent_2/plant/joint_states" in rec.result["detail"]
    # The supervisor's log line carries the Unix time it named the fault.
    line = next(
        line
        for line in (out / "logs" / "supervisor.log").read_text().splitlines()
        if line.startswith("[ERROR]") and "agent 2's plant" in line
    )
    named_after = float(line.split("] [")[1].split("]")[0]) - killed
    # The 0.5 s timeout, checked every 0.1 s, runs from the last sample the supervisor got,
    # which came up to a sample period (10 ms) and its delivery before the kill: a CI run
    # named it 0.498 s after the kill.
    assert 0.4 <= named_after < 1.5, named_after


def test_a_forged_sensor_is_named_and_its_lies_are_counted(tmp_path: Path):
    """A process without keys publishes agent 2's JointState: plausible lies and NaN."""
    domain = fresh_domain_id()
    out = tmp_path / "run"
    scenario = load_scenario(TUNED)
    order = scenario.agent(2).plant.order
    joints = default_joints(2, order)
    proc = start(TUNED, out, *EXTERNAL, "--duration", "15", domain=domain)
    intruder = Intruder(domain)
    try:
        pub = intruder.publisher(JointState, sensor_topic(2), SENSOR_WRITER_QOS)
        # Matched during the start-up, not mid-run: on a starved CI host the match came
        # 7 s after the run's t = 3 s, and the forgeries only after its end.
        wait_until(lambda: pub.get_subscription_count() >= 2, 120, intruder.spin)
        wait_mid_run(out, ticks=3, timeout=120, proc=proc)
        for n in range(60):
            x = np.full(order, math.nan if n % 20 == 0 else 3.0)
            names, position, velocity = joints_from_state(x, joints)
            msg = JointState(name=names, position=position, velocity=velocity)
            ns = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
            pub.publish(msg)
            still_running(proc, 0.02)  # paces the forgeries: about 50 a second
        status, output = finish(proc, timeout=120)
    finally:
        intruder.close()
        stop(proc)
    assert status == 3, output
    result = read_bag(out / "bag").result
    topic = sensor_topic(2)
    assert "etoc_intruder" in result["unexpected_publishers"][topic]
    assert result["plants"]["2"]["residual"]["over_bound"] > 0, result["plants"]["2"]
    reasons = result["rejected_messages"][topic]["reasons"]
    assert any("not finite" in why for why in reasons), reasons
    assert "beyond the residual bound" in result["detail"]


def test_lockstep_refuses_external_plants_with_one_line(tmp_path: Path):
    status, output = launch(TUNED, tmp_path / "run", "--external-plants", timeout=60)
    lines = [line for line in output.splitlines() if line.strip()]
    assert status == 2, output
    assert len(lines) == 1 and "need --clock realtime" in lines[0], lines
    assert not (tmp_path / "run").exists()


def test_a_plant_on_another_host_than_its_agent(tmp_path: Path):
    reason = netns.unavailable_reason()
    if reason is not None:
        pytest.fail(f"network namespaces unavailable: {reason}")
    with netns.hosts(["h0", "h1", "h2"]) as ns:
        placement = {"supervisor": "h0", "1": "h1", "2": "h1", "3": "h1", "4": "h1", "p2": "h2"}
        options = [o for who, host in placement.items() for o in ("--netns", f"{who}={ns[host]}")]
        out = tmp_path / "run"
        proc = start(TUNED, out, *EXTERNAL, "--duration", "10", *options)
        try:
            status, output = finish(proc, timeout=180)
        finally:
            stop(proc)
        # What this test checks is the crossing. Under load (a CI run of 24 min) a stand-in
        # beside its agent has had samples beyond the residual bound: that check's own
        # test is the tuned example's; here it may make the run suspect, nothing else may.
        doubts = suspicions(read_bag(out / "bag").result or {})
        residual_only = all("beyond the residual bound" in d for d in doubts)
        assert status == 0 or (status == EXIT_SUSPECT and residual_only), output
        assert netns.bridge_bytes("h2") > 10_000  # agent 2's samples crossed the bridge
    pairs = commands_and_controls(out / "bag")
    assert all(c == u > 0 for c, u in pairs.values()), pairs
