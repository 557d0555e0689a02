"""The deployment across hosts: agents in network namespaces of their own, DDS over a bridge.

Each test builds a small LAN (tests/support/netns.py: a bridge and hosts h0..h3 on 10.213.7.0/24,
all inside namespaces it creates and deletes) and starts ``scripts/launch.sh`` with the
supervisor on h0 and the agents of the paper example on h1 (agents 1 and 2, one process
each), h2 (agent 3) and h3 (agent 4). launch.sh sets FASTDDS_BUILTIN_TRANSPORTS=UDPv4, so no
message takes the shared-memory shortcut: everything crosses the veth links.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from etoc_agent.records.inspect import inspect_summary, traffic
from etoc_agent.records.reader import read_bag
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.twin import run_twin
from tests.support import netns
from tests.support.deploy import PAPER, start, wait_mid_run

pytestmark = [pytest.mark.slow, pytest.mark.ros]

HOSTS = ["h0", "h1", "h2", "h3"]
PLACEMENT = {"supervisor": "h0", "1": "h1", "2": "h1", "3": "h2", "4": "h3"}


def _hosts(multicast: bool) -> Iterator[dict[str, str]]:
    """Hosts h0..h3 on one bridge; fails, naming why, where they cannot be made (root and
    ``ip netns`` are needed: a skip would pass a run that tested nothing)."""
    reason = netns.unavailable_reason()
    if reason is not None:
        pytest.fail(f"network namespaces unavailable: {reason}")
    with netns.hosts(HOSTS, multicast=multicast) as namespaces:
        yield namespaces


@pytest.fixture
def lan() -> Iterator[dict[str, str]]:
    yield from _hosts(multicast=True)


@pytest.fixture
def blocked_lan() -> Iterator[dict[str, str]]:
    """Hosts h0..h3 on a bridge that passes no multicast (WiFi, cloud networks)."""
    yield from _hosts(multicast=False)


def run(out: Path, *options: str, timeout: float = 120) -> tuple[int, str]:
    """launch.sh on the paper example to its end: (status, stdout + stderr)."""
    proc = start(PAPER, out, *options)
    try:
        return finish(proc, timeout)
    finally:
        stop(proc)


def netns_options(namespaces: dict[str, str]) -> list[str]:
    options = []
    for who, host in PLACEMENT.items():
        options += ["--netns", f"{who}={namespaces[host]}"]
    return options


def finish(proc: subprocess.Popen, timeout: float) -> tuple[int, str]:
    """launch.sh's status and its stdout + stderr; stops it (and its children) if it hangs."""
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        stop(proc)
        raise
    return proc.returncode, stdout + stderr


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM makes launch.sh stop the supervisor, then every agent, by pid."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def host_keystores(tmp_path: Path) -> list[str]:
    """A keystore made once, copied as a user would: each host gets the roster and only
    the private keys of what it runs (mode 0600 kept); the --keys-for options for them."""
    store = tmp_path / "keystore"
    made = subprocess.run(["etoc", "keys", str(PAPER), "--out", str(store)], capture_output=True)
    assert made.returncode == 0, made.stderr
    options = []
    for host in HOSTS:
        whos = [who for who, h in PLACEMENT.items() if h == host]
        copy = tmp_path / "hosts" / host
        copy.mkdir(parents=True)
        shutil.copy(store / "roster.json", copy)
        for who in whos:
            name = "supervisor.key" if who == "supervisor" else f"agent_{who}.key"
            shutil.copy2(store / name, copy)
        options += ["--keys-for", f"{','.join(whos)}={copy}"]
    return options


def test_agents_on_three_hosts_match_the_twin(lan, tmp_path: Path):
    duration = 3.0
    out = tmp_path / "run"
    keys = host_keystores(tmp_path)
    proc = start(PAPER, out, "--duration", str(duration), *netns_options(lan), *keys)
    try:
        status, output = finish(proc, timeout=120)
    finally:
        stop(proc)
    assert status == 0, output
    for host in ("h1", "h2", "h3"):  # the agents' messages did cross the bridge
        assert netns.bridge_bytes(host) > 10_000, host
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["ended"] == "normal", summary["detail"]
    assert summary["authenticated"] and "keystore" in output
    twin = run_twin(load_scenario(PAPER), duration=duration)
    counts = {a["id"]: (a["comm_events"], a["control_events"]) for a in summary["agents"]}
    assert counts == {i: (twin.comm_counts[i], twin.control_counts[i]) for i in twin.agent_ids}


def test_partition_is_detected_and_named(lan, tmp_path: Path):
    agent_timeout = 2.0
    out = tmp_path / "run"
    proc = start(
        PAPER,
        out,
        *("--duration", "60", "--agent-timeout", str(agent_timeout)),
        *netns_options(lan),
    )
    try:
        wait_mid_run(out, ticks=20, timeout=90, proc=proc)
        netns.cut(lan[PLACEMENT["4"]])
        cut_at = time.monotonic()
        status, output = finish(proc, timeout=agent_timeout + 13)
        took = time.monotonic() - cut_at
    finally:
        stop(proc)
    assert status == 1, output
    assert took < 15, f"the partition took {took:.1f} s to be reported"
    errors = [line for line in output.splitlines() if line.startswith("etoc-supervisor: error:")]
    assert errors, output
    named = re.search(r"error: (.*?) stopped answering", errors[0])
    assert named is not None and named.group(1) == "agent 4", errors[0]
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["file_complete"], summary
    assert summary["ended"] == "fault", summary["detail"]
    assert "agent 4 stopped answering" in summary["detail"]


def test_realtime_traffic_across_hosts_stays_within_the_budget(lan, tmp_path: Path):
    duration = 5.0
    out = tmp_path / "run"
    proc = start(
        PAPER, out, "--clock", "realtime", "--duration", str(duration), *netns_options(lan)
    )
    try:
        status, output = finish(proc, timeout=120)
    finally:
        stop(proc)
    assert status == 0, output
    rec = read_bag(out / "bag")
    figure = traffic(rec)
    assert figure["non_events_per_s"] <= figure["budget_per_s"], figure
    # Every agent's clock was checked against the supervisor's, across the bridge.
    assert set(rec.result["clock_skew_seconds"]) == {"1", "2", "3", "4"}
    assert all(abs(s["max"]) < 1.0 for s in rec.result["clock_skew_seconds"].values())


def test_a_realtime_run_across_hosts_outlasts_the_agents_patience(lan, tmp_path: Path):
    """Longer than 6 x agent_timeout across the bridge: the supervisor's realtime
    heartbeat reaches every host, and the run ends normally."""
    timeout, duration = 1.0, 8.0
    out = tmp_path / "run"
    proc = start(
        PAPER, out, "--clock", "realtime", "--duration", str(duration),
        "--agent-timeout", str(timeout), *netns_options(lan),
    )  # fmt: skip
    try:
        status, output = finish(proc, timeout=120)
    finally:
        stop(proc)
    assert duration > 6 * timeout
    assert status == 0, output
    rec = read_bag(out / "bag")
    assert rec.result["ended"] == "normal" and rec.result["ticks_completed"] == 800
    assert set(rec.result["realtime"]) == {"lag_s", "skew_s"}


def test_with_multicast_blocked_simple_discovery_finds_nobody_and_says_so(blocked_lan, tmp_path):
    out = tmp_path / "run"
    options = netns_options(blocked_lan)
    status, output = run(out, "--duration", "3", "--startup-timeout", "8", *options, timeout=90)
    assert status == 1, output
    errors = [line for line in output.splitlines() if line.startswith("etoc-supervisor: error:")]
    assert errors, output
    assert "agents [1, 2, 3, 4] were never discovered" in errors[0], errors[0]
    assert "multicast" in errors[0] and "--discovery-server" in errors[0]


def test_with_multicast_blocked_a_discovery_server_run_equals_the_twin(blocked_lan, tmp_path):
    duration = 3.0
    out = tmp_path / "run"
    options = ("--discovery-server", "auto", *netns_options(blocked_lan))
    status, output = run(out, "--duration", str(duration), *options)
    assert status == 0, output
    server = netns.address(HOSTS, PLACEMENT["supervisor"])  # auto: on the supervisor's host
    assert (out / "discovery_server").read_text().startswith(f"{server}:")
    for host in ("h1", "h2", "h3"):
        assert netns.bridge_bytes(host) > 10_000, host
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["ended"] == "normal", summary["detail"]
    assert summary["discovery"]["server"].startswith(f"{server}:")
    twin = run_twin(load_scenario(PAPER), duration=duration)
    counts = {a["id"]: (a["comm_events"], a["control_events"]) for a in summary["agents"]}
    assert counts == {i: (twin.comm_counts[i], twin.control_counts[i]) for i in twin.agent_ids}


def test_with_multicast_blocked_a_realtime_run_under_a_server_ends_normally(blocked_lan, tmp_path):
    duration = 4.0
    out = tmp_path / "run"
    options = ("--discovery-server", "auto", *netns_options(blocked_lan))
    status, output = run(out, "--clock", "realtime", "--duration", str(duration), *options)
    assert status == 0, output
    rec = read_bag(out / "bag")
    assert rec.result["ended"] == "normal" and rec.result["ticks_completed"] == 400
    assert set(rec.result["clock_skew_seconds"]) == {"1", "2", "3", "4"}
