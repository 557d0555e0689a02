"""Hostile processes on a run's domain: forged, replayed and impostor messages change
nothing (lockstep still equals the twin event for event), are recorded apart with the
publishers seen, and the run ends "suspect" (exit 3), never a clean "normal"."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey
from etoc_msgs.msg import Ack, ControlUpdate, Plan, StateBroadcast, Tick
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from etoc_agent.records.inspect import inspect_summary
from etoc_agent.records.reader import mcap_file, read_bag
from etoc_agent.ros.auth import serialized
from etoc_agent.ros.convert import state_bytes
from etoc_agent.ros.recorder import REJECTED_STORED
from etoc_agent.runtime.contracts import EXIT_SUSPECT
from etoc_agent.runtime.keys import Keystore, link_keys, load_keystore
from etoc_msgs_schema.encode import read_state
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.step import StepOutput
from etoc_plant_sim.twin import run_twin
from tests.support.deploy import PAPER, ROOT, start, still_running, wait_mid_run
from tests.support.intruder import Intruder
from tests.support.rosenv import fresh_domain_id, wait_until

pytestmark = pytest.mark.ros

# Lockstep: 12 000 ticks, 5 s on the fastest machine hour seen (a real-time factor of 24
# at N = 4; 6000 ticks then took 2.5 s, against 9-15 s on 2026-12-16). The attacks take
# 1-2 s of it, and must end before the run does.
DURATION = 120.0
FLOOD_RUN = 120.0  # the flood slows the run: its two bursts need the run to outlast them
STATE_1 = "/etoc/agent_1/state"
ACK_1 = "/etoc/agent_1/ack"


def _twin(path=PAPER, duration=DURATION) -> dict[int, tuple[int, int]]:
    twin = run_twin(load_scenario(path), duration=duration)
    return {i: (twin.comm_counts[i], twin.control_counts[i]) for i in twin.agent_ids}


def _counts(summary) -> dict[int, tuple[int, int]]:
    return {a["id"]: (a["comm_events"], a["control_events"]) for a in summary["agents"]}


def _finish(proc: subprocess.Popen, intruders: list[Intruder]) -> str:
    try:
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
        for intruder in intruders:
            intruder.close()
    return stdout + stderr


def _suspect_and_equal_to_the_twin(proc, output, out, duration: float = DURATION) -> dict:
    assert proc.returncode == EXIT_SUSPECT, output
    assert "the run completed but is not clean" in output
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["ended"] == "suspect" and summary["authenticated"] is True
    assert summary["suspicions"], summary
    # The genuine channels hold only what passed: the run is the twin's, event for event.
    assert _counts(summary) == _twin(duration=duration)
    return summary


def _rejected(out) -> list[tuple[str, str]]:
    """(topic, reason) of every message on the bag's /etoc/rejected channel."""
    rec = read_bag(out / "bag")
    return [(m.topic, m.reason) for m in rec.messages.get("/etoc/rejected", [])]


def _forge_as_agent_1(private: X25519PrivateKey, roster: Keystore, run_id: str) -> bytes:
    """A broadcast 'from agent 1' tagged for agent 2 and the supervisor with ``private``."""
    keys = link_keys(Keystore(roster.path, roster.public, {1: private}), [1], run_id)
    out = StepOutput(7, 0.07, [0.0], 3.0, 3.0, 0.0, 0.0, True, 10**9, False, 0, 0, 0, 0)
    return keys.seal(1, STATE_1, state_bytes(1, out), [2, 0])


MALFORMED = (
    b"\x00\x07\x00\x00" + bytes(60),  # not plain little-endian CDR
    b"\x00\x01\x00\x00\x01",  # cut short
    b"\x00\x01\x00\x00" + bytes(52) + b"\xff" * 8,  # sequences past the end
)
BAD_TAG = "bad tag (not the sender's, or not this run's)"


@dataclass
class Attacked:
    """One keyed lockstep run attacked mid-run in every way a keyless or wrongly keyed
    process can speak: the tests below each check one kind. One launch serves them all
    (each had a 120 s run of its own)."""

    proc: subprocess.Popen
    output: str
    out: Path
    store: Path


@pytest.fixture(scope="module")
def attacked(tmp_path_factory) -> Attacked:
    tmp = tmp_path_factory.mktemp("attacked")
    store = tmp / "keys"
    made = subprocess.run(
        ["etoc", "keys", str(PAPER), "--out", str(store)], capture_output=True, text=True
    )
    assert made.returncode == 0, made.stderr
    run_id = "known-to-the-attacker"
    # Agent 2's host: its own private key and the roster, but not agent 1's key.
    host2 = tmp / "host2"
    host2.mkdir()
    shutil.copy(store / "roster.json", host2)
    shutil.copy(store / "agent_2.key", host2)
    roster = load_keystore(host2, [2], [0, 1, 2, 3, 4])
    out, domain = tmp / "run", fresh_domain_id()
    options = ("--duration", str(DURATION), "--keys", str(store), "--run-id", run_id)
    proc = start(PAPER, out, *options, domain=domain)
    impostor = Intruder(domain, "etoc_agent_1")  # an agent's name: names prove nothing
    readers = {STATE_1: (StateBroadcast, 2), ACK_1: (Ack, 1), "/etoc/tick": (Tick, 4)}
    try:
        impostor.capture(StateBroadcast, STATE_1)
        for topic, (cls, _) in readers.items():
            impostor.publisher(cls, topic)  # matched while the run starts, not mid-run
        wait_mid_run(out, ticks=5, proc=proc)
        # Forged without a tag: agent 1's out-neighbour (agent 2) and the recorder read each.
        impostor.send(
            StateBroadcast, STATE_1, StateBroadcast(agent_id=1, seq=10**9, tick=1, z=3.0), 2
        )
        impostor.send(Ack, ACK_1, Ack(agent_id=1, tick=10**6, seq=10**9), 1)
        impostor.send(Tick, "/etoc/tick", Tick(tick=5, stop=True), 4)

        # A replay of agent 1's own (tagged) broadcast: the capture also holds the forged
        # one above, which a CI run replayed when it came in first.
        def genuine() -> list[bytes]:
            return [m for m in impostor.captured[STATE_1] if read_state(m).mac_to]

        wait_until(genuine, 30, impostor.spin)
        impostor.send(StateBroadcast, STATE_1, genuine()[0], 2)
        # Bytes that are not the topic's message, on every topic an agent reads.
        for topic, (cls, count) in readers.items():
            for data in MALFORMED:
                impostor.send(cls, topic, data, count)
        # Tagged by agent 2's host (it has the roster, not agent 1's key) and by an
        # outsider's own key, for this run's id.
        impostor.send(
            StateBroadcast, STATE_1, _forge_as_agent_1(roster.private[2], roster, run_id), 2
        )
        outsider = _forge_as_agent_1(X25519PrivateKey.generate(), roster, run_id)
        impostor.send(StateBroadcast, STATE_1, outsider, 2)
        still_running(proc)  # every attack was made mid-run
    finally:
        output = _finish(proc, [impostor])
    return Attacked(proc, output, out, store)


def test_every_attack_leaves_the_run_the_twins_and_each_rejection_accounted(attacked):
    summary = _suspect_and_equal_to_the_twin(attacked.proc, attacked.output, attacked.out)
    assert "Traceback" not in attacked.output, attacked.output
    link = next(x for x in summary["links"] if (x["from"], x["to"]) == (1, 2))
    # The forged high sequence number moved nothing: no gap, every broadcast received.
    # Invalid: the forged broadcast and ack, the replay, 3 + 3 malformed, 2 bad tags.
    assert link["accounted"] and link["gaps"] == 0 and link["invalid"] == 11, link
    rejected = summary["rejected_messages"]
    assert rejected[STATE_1]["count"] == 7 and rejected["/etoc/tick"]["count"] == 4
    assert sorted(t for t, _ in _rejected(attacked.out)) == [STATE_1] * 7 + ["/etoc/tick"] * 4


def test_forged_replayed_and_stop_messages_mid_run_change_nothing(attacked):
    summary = inspect_summary(read_bag(attacked.out / "bag"))
    reasons = summary["rejected_messages"][STATE_1]["reasons"]
    assert any("no tag" in r for r in reasons) and any("sequence number" in r for r in reasons)
    # Two publishers named etoc_agent_1, told apart by their GIDs.
    publishers = summary["rejected_messages"][STATE_1]["publishers"]
    named = [p for p in publishers if p.startswith("/etoc_agent_1 gid=")]
    assert len(named) == 2, publishers
    # An independent reader decodes every channel, the rejected one and the tags included.
    with AnyReader([attacked.out / "bag"]) as reader:
        decoded = {}
        for conn, _, raw in reader.messages():
            decoded.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    assert len(decoded["/etoc/rejected"]) == 11
    assert {m.topic for m in decoded["/etoc/rejected"]} == {STATE_1, "/etoc/tick"}
    genuine = decoded[STATE_1]
    assert all(list(m.mac_to) == [2, 0] and len(m.mac) == 32 for m in genuine)


def test_malformed_bytes_on_every_topic_an_agent_reads_stop_nothing(attacked):
    """Bytes that are not the topic's message (a foreign header, cut short) are rejected
    like a bad tag by the agents and the recorder alike; no node falls over."""
    summary = inspect_summary(read_bag(attacked.out / "bag"))
    for topic in (STATE_1, "/etoc/tick"):
        reasons = summary["rejected_messages"][topic]["reasons"]
        malformed = {r: n for r, n in reasons.items() if r.startswith("malformed: ")}
        assert sum(malformed.values()) == 3, reasons
    logs = "".join(p.read_text() for p in (attacked.out / "logs").glob("agent_*.log"))
    assert "Traceback" not in logs


def test_an_agent_host_and_an_outsider_cannot_speak_for_agent_1(attacked):
    summary = inspect_summary(read_bag(attacked.out / "bag"))
    reasons = summary["rejected_messages"][STATE_1]["reasons"]
    assert reasons.get(BAD_TAG) == 2, reasons
    assert (attacked.store / "agent_1.key").exists()  # a given keystore is the user's: kept


def test_without_keys_malformed_bytes_on_a_topic_nothing_reads_are_rejected(tmp_path):
    """With keys, the recorder stores a control update (read by nothing in the supervisor)
    undecoded, its tag vouching for the bytes. Without keys (--no-auth), decoding is the
    only check: malformed bytes on agent 1's control topic are rejected, not stored."""
    control_1 = "/etoc/agent_1/control"
    out, domain = tmp_path / "run", fresh_domain_id()
    proc = start(PAPER, out, "--duration", str(PLAN_RUN), "--no-auth", domain=domain)
    intruder = Intruder(domain)
    try:
        intruder.publisher(ControlUpdate, control_1)
        wait_mid_run(out, ticks=5, proc=proc)
        for data in MALFORMED:
            intruder.send(ControlUpdate, control_1, data, 1)  # the recorder reads it
        still_running(proc)  # sent mid-run
    finally:
        output = _finish(proc, [intruder])
    assert proc.returncode == EXIT_SUSPECT, output
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["authenticated"] is False
    reasons = summary["rejected_messages"][control_1]["reasons"]
    assert sum(n for r, n in reasons.items() if r.startswith("malformed: ")) == 3, reasons
    assert _counts(summary) == _twin(duration=PLAN_RUN)  # nothing of them stored as agent 1's


def _plan_of(bag) -> bytes:
    with open(mcap_file(bag), "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/etoc/plan"]):
            assert channel.topic == "/etoc/plan"
            return message.data
    raise AssertionError("no plan in the bag")


# Latched before the start: long enough for every node to match them. Discovery
# announcements are best-effort UDP: a node that missed the intruders' answer to its
# first announcement hears of them at their next periodic one, 3 s later (Fast DDS). Two
# suite runs under load had a 20 s run (about 2 s of wall time) end first: agent 2 once,
# the supervisor once, never saw the forged plans.
PLAN_RUN = 60.0


def test_forged_and_replayed_plans_latched_first_do_not_stall_or_steer(tmp_path):
    first = tmp_path / "first"
    earlier = start(PAPER, first, "--duration", "1")
    assert earlier.wait(timeout=240) == 0, earlier.communicate()
    replay = _plan_of(first / "bag")  # a genuine plan, of another run
    plan_json = json.loads(read_bag(first / "bag").messages["/etoc/plan"][0].plan)
    plan_json["agents"][0]["grad"] = "s - 3"  # agent 1's cost moved
    domain = fresh_domain_id()
    forger, replayer = Intruder(domain, "etoc_supervisor"), Intruder(domain, "etoc_replayer")
    forger.publisher(Plan, "/etoc/plan", _latched()).publish(
        Plan(format="etoc-plan/1", plan=json.dumps(plan_json), run_id="forged")
    )
    replayer.publisher(Plan, "/etoc/plan", _latched()).publish(replay)
    out = tmp_path / "run"
    proc = start(PAPER, out, "--duration", str(PLAN_RUN), domain=domain)
    output = _finish(proc, [forger, replayer])
    summary = _suspect_and_equal_to_the_twin(proc, output, out, PLAN_RUN)
    plans = summary["rejected_messages"]["/etoc/plan"]
    assert plans["count"] == 2, plans
    assert len(read_bag(out / "bag").messages["/etoc/plan"]) == 1  # the supervisor's own
    logs = "".join(p.read_text() for p in (out / "logs").glob("agent_*.log"))
    assert logs.count("rejected message 1 on /etoc/plan") == 4, logs  # each agent, once each
    assert logs.count("rejected message 2 on /etoc/plan") == 4, logs


def _latched():
    from etoc_agent.ros.qos import PLAN_QOS

    return PLAN_QOS


FLOOD = 20_000  # forged messages per topic, from one process without keys


def test_a_flood_of_forged_broadcasts_and_acks_loses_nothing_genuine(tmp_path):
    """20 000 forged broadcasts and 20 000 forged acknowledgements of agent 1, each burst
    in under 5 s, mid-run. Agent 2 and the recorder read both topics (--record-acks), and
    their readers keep one queue for all writers: bounded KEEP_ALL readers (qos.py) hold a
    forged sample back instead of pushing a genuine one out. The bag holds every genuine
    broadcast and acknowledgement, lockstep equals the twin, and the bag counts what it
    rejected and how much of that it did not store."""
    out, domain = tmp_path / "run", fresh_domain_id()
    proc = start(PAPER, out, "--duration", str(FLOOD_RUN), "--record-acks", domain=domain)
    intruder = Intruder(domain)
    forged = {
        STATE_1: (
            StateBroadcast,
            state_bytes(
                1, StepOutput(7, 0.07, [0.0], 3.0, 3.0, 0.0, 0.0, True, 10**6, False, 0, 0, 0, 0)
            ),
        ),
        ACK_1: (Ack, serialized(Ack(agent_id=1, tick=10**6, seq=10**6))),
    }
    bursts = {}
    try:
        pubs = {topic: intruder.publisher(cls, topic) for topic, (cls, _) in forged.items()}
        wait_mid_run(out, ticks=5, proc=proc)
        for topic, (_, data) in forged.items():  # agent 2 and the recorder read each
            wait_until(lambda t=topic: pubs[t].get_subscription_count() >= 2, 30, intruder.spin)
            started = time.monotonic()
            for _ in range(FLOOD):
                pubs[topic].publish(data)
            bursts[topic] = time.monotonic() - started
        still_running(proc)  # the run ended before the flood: nothing was tested
    finally:
        output = _finish(proc, [intruder])
    assert all(b < 5.0 for b in bursts.values()), bursts
    # Every genuine broadcast is in the bag:
    summary = _suspect_and_equal_to_the_twin(proc, output, out, FLOOD_RUN)
    rec = read_bag(out / "bag")
    acks = sorted(m.tick for m in rec.messages[ACK_1] if m.agent_id == 1)
    n_ticks = round(FLOOD_RUN / rec.run["h"])
    assert acks == list(range(acks[0], acks[0] + len(acks))) and len(acks) >= n_ticks - 1
    link = next(x for x in summary["links"] if (x["from"], x["to"]) == (1, 2))
    assert link["accounted"] and link["gaps"] == 0 and link["invalid"] > REJECTED_STORED
    stored = [t for t, _ in _rejected(out)]
    for topic in forged:
        seen = summary["rejected_messages"][topic]
        # What the recorder took in of the flood (the forger's own queue drops the rest):
        # more than its store holds, so the bound is met and said.
        assert seen["count"] > REJECTED_STORED and seen["stored"] == REJECTED_STORED, seen
        assert stored.count(topic) == REJECTED_STORED
        assert any(f"{seen['count'] - REJECTED_STORED} not stored" in s
                   for s in summary["suspicions"])  # fmt: skip


def test_a_forged_broadcast_in_realtime_leaves_the_clean_error(tmp_path):
    tuned = ROOT / "scenarios" / "paper_example_tuned.yaml"
    duration = 30.0  # past settling (20.4 s in the twin): realtime then ends near y* too
    twin = run_twin(load_scenario(tuned), duration=duration)
    clean_error = max(abs(twin.final[i]["y"] - twin.y_star) for i in twin.agent_ids)
    out, domain = tmp_path / "run", fresh_domain_id()
    options = ("--clock", "realtime", "--real-time-factor", "2", "--duration", str(duration))
    proc = start(tuned, out, *options, domain=domain)
    intruder = Intruder(domain, "etoc_agent_1")
    try:
        wait_mid_run(out, ticks=2, proc=proc)
        forged = StateBroadcast(agent_id=1, seq=10**9, tick=1, z=3.0, v=0.0)
        intruder.send(StateBroadcast, STATE_1, forged, 2)
    finally:
        output = _finish(proc, [intruder])
    assert proc.returncode == EXIT_SUSPECT, output
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["rejected_messages"][STATE_1]["count"] == 1
    # Realtime is not the twin tick for tick, but it ends within the tolerance the file was
    # tuned for, as a clean run does (the forged z = 3.0 would leave it 2.3 away).
    assert summary["max_abs_error"] < max(10 * clean_error, 1e-3), (summary, clean_error)
    comm = _counts(summary)[1][0]
    assert comm < 3 * twin.comm_counts[1] + 10  # no chatter after the forgery


def test_a_keystore_missing_a_key_refuses_to_start(tmp_path):
    store = tmp_path / "keys"
    assert subprocess.run(["etoc", "keys", str(PAPER), "--out", str(store)]).returncode == 0
    (store / "agent_3.key").unlink()
    out = tmp_path / "run"
    proc = start(PAPER, out, "--keys", str(store))
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2, stdout + stderr
    errors = [line for line in stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "agent_3.key" in errors[0] and "Traceback" not in stderr
    assert not (out / "bag").exists()


def test_no_private_key_reaches_the_bag_the_logs_or_the_parameters(tmp_path):
    out = tmp_path / "run"
    proc = start(PAPER, out, "--duration", "2")
    keys = {}
    wait_until(lambda: (out / "keys" / "roster.json").exists() or proc.poll() is not None, 60)
    for f in (out / "keys").glob("*.key"):
        keys[f.name] = f.read_text().strip()
    stdout, stderr = proc.communicate(timeout=240)
    assert proc.returncode == 0, stdout + stderr
    assert len(keys) == 5 and not (out / "keys").exists()  # this run's keys: gone with it
    everything = (out / "bag").read_bytes() if (out / "bag").is_file() else b""
    everything += b"".join(p.read_bytes() for p in (out / "bag").rglob("*") if p.is_file())
    everything += b"".join(p.read_bytes() for p in (out / "logs").glob("*"))
    everything += (stdout + stderr).encode()
    for name, private in keys.items():
        assert private.encode() not in everything, name
        assert bytes.fromhex(private) not in everything, name
