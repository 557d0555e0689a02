"""The keystore and the link tags: who can make a tag, what a check refuses, bad key files."""

from __future__ import annotations

import json
import os
import struct

import pytest

from etoc_agent.cli.main import main
from etoc_agent.runtime.keys import link_keys, load_keystore, make_keystore
from etoc_agent.runtime.tags import LinkKeys
from etoc_plant_sim.errors import EtocError

ALL = [0, 1, 2, 3]
TOPIC = "/etoc/agent_1/state"
BODY = b"\x00\x01\x00\x00" + struct.pack("<IQQ", 1, 2, 3)  # 4-aligned, as every message is
UNSEALED = BODY + struct.pack("<II", 0, 0)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return make_keystore("demo", [1, 2, 3], tmp_path_factory.mktemp("ks") / "keys")


def _keys(store, me, run_id="run-a"):
    return link_keys(load_keystore(store, [me], ALL), [me], run_id)


def _mac_to(sealed: bytes, n: int) -> list[int]:
    end = len(sealed) - 16 * n - 4 - 4 * n
    return list(struct.unpack_from(f"<{n}I", sealed, end))


def test_a_tag_checks_for_each_receiver_and_for_no_one_else(store):
    sealed = _keys(store, 1).seal(1, TOPIC, UNSEALED, [2, 0])
    assert _mac_to(sealed, 2) == [2, 0]
    assert _keys(store, 2).check(TOPIC, sealed, 1, [2, 0]) is None
    assert _keys(store, 0).check(TOPIC, sealed, 1, [2, 0]) is None
    assert "no tag for agent 3" in _keys(store, 3).check(TOPIC, sealed, 1, [2, 0])


def test_a_changed_byte_topic_run_or_sender_fails(store):
    sealed = _keys(store, 1).seal(1, TOPIC, UNSEALED, [2])
    bad = "bad tag"
    flipped = bytearray(sealed)
    flipped[12] ^= 1
    assert bad in _keys(store, 2).check(TOPIC, bytes(flipped), 1, [2])
    assert bad in _keys(store, 2).check("/etoc/agent_3/state", sealed, 1, [2])
    assert bad in _keys(store, 2, "run-b").check(TOPIC, sealed, 1, [2])
    assert bad in _keys(store, 2).check(TOPIC, sealed, 3, [2])  # agent 3 did not send it
    assert _keys(store, 2).check(TOPIC, UNSEALED, 1, []) == "no tag"
    assert _keys(store, 2).check(TOPIC, sealed[:-3], 1, [2]) == "malformed tags"


def test_a_host_cannot_tag_for_an_agent_it_does_not_host(store, tmp_path):
    """Agent 3's key used to tag 'agent 1 -> 2' makes a tag agent 2 refuses."""
    mine = load_keystore(store, [3], ALL)
    forged = link_keys(type(mine)(mine.path, mine.public, {1: mine.private[3]}), [1], "run-a")
    sealed = forged.seal(1, TOPIC, UNSEALED, [2])
    assert "bad tag" in _keys(store, 2).check(TOPIC, sealed, 1, [2])


def test_private_keys_are_0600_and_the_roster_public(store):
    assert (os.stat(store / "agent_1.key").st_mode & 0o777) == 0o600
    assert (os.stat(store / "supervisor.key").st_mode & 0o777) == 0o600
    roster = json.loads((store / "roster.json").read_text())
    assert sorted(roster["keys"]) == ["0", "1", "2", "3"]
    private = (store / "agent_1.key").read_text().strip()
    assert private not in (store / "roster.json").read_text()


def _copy(store, tmp_path):
    dst = tmp_path / "copy"
    dst.mkdir()
    for f in store.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
        os.chmod(dst / f.name, os.stat(f).st_mode & 0o777)
    return dst


@pytest.mark.parametrize(
    ("spoil", "message"),
    [
        (lambda d: (d / "agent_2.key").unlink(), "cannot read the private key of agent 2"),
        (lambda d: os.chmod(d / "agent_2.key", 0o644), "readable by others"),
        (lambda d: (d / "agent_2.key").write_text("zz\n"), "not an X25519 private key"),
        (
            lambda d: (d / "agent_2.key").write_text((d / "agent_3.key").read_text()),
            "does not match the roster's key for agent 2",
        ),
        (lambda d: (d / "roster.json").unlink(), "cannot read the roster"),
        (lambda d: (d / "roster.json").write_text("{}"), "not an etoc roster"),
    ],
)
def test_a_bad_keystore_is_one_line_naming_the_file(store, tmp_path, spoil, message):
    bad = _copy(store, tmp_path)
    spoil(bad)
    with pytest.raises(EtocError, match=message):
        load_keystore(bad, [2], ALL)


def test_etoc_keys_makes_and_checks_a_keystore(tmp_path, capsys, root):
    scenario = root / "scenarios" / "paper_example.yaml"
    out = tmp_path / "ks"
    assert main(["keys", str(scenario), "--out", str(out)]) == 0
    assert main(["keys", str(scenario), "--check", str(out)]) == 0
    assert main(["keys", str(scenario), "--out", str(out)]) == 2  # never overwritten
    (out / "agent_4.key").unlink()
    capsys.readouterr()
    assert main(["keys", str(scenario), "--check", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "agent_4.key" in err and "agent 4" in err


def test_a_run_id_is_required_with_a_keystore(store):
    with pytest.raises(EtocError, match="run_id: required"):
        link_keys(load_keystore(store, [1], ALL), [1], "")


def test_a_link_file_tags_as_the_keystore_does_and_holds_only_its_links(store, tmp_path):
    """``etoc keys --links``: agent 1's process file checks against keys the receivers
    derive themselves; it holds no link agent 1 is not on, and bad files are refused."""
    from etoc_agent.runtime.tags import read_link_file

    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "agents: [{id: 1}, {id: 2}, {id: 3}]\ngraph: {edges: ['1 -> 2', [2, 3, 0.5]]}\n"
    )
    args = ["keys", str(scenario), "--links", str(tmp_path / "links"), "--keystore", str(store)]
    assert main([*args, "--run-id", "run-a", "--group", "1", "--group", "2,3"]) == 0
    path = tmp_path / "links" / "1.links"
    assert os.stat(path).st_mode & 0o777 == 0o600
    ones = read_link_file(path, [1], "run-a")
    sealed = ones.seal(1, TOPIC, UNSEALED, [2, 0])
    assert _keys(store, 2).check(TOPIC, sealed, 1, [2, 0]) is None
    assert _keys(store, 0).check(TOPIC, sealed, 1, [2, 0]) is None
    assert "no such link" in ones.check(
        TOPIC, _keys(store, 3).seal(3, TOPIC, UNSEALED, [1]), 3, [1]
    )
    with pytest.raises(EtocError, match="no link key 1 -> 3"):
        ones.seal(1, TOPIC, UNSEALED, [3])
    with pytest.raises(EtocError, match="not this run's"):
        read_link_file(path, [1], "run-b")
    with pytest.raises(EtocError, match="no keys for agent 2"):
        read_link_file(path, [1, 2], "run-a")
    os.chmod(path, 0o644)
    with pytest.raises(EtocError, match="readable by others"):
        read_link_file(path, [1], "run-a")
    path.write_text("{")
    os.chmod(path, 0o600)
    with pytest.raises(EtocError, match="not an etoc link-key file"):
        read_link_file(path, [1], "run-a")


def test_a_sealed_message_object_ends_where_its_cdr_ends():
    """serialize_message can return bytes past a message's CDR end (rmw_fastrtps's size
    estimate: uninitialised memory). A Telemetry with empty uint64[] link fields is such a
    message: sealed, its tags must decode as its mac_to, and the junk be gone."""
    from etoc_msgs.msg import Telemetry
    from rclpy.serialization import serialize_message

    from etoc_agent.ros.auth import Auth, unsealed
    from etoc_msgs_schema import cdr

    msg = Telemetry(agent_id=3, link_from=[1], link_received=[5], link_gaps=[0])
    msg.link_invalid, msg.link_injected, msg.link_last_seq = [0], [0], [5]
    exact = unsealed(msg)
    assert len(serialize_message(msg)) >= len(exact)
    assert exact.endswith(bytes(8)) and len(msg.mac) == 0
    table = {(3, 0): b"k" * 32}
    sealed = Auth(LinkKeys(table, [3], "run-a")).seal(3, "/t", msg, [0])
    decoded = cdr.decoder("etoc_msgs/msg/Telemetry")(sealed)
    assert decoded.mac_to == [0] and len(decoded.mac) == 16 and decoded.agent_id == 3
    assert LinkKeys(table, [0], "run-a").check("/t", sealed, 3, decoded.mac_to) is None
    assert len(sealed) == len(exact) - 8 + 4 + 4 + 4 + 16


def test_every_message_a_node_serializes_passes_a_strict_reader():
    """What a run without keys publishes and what the recorder writes must be the message
    and nothing after it: rosbags' ``deserialize_cdr`` refuses trailing bytes (a Telemetry
    with empty uint64[] fields failed it before ``serialized`` and ``unsealed`` cut them)."""
    import etoc_msgs.msg as msgs
    from rclpy.serialization import serialize_message
    from rosbags.serde import SerdeError

    from etoc_agent.ros.auth import Auth, serialized, type_name
    from etoc_msgs_schema import cdr, message_types

    store = cdr._store(jazzy=True)  # the Jazzy typestore with the etoc types on it
    trailing = []
    for name in message_types():
        cls = getattr(msgs, name.rsplit("/", 1)[1])
        store.deserialize_cdr(serialized(cls()), type_name(cls))
        if hasattr(cls(), "mac_to"):  # the messages nodes tag
            store.deserialize_cdr(Auth(None).seal(1, "/t", cls(), []), type_name(cls))
        try:
            store.deserialize_cdr(serialize_message(cls()), type_name(cls))
        except SerdeError:
            trailing.append(name)
    assert "etoc_msgs/msg/Telemetry" in trailing  # the case this guards against still exists


def test_the_tag_is_checked_from_the_tail_before_anything_is_decoded():
    """``check_raw`` reads mac_to from the message's end: a sealed message passes, one
    forged, cut, foreign or tagged for others fails, each with its reason."""
    from etoc_msgs.msg import StateBroadcast

    from etoc_agent.ros.auth import Auth
    from etoc_agent.runtime.tags import tail_receivers

    table = {(1, 2): b"a" * 32, (1, 0): b"b" * 32}
    sender, receiver = Auth(LinkKeys(table, [1], "run-a")), LinkKeys(table, [0], "run-a")
    sealed = sender.seal(1, "/s", StateBroadcast(agent_id=1, seq=7, z=0.5), [2, 0])
    assert tail_receivers(sealed) == [2, 0]
    check = Auth(receiver).check_raw
    assert check("/s", sealed, 1) is None
    assert check("/s", sealed, 1, receiver=2) is None  # another receiver's tag, checked
    flipped = sealed[:10] + bytes([sealed[10] ^ 1]) + sealed[11:]
    assert check("/s", flipped, 1).startswith("bad tag")
    assert check("/other", sealed, 1).startswith("bad tag")  # the topic is signed too
    unsealed_bytes = Auth(None).seal(1, "/s", StateBroadcast(agent_id=1), [])
    assert tail_receivers(unsealed_bytes) == [] and check("/s", unsealed_bytes, 1) == "no tag"
    for junk in (b"\x00\x01\x00\x00\x01", b"\x00\x01\x00\x00" + bytes(52) + b"\xff" * 8):
        assert check("/s", junk, 1).startswith("malformed: no mac_to"), junk
    assert check("/s", b"\x00\x07\x00\x00" + bytes(60), 1).startswith("malformed: not plain")
    assert Auth(None).check_raw("/s", b"", 1) is None  # a run without keys checks nothing


def test_every_reader_queue_fits_the_dds_profile():
    """Fast DDS refuses a reader whose KEEP_LAST depth exceeds the profile's
    max_samples_per_instance; every KEEP_ALL reader is bounded by it, and the writers of
    what a flood delays hold more than a full reader."""
    import xml.etree.ElementTree as ET

    from rclpy.qos import QoSHistoryPolicy

    from etoc_agent.ros import qos

    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(qos.DDS_PROFILE).getroot()
    reader = root.find("d:profiles/d:data_reader", ns)
    assert reader is not None and reader.get("is_default_profile") == "true"
    limits = reader.find("d:topic/d:resourceLimitsQos", ns)
    per_instance = int(limits.find("d:max_samples_per_instance", ns).text)
    assert int(limits.find("d:max_samples", ns).text) >= per_instance
    profiles = [v for v in vars(qos).values() if isinstance(v, type(qos.EVENT_QOS))]
    # Every profile but the deep writers' (state, control, acks) may be a reader's.
    readers = [p for p in profiles if p is not qos.STATE_QOS]
    keep_last = [p.depth for p in readers if p.history == QoSHistoryPolicy.KEEP_LAST]
    assert max(keep_last) <= per_instance
    assert qos.READER_QOS.history == QoSHistoryPolicy.KEEP_ALL
    assert qos.STATE_QOS.depth > per_instance and qos.ACK_QOS is qos.STATE_QOS
