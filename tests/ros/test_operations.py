"""Operating a run on one host: a Fast DDS discovery server (launch.sh --discovery-server),
health on /diagnostics, and the live view in Foxglove (launch.sh --live, read by a
WebSocket client of our own). Across hosts with multicast blocked: tests/ros/test_netns.py.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from etoc_agent.records.inspect import inspect_summary
from etoc_agent.records.reader import Recording, read_bag
from etoc_agent.runtime.health import ERROR, OK, WARN
from etoc_msgs_schema import definition
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.twin import run_twin
from tests.support.deploy import (
    LAUNCH,
    PAPER,
    ROOT,
    pids,
    start,
    still_running,
    wait_mid_run,
    wait_on,
)
from tests.support.diagnostics import DiagnosticsWatch
from tests.support.foxglove_client import FoxgloveClient
from tests.support.rosenv import fresh_domain_id, wait_until

pytestmark = pytest.mark.ros

WRAPPER = ROOT / "scripts" / "bin" / "fast-discovery-server"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bound_udp_ports(pid: int) -> set[int]:
    """The UDP ports process ``pid`` holds a socket on (from /proc: its fds' inodes)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        target = os.readlink(fd)
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            ports.add(int(fields[1].split(":")[1], 16))
    return ports


def _stop(
    proc: subprocess.Popen,
    client: FoxgloveClient | None = None,
    impostor: subprocess.Popen | None = None,
) -> None:
    """Whatever a test started, stopped by pid: its viewer, its impostor, then the run
    (SIGTERM makes launch.sh stop every child)."""
    if client is not None:
        client.close()
    if impostor is not None:
        impostor.terminate()
        impostor.wait(timeout=20)
    if proc.poll() is None:
        proc.terminate()
        proc.communicate(timeout=30)


def test_the_shipped_discovery_server_starts_and_listens(tmp_path: Path):
    port = free_udp_port()
    log = tmp_path / "server.log"
    with log.open("w") as out:
        server = subprocess.Popen(
            [str(WRAPPER), "-i", "0", "-l", "127.0.0.1", "-p", str(port)], stdout=out, stderr=out
        )
    try:
        wait_until(lambda: "Server is running" in log.read_text() or server.poll(), 10)
        assert server.poll() is None, log.read_text()
        wait_until(lambda: port in bound_udp_ports(server.pid), 10)
    finally:
        server.terminate()
        status = server.wait(timeout=10)
    assert status == 0, log.read_text()  # SIGTERM: it shuts down cleanly
    # scripts/env.sh (which the tests run under) puts the wrapper first on PATH
    assert shutil.which("fast-discovery-server") == str(WRAPPER)


@pytest.mark.parametrize(
    "address", ["nohost", "host:99999", "host:80", "a b:12000", ";;", "10.0.0.1:11811;x:y"]
)
def test_a_malformed_server_address_is_one_line_and_exit_2(tmp_path: Path, address: str):
    out = tmp_path / "run"
    done = subprocess.run(
        ["bash", str(LAUNCH), str(PAPER), "--out", str(out), "--discovery-server", address],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("launch.sh: error: --discovery-server"), lines
    assert "Traceback" not in done.stderr and not out.exists()


def test_an_auto_server_that_cannot_start_is_one_line_and_exit_2(tmp_path: Path):
    """FASTDDS_BUILTIN_TRANSPORTS=NONE leaves the server no transport: it exits at once."""
    out = tmp_path / "run"
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "NONE"}
    done = subprocess.run(
        ["bash", str(LAUNCH), str(PAPER), "--out", str(out), "--discovery-server", "auto"],
        capture_output=True, text=True, timeout=60, env=env,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert "--discovery-server auto: the server did not start (status 1)" in lines[0]
    assert "Server creation failed" in lines[0]
    assert not (out / "bag").exists()


@pytest.mark.parametrize("host", ["127.0.0.1", "10.255.255.1"])  # this host, or beyond it
def test_an_unreachable_server_ends_in_the_startup_timeout_naming_it(tmp_path: Path, host: str):
    address = f"{host}:{free_udp_port()}"  # nobody listens there
    proc = start(PAPER, tmp_path / "run", "--discovery-server", address, "--startup-timeout", "6")
    _, stderr = proc.communicate(timeout=90)
    assert proc.returncode == 1, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("etoc-supervisor: error")]
    assert errors and "not ready within the start-up timeout of 6 s" in errors[0], stderr
    assert f"never discovered through the discovery server {address}" in errors[0]
    assert "agents [1, 2, 3, 4] were never discovered" in errors[0]
    if host != "127.0.0.1":  # the nodes' transports must leave this host to reach it
        assert (
            f"--discovery-server {address}: not on this host, so discovery range SUBNET" in stderr
        )


def test_under_an_auto_server_lockstep_equals_the_twin_and_an_impostor_is_named(tmp_path):
    """The impostor, a plain client of the same server, publishes on agent 1's ack topic,
    which the supervisor does not read (acks are not recorded): only as a super client
    does the supervisor learn of it. It publishes on /diagnostics too."""
    # 90 s: the impostor (a process of its own, started once the server runs) must be up
    # before the run ends, 4 s of wall time at the fastest real-time factor seen (24).
    domain, out, duration = fresh_domain_id(), tmp_path / "run", 90.0
    proc = start(PAPER, out, "--duration", str(duration), "--discovery-server", "auto",
                 domain=domain)  # fmt: skip
    impostor = None
    try:
        server_file = out / "discovery_server"
        wait_until(server_file.exists, 60)
        address = server_file.read_text().strip()
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_DISCOVERY_SERVER": address}
        impostor = subprocess.Popen(
            [sys.executable, "-m", "tests.support.impostor", "/etoc/agent_1/ack", "/diagnostics"],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        log = out / "logs" / "supervisor.log"

        def named() -> bool:
            return log.exists() and log.read_text().count("etoc_impostor") >= 2

        wait_until(lambda: named() or proc.poll() is not None, 60, lambda: wait_on(proc))
        assert named(), log.read_text()  # both of its topics, by the end at the latest
        _, stderr = proc.communicate(timeout=120)
    finally:
        _stop(proc, impostor=impostor)
    assert proc.returncode == 3, stderr  # completed, not clean: the impostor
    assert "discovery server (started here, pid" in stderr and address in stderr
    rec = read_bag(out / "bag")
    assert rec.result["unexpected_publishers"] == {
        "/etoc/agent_1/ack": ["etoc_impostor"],
        "/diagnostics": ["etoc_impostor"],  # the graph check watches /diagnostics too
    }
    assert rec.result["discovery"] == {"server": address, "lost_at_s": None}
    summary = inspect_summary(rec)
    twin = run_twin(load_scenario(PAPER), duration=duration)
    counts = {a["id"]: (a["comm_events"], a["control_events"]) for a in summary["agents"]}
    assert counts == {i: (twin.comm_counts[i], twin.control_counts[i]) for i in twin.agent_ids}
    assert summary["health"]["etoc/run"]["worst"] == "WARN", summary["health"]
    assert_run_warned(rec, "unexpected publishers")
    server_pid = int((out / "discovery_server.pid").read_text())
    assert not Path(f"/proc/{server_pid}").exists()  # stopped by pid at the end


def test_a_server_lost_mid_run_is_named_and_the_run_goes_on(tmp_path: Path):
    out = tmp_path / "run"
    proc = start(PAPER, out, "--clock", "realtime", "--duration", "8",
                 "--discovery-server", "auto")  # fmt: skip
    try:
        wait_mid_run(out, ticks=2, timeout=60)
        server_pid = int((out / "discovery_server.pid").read_text())
        os.kill(server_pid, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=90)
    finally:
        _stop(proc)
    assert proc.returncode == 0, stderr  # DDS data goes peer to peer: the run completes
    warning = [line for line in stderr.splitlines() if "discovery server at" in line]
    assert warning and warning[0].startswith("etoc-supervisor: warning:"), stderr
    assert "cannot find them" in warning[0]
    rec = read_bag(out / "bag")
    lost = rec.result["discovery"]["lost_at_s"]
    assert lost is not None and 0 < lost < 8.0, rec.result["discovery"]
    assert rec.result["ended"] == "normal" and rec.result["ticks_completed"] == 800
    assert rec.result["health"]["etoc/run"]["worst"] == "WARN", rec.result["health"]
    assert_run_warned(rec, "lost")


@pytest.mark.slow
def test_a_killed_agent_is_warned_within_3_s_on_diagnostics_and_ok_after_its_restart(tmp_path):
    domain, out = fresh_domain_id(), tmp_path / "run"
    watch = DiagnosticsWatch(domain)
    proc = start(PAPER, out, "--clock", "realtime", "--duration", "14", "--respawn",
                 domain=domain)  # fmt: skip
    try:
        name = "etoc/agent_2"
        wait_until(lambda: watch.first(name, 0.0, {OK}) and watch.seen[name][-1].values.get(
            "tick", "-1") not in ("-1", "0"), 60, watch.spin)  # fmt: skip
        # Its checkpoint goes to disk on a thread after its batch: killed before that, it
        # rejoins from its initial state and the run ends "suspect" (seen in CI).
        wait_until(lambda: (out / "checkpoints" / "agent_2.json").exists(), 30, watch.spin)
        agent_2 = pids(out)[2]  # the supervisor, then agents 1, 2, ...
        os.kill(agent_2, signal.SIGKILL)
        killed = time.monotonic()
        warned = wait_until(lambda: watch.first(name, killed, {WARN, ERROR}), 3.0, watch.spin)
        took = warned.at - killed
        back = wait_until(lambda: watch.first(name, warned.at, {OK}), 30, watch.spin)
        _, stderr = proc.communicate(timeout=90)
    finally:
        watch.close()
        _stop(proc)
    assert took < 3.0
    assert "silent" in warned.message, warned
    assert back.values["restarts"] == "1" and back.values["incarnation"] == "1", back
    assert proc.returncode == 0, stderr
    rec = read_bag(out / "bag")
    worst = rec.result["health"][name]
    assert worst["worst"] in ("WARN", "ERROR") and worst["since_s"] > 0, worst
    assert rec.messages.get("/diagnostics"), "the bag records /diagnostics"
    shown = subprocess.run(["etoc", "inspect", str(out / "bag")], capture_output=True, text=True)
    assert f"agent_2: {worst['worst']} from t = {worst['since_s']:.2f} s" in shown.stdout


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def assert_run_warned(rec: Recording, words: str) -> None:
    """The run's recorded statuses say ``words`` at WARN. Not the health log's message: it
    keeps the first at the worst level, and on a starved host a slow start ("still
    starting after 11 s", CI 2026-12-25) was a WARN before the concern under test."""
    said = [
        (s.level[0] if isinstance(s.level, bytes) else int(s.level), s.message)
        for array in rec.messages["/diagnostics"]
        for s in array.status
        if s.name == "etoc/run"
    ]
    assert any(level == WARN and words in message for level, message in said), said[-5:]


def _decoder(channel: dict):
    """A decoder from the channel's own advertised schema, as Foxglove decodes it."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg", channel
    schema = Schema(id=1, name=channel["schemaName"], encoding="ros2msg",
                    data=channel["schema"].encode())  # fmt: skip
    return DecoderFactory().decoder_for("cdr", schema)


def _client(port: int, proc: subprocess.Popen, **options) -> FoxgloveClient:
    """Connected once the supervisor serves (it starts with the run)."""

    def connected() -> FoxgloveClient | None:
        try:
            return FoxgloveClient(f"ws://127.0.0.1:{port}", **options)
        except OSError:
            return None

    return wait_until(connected, 60, lambda: still_running(proc))


def test_the_live_view_serves_every_channel_and_the_agents_states_as_recorded(tmp_path: Path):
    """Every broadcast recorded after the first one served live is served too, bit for bit.
    (How many an agent sends in 6 s varies in realtime: under load agent 1 sent 2, not 15.)"""
    port, out = free_tcp_port(), tmp_path / "run"
    proc = start(PAPER, out, "--clock", "realtime", "--duration", "6", "--live", str(port))
    client, states = None, [f"/etoc/agent_{i}/state" for i in (1, 2, 3, 4)]
    try:
        client = _client(port, proc)
        wanted = {f"/etoc/agent_{i}/{k}" for i in (1, 2, 3, 4) for k in ("state", "control",
                  "trajectory")} | {"/diagnostics", "/etoc/tick", "/clock"}  # fmt: skip
        wait_until(lambda: wanted <= set(client.channels), 20, client.pump)
        assert client.server_info is not None and client.server_info["name"] == "etoc"
        client.subscribe(*states, "/diagnostics")
        while proc.poll() is None and not client.closed:
            client.pump(0.2)
        if not client.closed:
            client.pump(0.5)  # what was sent before the server closed with the run
        _, stderr = proc.communicate(timeout=30)
    finally:
        _stop(proc, client=client)
    assert proc.returncode == 0, stderr
    assert client.channels[states[0]]["schema"] == definition("etoc_msgs/msg/StateBroadcast")
    decode = _decoder(client.channels[states[0]])
    bag = read_bag(out / "bag")
    served = 0
    for i, topic in enumerate(states, start=1):
        live = {m.seq: m.z for m in (decode(data) for _, data in client.messages.get(topic, []))}
        recorded = {m.seq: m.z for m in bag.per_agent("state")[i]}
        since = {seq: z for seq, z in recorded.items() if live and seq >= min(live)}
        assert live == since, (i, live, recorded)  # bit for bit, as floats; none missed
        served += len(live)
    assert served >= 10, served  # the team sent 50 and 61 in two runs inspected (one loaded)
    diagnostics = _decoder(client.channels["/diagnostics"])
    names = {s.name for _, d in client.messages["/diagnostics"] for s in diagnostics(d).status}
    assert names == {"etoc/run", *(f"etoc/agent_{i}" for i in (1, 2, 3, 4))}
    figures = bag.result["live_view"]
    assert figures["port"] == port and figures["sent"] > 0, figures
    assert figures["host"] == "127.0.0.1"  # localhost unless --live-host says otherwise


@pytest.mark.slow
def test_a_viewer_that_stops_reading_for_30_s_does_not_slow_the_run(tmp_path: Path):
    """It subscribes to every channel, then reads nothing for 30 s behind a 4 KiB socket
    buffer: the server's queue for it fills and drops, the run does not wait. The agents'
    control updates alone (on about half of the ticks) fill it. Without external plants:
    with them, on a slow host (2026-12-24), the stand-ins' samples reached the agents
    100-250 ms late, with or without the viewer, and the plants' residual check made the
    run "suspect"; that is the residual check's job, not this test's."""
    port, out = free_tcp_port(), tmp_path / "run"
    proc = start(PAPER, out, "--clock", "realtime", "--duration", "36", "--live", str(port),
                 "--live-rate", "1000")  # fmt: skip
    client = None
    try:
        client = _client(port, proc, receive_buffer=4096, max_queue=4)
        agents = {f"/etoc/agent_{i}/{k}" for i in (1, 2, 3, 4) for k in ("state", "control")}
        wait_until(lambda: agents <= set(client.channels), 20, client.pump)
        client.subscribe(*client.channels)
        client.pump(1.0)
        got_before = sum(len(m) for m in client.messages.values())
        stopped = time.monotonic()
        wait_until(lambda: time.monotonic() - stopped > 30, 40, lambda: still_running(proc, 1.0))
        client.pump(2.0)  # it reads again: the server still serves it
        got_after = sum(len(m) for m in client.messages.values())
        _, stderr = proc.communicate(timeout=60)
    finally:
        _stop(proc, client=client)
    assert proc.returncode == 0, stderr
    assert got_before > 0 and got_after > got_before
    rec = read_bag(out / "bag")
    assert rec.result["ended"] == "normal" and rec.result["ticks_completed"] == 3600
    lag, skew = rec.result["realtime"]["lag_s"], rec.result["realtime"]["skew_s"]
    assert lag["p99"] < 0.02 and skew["p99"] < 0.1, rec.result["realtime"]


@pytest.mark.parametrize("value", ["abc", "0", "70000"])
def test_a_bad_live_port_is_one_line_and_exit_2(tmp_path: Path, value: str):
    out = tmp_path / "run"
    done = subprocess.run(
        ["bash", str(LAUNCH), str(PAPER), "--out", str(out), "--live", value],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"launch.sh: error: --live: expected a TCP port 1..65535, got {value}"
    ]
    assert not out.exists()


def test_a_live_port_in_use_is_one_line_and_exit_2_before_anything_is_recorded(tmp_path):
    out = tmp_path / "run"
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        proc = start(PAPER, out, "--live", str(port))
        _, stderr = proc.communicate(timeout=90)
    assert proc.returncode == 2, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("etoc-supervisor: error")]
    assert len(errors) == 1 and f"live view: cannot serve on 127.0.0.1:{port}" in errors[0]
    assert "Traceback" not in stderr and not (out / "bag").exists()


def test_a_server_lost_before_the_start_is_named_in_the_startup_fault(tmp_path: Path):
    """Killed as soon as launch.sh has it running, before any node has started: nobody
    finds anybody, and the start-up fault says why."""
    out = tmp_path / "run"
    proc = start(PAPER, out, "--discovery-server", "auto", "--startup-timeout", "6")
    try:
        pid_file = out / "discovery_server.pid"
        wait_until(lambda: pid_file.exists() and pid_file.read_text().strip(), 60)
        os.kill(int(pid_file.read_text()), signal.SIGKILL)
        _, stderr = proc.communicate(timeout=90)
    finally:
        _stop(proc)
    assert proc.returncode == 1, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("etoc-supervisor: error")]
    assert errors and "never discovered through the discovery server" in errors[0], stderr
    assert "stopped at t = 0.00 s" in errors[0] and "cannot find them" in errors[0]
