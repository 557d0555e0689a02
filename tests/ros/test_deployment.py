"""The distributed deployment, started through scripts/launch.sh: real processes, real DDS.

Every test runs on a ROS domain of its own and reads the bag the run recorded.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from etoc_agent.records.inspect import inspect_summary, traffic
from etoc_agent.records.reader import read_bag
from etoc_agent.runtime import cpu_split
from etoc_agent.runtime.contracts import LOCKSTEP_BATCH_TICKS
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.step import threshold
from etoc_plant_sim.twin import run_twin
from tests.support.deploy import (
    FAST,
    LAUNCH,
    PAPER,
    alive,
    launch,
    pids,
    scheduling_policies,
    start,
    wait_mid_run,
)
from tests.support.rosenv import wait_until

pytestmark = pytest.mark.ros

DURATION = 3.0


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory) -> tuple[Path, object]:
    """One lockstep run of the paper example, and the twin over the same ticks."""
    out = tmp_path_factory.mktemp("lockstep") / "run"
    status, output = launch(PAPER, out, "--duration", str(DURATION))
    assert status == 0, output
    twin = run_twin(load_scenario(PAPER), duration=DURATION)
    return out / "bag", twin


def test_message_counts_per_agent_equal_the_twin(lockstep_run):
    bag, twin = lockstep_run
    rec = read_bag(bag)
    states, controls = rec.per_agent("state"), rec.per_agent("control")
    for i in twin.agent_ids:
        assert len(states[i]) == twin.comm_counts[i], f"agent {i} broadcasts"
        assert len(controls[i]) == twin.control_counts[i], f"agent {i} control updates"
        twin_comm = [e["tick"] for e in twin.events if e["agent"] == i and e["kind"] == "comm"]
        twin_ctrl = [e["tick"] for e in twin.events if e["agent"] == i and e["kind"] == "control"]
        assert sorted(m.tick for m in states[i]) == twin_comm
        assert sorted(m.tick for m in controls[i]) == twin_ctrl
        assert [m.seq for m in sorted(states[i], key=lambda m: m.seq)] == list(
            range(1, len(twin_comm) + 1)
        )


def test_final_states_agree_with_the_twin_to_1e_9(lockstep_run):
    bag, twin = lockstep_run
    telemetry = read_bag(bag).per_agent("telemetry")
    for i in twin.agent_ids:
        last = max(telemetry[i], key=lambda m: m.tick)
        assert last.tick + 1 == twin.n_ticks
        final = twin.final[i]
        mine = [*last.x, last.z, last.v, last.y, last.u]
        theirs = [*final["x"], final["z"], final["v"], final["y"], final["u"]]
        assert max(abs(a - b) for a, b in zip(mine, theirs, strict=True)) <= 1e-9


def test_agents_sharing_a_process_equal_the_twin_event_for_event(tmp_path):
    """Two agents per process: links inside a process go through the local bus, the
    others through DDS; the run must not be able to tell."""
    out = tmp_path / "shared"
    status, output = launch(PAPER, out, "--duration", str(DURATION), "--agents-per-process", "2")
    assert status == 0, output
    assert len(list((out / "logs").glob("agent_*.log"))) == 2
    twin = run_twin(load_scenario(PAPER), duration=DURATION)
    rec = read_bag(out / "bag")
    states, controls = rec.per_agent("state"), rec.per_agent("control")
    for i in twin.agent_ids:
        twin_comm = [e["tick"] for e in twin.events if e["agent"] == i and e["kind"] == "comm"]
        twin_ctrl = [e["tick"] for e in twin.events if e["agent"] == i and e["kind"] == "control"]
        assert sorted(m.tick for m in states[i]) == twin_comm, f"agent {i} broadcasts"
        assert sorted(m.tick for m in controls[i]) == twin_ctrl, f"agent {i} control updates"
        last = max(rec.per_agent("telemetry")[i], key=lambda m: m.tick)
        assert abs(last.z - twin.final[i]["z"]) <= 1e-9 and abs(last.y - twin.final[i]["y"]) <= 1e-9
    summary = inspect_summary(rec)
    assert all(x["accounted"] and x["received"] == x["sent"] for x in summary["links"])


def test_recorded_acknowledgements_say_what_the_trajectory_rows_say(tmp_path):
    """The bag leaves the acknowledgements out because the trajectory has them: with
    --record-acks they are in, one per agent and tick, equal to the rows'."""
    out = tmp_path / "acks"
    status, output = launch(FAST, out, "--duration", "1", "--record-acks")
    assert status == 0, output
    rec = read_bag(out / "bag")
    acks = rec.per_agent("ack")
    rows = rec.tick_reports()
    assert sorted(acks) == sorted(rows) and len(acks) >= 2
    for i, reports in rows.items():
        from_rows = [(m.tick, m.latest_seq) for m in reports if m.tick >= 0]
        assert len(from_rows) == round(1 / 0.01)
        assert sorted((m.tick, m.seq) for m in acks[i]) == from_rows, f"agent {i}"


def test_every_broadcast_is_a_communication_event_and_nothing_else_is(lockstep_run):
    bag, _ = lockstep_run
    rec = read_bag(bag)
    p = load_scenario(PAPER).with_params(duration=DURATION).params
    states, telemetry = rec.per_agent("state"), rec.per_agent("telemetry")
    for i, reports in telemetry.items():
        fired = {m.tick + 1 for m in reports if m.tick >= 0 and m.comm_fired}
        broadcast_ticks = {m.tick for m in states[i]}
        assert broadcast_ticks == fired | {0}, f"agent {i} published between events"
        for m in reports:
            if m.tick < 0:
                continue
            t = (m.tick + 1) * p.h
            expected = threshold(p.c0_comm, p.c1_comm, p.gamma_comm, t)
            assert math.isclose(m.comm_threshold, expected, rel_tol=1e-12)
            assert (m.comm_error >= m.comm_threshold) == m.comm_fired
        # The broadcast value is the state at that tick, recomputed from the report.
        by_tick = {m.tick + 1: m for m in reports if m.tick >= 0}
        for s in states[i]:
            if s.tick:
                assert (s.z, s.v) == (by_tick[s.tick].z, by_tick[s.tick].v)


def test_the_bag_opens_with_mcap_ros2_and_rosbags_and_every_message_decodes(lockstep_run):
    bag, _ = lockstep_run
    summary = inspect_summary(read_bag(bag))
    total = sum(summary["topics"].values())
    mcap_file = next(bag.glob("*.mcap"))
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = sum(1 for _ in reader.iter_decoded_messages())
        stats = reader.get_summary().statistics
        schemas = reader.get_summary().schemas
    assert decoded == total == stats.message_count
    assert all(s.encoding == "ros2msg" for s in schemas.values())
    # A schema that uses builtin_interfaces/Time carries its definition too.
    assert all(b"MSG: builtin_interfaces/Time" in s.data
               for s in schemas.values() if b"builtin_interfaces/Time" in s.data)  # fmt: skip

    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        count = 0
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            count += 1
        assert count == total
        assert all(c.ext.offered_qos_profiles for c in reader.connections)
    assert summary["ended_normally"] and summary["clock_mode"] == "lockstep"
    # t = 0, then each time the slowest agent's batch moves it on (the last tick included):
    # batches of LOCKSTEP_BATCH_TICKS, or shorter where an agent reached the horizon before
    # the supervisor moved it on (a loaded CI machine: 56 /clock messages for 19 batches).
    n_ticks = round(DURATION / 0.01)
    batches = sum(n for t, n in summary["topics"].items() if t.endswith("/trajectory"))
    clocks = summary["topics"]["/clock"]
    assert 1 + math.ceil(n_ticks / LOCKSTEP_BATCH_TICKS) <= clocks <= 1 + batches
    assert not any(t.endswith("/ack") for t in summary["topics"])  # the agents' business


@pytest.mark.parametrize("per_process", ["1", "3"])  # 3: one process, the local bus
def test_realtime_mode_converges_and_counts_stay_near_the_twin(tmp_path, monkeypatch, per_process):
    out = tmp_path / "rt"
    # 3: the three agents tick as one stack (below STACK_MIN_LANES they would not)
    monkeypatch.setenv("ETOC_STACK_MIN_LANES", "2" if per_process == "3" else "")
    status, output = launch(
        FAST, out, "--clock", "realtime", "--real-time-factor", "2",
        "--agents-per-process", per_process,
    )  # fmt: skip
    assert status == 0, output
    rec = read_bag(out / "bag")
    summary = inspect_summary(rec)
    twin = run_twin(load_scenario(FAST))
    assert summary["clock_mode"] == "realtime" and summary["ended_normally"]
    assert summary["max_abs_error"] < 0.1 and twin.max_abs_error < 0.1
    # Realtime receivers use whatever broadcasts have arrived: totals stay within 30 %.
    comm = sum(a["comm_events"] for a in summary["agents"])
    assert abs(comm - sum(twin.comm_counts.values())) <= 0.3 * sum(twin.comm_counts.values())
    assert set(rec.result["lag_seconds"]) == {"1", "2", "3"}
    assert set(rec.result["clock_skew_seconds"]) == {"1", "2", "3"}
    # No per-tick /clock or telemetry: what is not an event stays within 3 per agent + 10.
    figure = traffic(rec)
    assert figure["non_events_per_s"] <= figure["budget_per_s"], figure
    assert summary["topics"]["/clock"] <= figure["simulated_s"] + 2
    # Each process logs where its CPU went while ticking (the bench's profile): its phases
    # are the main thread's time, to /proc's 10-ms clock ticks and a few marks' worth.
    for log in (out / "logs").glob("agent_*.log"):
        split = cpu_split.parse(log.read_text())
        assert split is not None, log.name
        phases = sum(split[p] for p in cpu_split.PHASES)
        assert split["stack" if per_process == "3" else "protocol"] > 0, split
        assert abs(phases - split["main_threads"]) <= 0.02 + 0.1 * phases, split


def test_a_killed_agent_ends_the_run_with_its_name_and_a_valid_bag(tmp_path):
    out = tmp_path / "kill"
    # 60000 ticks, so the kill lands mid-run with the fast lockstep runtime
    proc = start(PAPER, out, "--duration", "600", "--agent-timeout", "2")
    wait_mid_run(out, proc=proc)
    supervisor, *agents = pids(out)
    victim = agents[1]  # agent 2's process
    killed_at = time.monotonic()
    os.kill(victim, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=60)
    took = time.monotonic() - killed_at
    assert proc.returncode == 1, stdout + stderr
    assert took < 2 + 8, f"took {took:.1f} s to notice"
    assert "agent 2 stopped answering" in stderr
    # launch.sh names the process and how it ended, at once.
    assert "agent process [2] died (status 137, SIGKILL); not restarted" in stderr, stderr
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["ended"] == "fault" and "agent 2" in summary["detail"]
    assert summary["file_complete"] and not summary["ended_normally"]
    # Every message up to the fault: each telemetry stream is gapless from READY on.
    rec = read_bag(out / "bag")
    for i, reports in rec.tick_reports().items():
        ticks = [m.tick for m in reports]
        assert ticks == list(range(-1, len(ticks) - 1)), f"agent {i}"
    assert not any(alive(p) for p in [supervisor, *agents])


def test_an_agent_process_that_dies_at_start_up_is_named_after_agent_timeout(tmp_path):
    """A CI run lost two agent processes before the start; nothing said so until the
    supervisor gave up on them 6 x agent_timeout (180 s) later. The plants here are
    external with no stand-in, so the run cannot start and the kill lands before it."""
    out = tmp_path / "startup_death"
    proc = start(PAPER, out, "--clock", "realtime", "--external-plants", "--no-plant-standins",
                 "--agent-timeout", "3", "--startup-timeout", "120")  # fmt: skip
    log = out / "logs" / "supervisor.log"
    # The supervisor's first line comes after it handles SIGUSR1 (supervisor_loop.py).
    wait_until(lambda: log.exists() and "etoc_supervisor" in log.read_text(), 60)
    wait_until(lambda: (out / "pids").exists() and len(pids(out)) >= 5, 30)
    os.kill(pids(out)[2], signal.SIGKILL)  # the supervisor, then agents 1, 2, ...
    killed_at = time.monotonic()
    stdout, stderr = proc.communicate(timeout=90)
    took = time.monotonic() - killed_at
    assert proc.returncode == 1, stdout + stderr
    assert "agent process [2] died (status 137, SIGKILL); not restarted" in stderr, stderr
    assert "agents [2] stopped answering during start-up: no report for 3.0 s" in stderr, stderr
    assert "launch.sh saw their process die" in stderr, stderr
    # 6 x agent_timeout is 18 s: the supervisor named it after agent_timeout instead.
    assert took < 12, f"took {took:.1f} s"


def test_ctrl_c_stops_every_child_and_finishes_the_bag(tmp_path):
    out = tmp_path / "int"
    # 60000 ticks: the lean lockstep runtime does 6000 in a few seconds; SIGINT lands mid-run
    proc = start(PAPER, out, "--duration", "600")
    wait_mid_run(out, proc=proc)
    children = pids(out)
    # Lockstep agents give up the core to whom they woke only once they block
    # (executor.batch_scheduling); the supervisor keeps the normal policy.
    assert [scheduling_policies(p) for p in children] == [{0}] + [{3}] * (len(children) - 1)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stdout + stderr
    wait_until(lambda: not any(alive(p) for p in children), 10)
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["file_complete"] and summary["ended"] == "interrupted"
    assert summary["topics"]["/clock"] > 1


def test_etoc_inspect_prints_the_simulate_shape_with_topic_counts(lockstep_run):
    bag, twin = lockstep_run
    done = subprocess.run(
        ["etoc", "inspect", str(bag), "--json", "--twin"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    simulated = twin.summary()
    assert set(simulated) <= set(summary)
    for mine, theirs in zip(summary["agents"], simulated["agents"], strict=True):
        assert mine["id"] == theirs["id"]
        assert mine["comm_events"] == theirs["comm_events"]
        assert mine["control_events"] == theirs["control_events"]
        assert mine["min_comm_interval"] == pytest.approx(theirs["min_comm_interval"])
        assert mine["y"] == pytest.approx(theirs["y"], abs=1e-9)
    assert [a["comm_events"] for a in summary["twin"]["agents"]] == [
        a["comm_events"] for a in summary["agents"]
    ]
    assert summary["topics"]["/etoc/agent_1/state"] == twin.comm_counts[1]
    assert summary["ended_normally"] is True


@pytest.mark.parametrize("command", ["inspect", "recover"])
@pytest.mark.parametrize("target", ["missing", "empty_dir", "not_mcap"])
def test_inspect_and_recover_reject_what_is_not_a_bag_in_one_line(tmp_path, target, command):
    path = tmp_path / target
    if target == "empty_dir":
        path.mkdir()
    elif target == "not_mcap":
        path.mkdir()
        (path / "x_0.mcap").write_bytes(b"this is not mcap")
    before = sorted((p.name, p.stat().st_size) for p in tmp_path.rglob("*"))
    done = subprocess.run(["etoc", command, str(path)], capture_output=True, text=True)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert str(path) in done.stderr
    assert sorted((p.name, p.stat().st_size) for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("domain", ["300", "-1", "x"])
def test_a_domain_id_outside_0_to_232_is_one_line_and_leaves_nothing(tmp_path, domain):
    out = tmp_path / "run"
    done = subprocess.run(
        ["bash", str(LAUNCH), str(FAST), "--out", str(out), "--domain-id", domain],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr == f"launch.sh: error: --domain-id: expected 0..232, got {domain}\n"
    assert not out.exists()


def _layout_paths(node) -> list[str]:
    """Every message path a Foxglove layout names (series, x axes, raw-message topics)."""
    found = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("value", "topicPath", "topicToRender") and isinstance(value, str):
                found.append(value)
            else:
                found += _layout_paths(value)
    elif isinstance(node, list):
        for item in node:
            found += _layout_paths(item)
    return found


def _schema_fields(text: str) -> dict[str, dict[str, str]]:
    """``{type: {field: field type}}`` of a ``ros2msg`` schema and its dependencies."""
    types: dict[str, dict[str, str]] = {}
    name = ""
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line.startswith("MSG: "):
            name = line[5:].strip()
        elif line and not line.startswith("===") and "=" not in line.split()[-1]:
            ftype, fname = line.split()[:2]
            types.setdefault(name, {})[fname] = ftype.split("[")[0]
    return types


def test_the_foxglove_layout_names_only_topics_and_fields_of_the_bag(lockstep_run):
    bag, twin = lockstep_run
    layout = json.loads((Path(__file__).parents[2] / "docs/foxglove/etoc.json").read_text())
    with open(next(bag.glob("*.mcap")), "rb") as f:
        summary = make_reader(f).get_summary()
    schema_of = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    paths = _layout_paths(layout["configById"])
    assert paths
    for path in paths:
        topic = max((t for t in schema_of if path == t or path.startswith(t + ".")), key=len)
        fields = _schema_fields(schema_of[topic].data.decode())
        kind = ""  # the top-level message
        for part in filter(None, path[len(topic) :].split(".")):
            name = part.split("[")[0]
            assert name in fields[kind], f"{path}: no field {name} in {schema_of[topic].name}"
            ftype = fields[kind][name]
            kind = next((k for k in fields if k and k.replace("/msg/", "/") == ftype), "")
    # what the layout is for: y, z, u and the events of every agent, and the run status
    for i in twin.agent_ids:
        for wanted in (
            f"/etoc/agent_{i}/trajectory.y[:]",
            f"/etoc/agent_{i}/trajectory.z[:]",
            f"/etoc/agent_{i}/trajectory.u[:]",
            f"/etoc/agent_{i}/state.tick",
            f"/etoc/agent_{i}/control.tick",
        ):
            assert wanted in paths
    assert "/etoc/status.phase" in paths
    assert "/diagnostics" in paths  # the diagnostics panel: health per agent and for the run
