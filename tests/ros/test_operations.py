"""Operating a run on one host: a Fast DDS discovery server (launch.sh --discovery-server),
and health on /diagnostics. Across hosts with multicast blocked: tests/ros/test_netns.py.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from etoc_agent.records.inspect import inspect_summary
from etoc_agent.records.reader import read_bag
from etoc_agent.runtime.health import ERROR, OK, WARN
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.twin import run_twin
from tests.support.deploy import LAUNCH, PAPER, ROOT, pids, start, wait_mid_run
from tests.support.diagnostics import DiagnosticsWatch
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


def test_an_unreachable_server_ends_in_the_startup_timeout_naming_it(tmp_path: Path):
    address = f"127.0.0.1:{free_udp_port()}"  # nobody listens there
    proc = start(PAPER, tmp_path / "run", "--discovery-server", address, "--startup-timeout", "6")
    _, stderr = proc.communicate(timeout=90)
    assert proc.returncode == 1, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("etoc-supervisor: error")]
    assert errors and "not ready within the start-up timeout of 6 s" in errors[0], stderr
    assert f"never discovered through the discovery server {address}" in errors[0]
    assert "agents [1, 2, 3, 4] were never discovered" in errors[0]


def test_under_an_auto_server_lockstep_equals_the_twin_and_an_impostor_is_named(tmp_path):
    """The impostor, a plain client of the same server, publishes on agent 1's ack topic,
    which the supervisor does not read (acks are not recorded): only as a super client
    does the supervisor learn of it."""
    domain, out, duration = fresh_domain_id(), tmp_path / "run", 30.0
    proc = start(PAPER, out, "--duration", str(duration), "--discovery-server", "auto",
                 domain=domain)  # fmt: skip
    impostor = None
    try:
        server_file = out / "discovery_server"
        wait_until(server_file.exists, 60)
        address = server_file.read_text().strip()
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_DISCOVERY_SERVER": address}
        impostor = subprocess.Popen(
            [sys.executable, "-m", "tests.support.impostor", "/etoc/agent_1/ack"],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        log = out / "logs" / "supervisor.log"
        wait_until(
            lambda: log.exists() and "etoc_impostor" in log.read_text(), 60, lambda: time.sleep(0.1)
        )
        _, stderr = proc.communicate(timeout=120)
    finally:
        if impostor is not None:
            impostor.terminate()
            impostor.wait(timeout=20)
        if proc.poll() is None:
            proc.terminate()
            proc.communicate(timeout=30)
    assert proc.returncode == 3, stderr  # completed, not clean: the impostor
    assert "discovery server (started here, pid" in stderr and address in stderr
    rec = read_bag(out / "bag")
    assert rec.result["unexpected_publishers"] == {"/etoc/agent_1/ack": ["etoc_impostor"]}
    assert rec.result["discovery"] == {"server": address, "lost_at_s": None}
    summary = inspect_summary(rec)
    twin = run_twin(load_scenario(PAPER), duration=duration)
    counts = {a["id"]: (a["comm_events"], a["control_events"]) for a in summary["agents"]}
    assert counts == {i: (twin.comm_counts[i], twin.control_counts[i]) for i in twin.agent_ids}
    run = summary["health"]["etoc/run"]
    assert run["worst"] == "WARN" and "unexpected publishers" in run["message"], run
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
        if proc.poll() is None:
            proc.terminate()
            proc.communicate(timeout=30)
    assert proc.returncode == 0, stderr  # DDS data goes peer to peer: the run completes
    warning = [line for line in stderr.splitlines() if "discovery server at" in line]
    assert warning and warning[0].startswith("etoc-supervisor: warning:"), stderr
    assert "cannot find them" in warning[0]
    rec = read_bag(out / "bag")
    lost = rec.result["discovery"]["lost_at_s"]
    assert lost is not None and 0 < lost < 8.0, rec.result["discovery"]
    assert rec.result["ended"] == "normal" and rec.result["ticks_completed"] == 800
    run = rec.result["health"]["etoc/run"]
    assert run["worst"] == "WARN" and "lost" in run["message"], run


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
        agent_2 = pids(out)[2]  # the supervisor, then agents 1, 2, ...
        os.kill(agent_2, signal.SIGKILL)
        killed = time.monotonic()
        warned = wait_until(lambda: watch.first(name, killed, {WARN, ERROR}), 3.0, watch.spin)
        took = warned.at - killed
        back = wait_until(lambda: watch.first(name, warned.at, {OK}), 30, watch.spin)
        _, stderr = proc.communicate(timeout=90)
    finally:
        watch.close()
        if proc.poll() is None:
            proc.terminate()
            proc.communicate(timeout=30)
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
