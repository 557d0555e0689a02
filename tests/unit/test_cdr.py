"""The CDR decoders (rosbags' generated codec, lists for sequences) against rclpy's own
serialization, field by field, and the hand-packed encoders against rclpy's."""

from __future__ import annotations

import importlib
import math
import re
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from etoc_msgs_schema import message_types
from etoc_msgs_schema.cdr import cdr_length, decoder, field_names, fields, message_class
from tests.support.marks import fast_first

SETTINGS = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

_INTS = {
    "byte": None,
    "char": (0, 2**8 - 1),
    "uint8": (0, 2**8 - 1),
    "int8": (-(2**7), 2**7 - 1),
    "uint16": (0, 2**16 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint32": (0, 2**32 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1),
    "int64": (-(2**63), 2**63 - 1),
}
_TEXT = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
    max_size=24,
)


def ros_class(type_name: str) -> type:
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def _integers(lo: int, hi: int) -> st.SearchStrategy[int]:
    # Bias towards the extremes, which are where a wrong struct code shows.
    return st.one_of(st.sampled_from([lo, hi, 0, lo + 1, hi - 1]), st.integers(lo, hi))


def primitive(kind: str) -> st.SearchStrategy:
    if kind == "bool":
        return st.booleans()
    if kind == "float64":
        return st.floats(allow_nan=True, allow_infinity=True)
    if kind == "float32":
        return st.floats(width=32, allow_nan=True, allow_infinity=True)
    if kind == "byte":
        return st.binary(min_size=1, max_size=1)
    return _integers(*_INTS[kind])


def value(ftype: str) -> st.SearchStrategy:
    match = re.fullmatch(r"([^\[]+)(?:\[(<=)?(\d*)\])?", ftype)
    assert match is not None
    base, bound, size = match.groups()
    if size is None:
        if base.startswith("string"):
            return _TEXT
        if "/" in base:
            return message(f"{base.split('/')[0]}/msg/{base.split('/')[1]}")
        return primitive(base)
    if size == "":  # unbounded sequence: empty, short and long ones
        return st.lists(primitive(base), max_size=70)
    if bound:
        return st.lists(primitive(base), max_size=int(size))
    return st.lists(primitive(base), min_size=int(size), max_size=int(size))


def message(type_name: str) -> st.SearchStrategy:
    cls = ros_class(type_name)
    return st.fixed_dictionaries({n: value(t) for n, t in fields(type_name)}).map(
        lambda kw: build(cls, type_name, kw)
    )


def build(cls: type, type_name: str, kw: dict):
    msg = cls()
    for name, v in kw.items():
        setattr(msg, name, v)
    return msg


def same(a, b) -> bool:
    """Exact equality, NaN equal to NaN and -0.0 different from 0.0."""
    if isinstance(a, float) or isinstance(b, float):
        if not (isinstance(a, float) and isinstance(b, float)):
            return False
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b and math.copysign(1, a) == math.copysign(1, b)
    return type(a) is type(b) and a == b


def check(decoded, ros, type_name: str) -> None:
    assert type(decoded) is message_class(type_name)
    assert field_names(type_name) == tuple(ros.get_fields_and_field_types())
    for name, ftype in fields(type_name):
        got, want = getattr(decoded, name), getattr(ros, name)
        where = f"{type_name}.{name}"
        if "[" in ftype:
            assert isinstance(got, list), where
            assert len(got) == len(want), where
            for k, (g, w) in enumerate(zip(got, list(want), strict=True)):
                w = w.item() if hasattr(w, "item") else w  # numpy scalars of fixed arrays
                assert same(g, w), f"{where}[{k}]: {g!r} != {w!r}"
        elif "/" in ftype:
            sub = ftype.split("/")
            check(got, want, f"{sub[0]}/msg/{sub[1]}")
        else:
            assert same(got, want), f"{where}: {got!r} != {want!r}"


@pytest.mark.parametrize("type_name", message_types())
def test_decode_matches_rclpy(type_name: str) -> None:
    decode = decoder(type_name)
    cls = ros_class(type_name)

    @SETTINGS
    @given(message(type_name))
    def run(msg) -> None:
        data = serialize_message(msg)
        ros = deserialize_message(data, cls)
        check(decode(data), ros, type_name)
        check(decode(data), msg, type_name)  # and the message as it was built

    run()


@pytest.mark.parametrize("type_name", message_types())
def test_default_message(type_name: str) -> None:
    cls = ros_class(type_name)
    check(decoder(type_name)(serialize_message(cls())), cls(), type_name)


@pytest.mark.parametrize(
    "type_name", ["sensor_msgs/msg/Imu", "std_msgs/msg/Header", "geometry_msgs/msg/PoseStamped"]
)
def test_other_packages(type_name: str) -> None:
    """Fixed-size arrays, float32 and strings at odd offsets, from installed packages."""
    cls = ros_class(type_name)

    @settings(SETTINGS, max_examples=20)
    @given(message(type_name))
    def run(msg) -> None:
        data = serialize_message(msg)
        check(decoder(type_name)(data), deserialize_message(data, cls), type_name)

    run()


def test_alignment_after_sequences() -> None:
    """8-byte fields and counts after sequences of every parity of length."""
    from etoc_msgs.msg import Telemetry

    decode = decoder("etoc_msgs/msg/Telemetry")
    for n in range(4):
        for m in range(4):
            msg = Telemetry(
                agent_id=2**32 - 1,
                tick=Telemetry.WAITING,
                x=[float(k) + 0.5 for k in range(n)],
                y=-1.5,
                link_from=list(range(m)),
                link_received=list(range(n)),
                link_gaps=[2**64 - 1] * m,
                waiting_for=[7] * n,
            )
            data = serialize_message(msg)
            check(decode(data), deserialize_message(data, Telemetry), "etoc_msgs/msg/Telemetry")


def test_result_objects() -> None:
    from builtin_interfaces.msg import Time
    from etoc_msgs.msg import Tick

    data = serialize_message(
        Tick(tick=5, stamp=Time(sec=1, nanosec=2), agent_ids=[1, 2], latest_seq=[3, 4])
    )
    tick = decoder("etoc_msgs/msg/Tick")(data)
    assert (tick.tick, tick.stamp.sec, tick.stamp.nanosec) == (5, 1, 2)
    assert dict(zip(tick.agent_ids, tick.latest_seq, strict=True)) == {1: 3, 2: 4}
    assert tick == decoder("etoc_msgs/Tick")(data)  # short type name, same cached decoder
    assert decoder("etoc_msgs/msg/Tick") is decoder("etoc_msgs/Tick")
    assert "agent_ids=[1, 2]" in repr(tick)
    cls = message_class("etoc_msgs/msg/Tick")
    stamp = message_class("builtin_interfaces/msg/Time")(sec=1, nanosec=2)
    assert tick == cls(
        tick=5,
        stamp=stamp,
        agent_ids=[1, 2],
        latest_seq=[3, 4],
        stop=False,
        start_unix=0.0,
        real_time_factor=0.0,
        mac_to=[],
        mac=[],
    )


@pytest.mark.parametrize("head", [b"\x00\x00", b"\x00\x02", b"\x00\x03", b"\x00\x07", b"\x01\x00"])
def test_rejects_other_encapsulations(head: bytes) -> None:
    from etoc_msgs.msg import Telemetry

    data = serialize_message(Telemetry())
    assert data[:2] == b"\x00\x01"
    with pytest.raises(ValueError, match="not plain little-endian CDR"):
        decoder("etoc_msgs/msg/Telemetry")(head + data[2:])


def test_rejects_short_data() -> None:
    from etoc_msgs.msg import RunStatus, Telemetry

    data = serialize_message(Telemetry(x=[1.0, 2.0]))
    decode = decoder("etoc_msgs/msg/Telemetry")
    for cut in (0, 1, 3, 4, 20, 50, len(data) - 40):
        with pytest.raises(ValueError):
            decode(data[:cut])
    with pytest.raises(ValueError):
        decoder("etoc_msgs/msg/RunStatus")(serialize_message(RunStatus(detail="abc\u00e9"))[:-3])


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        decoder("etoc_msgs/msg/NoSuchMessage")
    with pytest.raises(ValueError):
        decoder("Telemetry")
    assert struct.calcsize("<d") == 8


def test_the_hand_packed_ack_is_what_rclpy_serializes():
    from etoc_msgs.msg import Ack
    from rclpy.serialization import serialize_message

    from etoc_msgs_schema.encode import ack_bytes, ack_tick

    cases = [(1, 0, 1, 0, [], b""), (2**32 - 1, 2**40, 2**63, 3, [0, 5], bytes(range(32)))]
    cases += [(7, -1, 0, 2**32 - 1, [9], b"\xff" * 16), (4, 8, 15, 1, [], b"")]
    for agent_id, tick, seq, inc, mac_to, mac in cases:
        data = ack_bytes(agent_id, tick, seq, inc, mac_to, mac)
        ros = serialize_message(
            Ack(agent_id=agent_id, tick=tick, seq=seq, incarnation=inc, mac_to=mac_to, mac=mac)
        )
        # Bytes 8..11 pad agent_id to the int64: ours are zero, Fast DDS's not always.
        assert data[8:12] == bytes(4) and len(data) == len(ros)
        assert data[:8] + data[12:] == ros[:8] + ros[12:]
        assert ack_tick(data) == tick
        back = decoder("etoc_msgs/msg/Ack")(data)
        assert (back.agent_id, back.seq, list(back.mac_to), bytes(back.mac)) == (
            agent_id,
            seq,
            mac_to,
            mac,
        )


def test_the_hand_packed_clock_is_what_rclpy_serializes():
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    from etoc_msgs_schema.encode import clock_bytes

    for t in (0.0, 0.001, 1.5, 12345.999999999, 2.0**31 - 1):
        ns = round(t * 1e9)
        want = Clock(clock=Time(sec=ns // 10**9, nanosec=ns % 10**9))
        assert clock_bytes(t) == serialize_message(want)


def _tagged(body_bytes: bytes, mac_to: list[int], mac: bytes) -> bytes:
    from etoc_msgs_schema.encode import with_macs

    return with_macs(body_bytes[:-8], mac_to, mac)


@pytest.mark.parametrize("mac_to", [[], [0], [0, 3, 9]])
def test_the_fast_readers_agree_with_rosbags(mac_to: list[int]) -> None:
    """read_ack / read_state (the agents' per-tick path) against the generated decoder, on
    the same bytes, and both refuse every truncation and a foreign header alike."""
    from etoc_msgs_schema.encode import ack_bytes, read_ack, read_state, state_bytes

    mac = bytes(range(16)) * len(mac_to)
    ack = ack_bytes(2**32 - 1, -5, 2**63 + 1, 7, mac_to, mac)
    state = _tagged(state_bytes(3, 2**40, 12, 1.25, -0.5, 1e300, 4), mac_to, mac)
    want = decoder("etoc_msgs/msg/Ack")(ack)
    got = read_ack(ack)
    assert (got.agent_id, got.tick, got.seq, got.incarnation, got.mac_to) == (
        want.agent_id,
        want.tick,
        want.seq,
        want.incarnation,
        want.mac_to,
    )
    want = decoder("etoc_msgs/msg/StateBroadcast")(state)
    got = read_state(state)
    assert got.stamp_ns == want.stamp.sec * 10**9 + want.stamp.nanosec == 1_250_000_000
    for name in ("agent_id", "seq", "tick", "z", "v", "incarnation", "mac_to"):
        assert getattr(got, name) == getattr(want, name), name
    for data, read, name in ((ack, read_ack, "Ack"), (state, read_state, "StateBroadcast")):
        for cut in range(len(data)):
            with pytest.raises(ValueError):
                decoder(f"etoc_msgs/msg/{name}")(data[:cut])
            with pytest.raises(ValueError, match=name):
                read(data[:cut])
        with pytest.raises(ValueError, match="not plain little-endian CDR"):
            read(b"\x00\x00" + data[2:])


@pytest.mark.parametrize("mac_to", [[], [0], [0, 3, 9]])
@pytest.mark.parametrize("n", [0, 1, 5])
def test_the_tick_and_plan_readers_agree_with_rosbags(mac_to: list[int], n: int) -> None:
    """read_tick / read_plan (an agent's only other inputs: no rosbags in its process)
    against the generated decoder on rclpy's own bytes; truncations refused alike."""
    from etoc_msgs.msg import Plan, Tick
    from rclpy.serialization import serialize_message

    from etoc_msgs_schema.encode import read_plan, read_tick

    mac = list(range(16)) * len(mac_to)
    tick = Tick(
        tick=2**40 + 3, agent_ids=list(range(1, n + 1)), latest_seq=[2**63 + k for k in range(n)]
    )
    tick.stamp.sec, tick.stamp.nanosec = 12, 5
    tick.stop, tick.start_unix, tick.real_time_factor = n % 2 == 1, 1.7e9 + 0.25, 2.0
    tick.mac_to, tick.mac = mac_to, mac
    plan = Plan(
        format="etoc-plan/1",
        plan='{"a": "é' + "x" * n + '"}',
        run_id="r" * n,
        mac_to=mac_to,
        mac=mac,
    )
    for msg, read, name in ((tick, read_tick, "Tick"), (plan, read_plan, "Plan")):
        data = serialize_message(msg)
        want, got = decoder(f"etoc_msgs/msg/{name}")(data), read(data)
        for field in got._fields:
            if field == "stamp_ns":
                assert got.stamp_ns == want.stamp.sec * 10**9 + want.stamp.nanosec
            else:
                assert getattr(got, field) == getattr(want, field), field
        for cut in range(len(data)):
            with pytest.raises(ValueError, match=name):
                read(data[:cut])


@pytest.mark.parametrize("order", [0, 1, 2, 3, 4, 7])
def test_the_hand_packed_control_update_is_what_rclpy_serializes(order: int) -> None:
    """control_bytes against rclpy's serializer for every plant order the agents use (and
    an empty x): the doubles after x's length align to 8 whatever its parity."""
    from builtin_interfaces.msg import Time
    from etoc_msgs.msg import ControlUpdate
    from rclpy.serialization import serialize_message

    from etoc_msgs_schema.encode import control_bytes

    x = [(-1.5) ** k * 1e-3 * (k + 1) for k in range(order)]
    for agent_id, seq, tick, t, inc in [(1, 1, 0, 0.0, 0), (2**32 - 1, 2**63, 2**40, 12.34, 9)]:
        data = control_bytes(agent_id, seq, tick, t, -0.25 * order, x, 3.5, inc)
        ns = round(t * 1e9)
        want = ControlUpdate(
            agent_id=agent_id,
            seq=seq,
            tick=tick,
            stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9),
            u=-0.25 * order,
            x=x,
            z=3.5,
            incarnation=inc,
        )
        ros = serialize_message(want)
        # Bytes 8..11 pad agent_id to the uint64, 48..51 x's length to its doubles: ours
        # are zero, Fast DDS's whatever its buffer held.
        assert data[8:12] == data[48:52] == bytes(4) and len(data) == len(ros)
        assert data[:8] + data[12:48] + data[52:] == ros[:8] + ros[12:48] + ros[52:]
        back = decoder("etoc_msgs/msg/ControlUpdate")(data)
        assert (back.agent_id, back.seq, back.tick, back.u, list(back.x)) == (
            agent_id,
            seq,
            tick,
            -0.25 * order,
            x,
        )
        assert (back.z, back.incarnation, back.stamp.sec, back.stamp.nanosec) == (
            3.5,
            inc,
            ns // 10**9,
            ns % 10**9,
        )


# A ROS string is a C string of UTF-8: any character but NUL (and lone surrogates).
ROS_CHARS = st.characters(exclude_characters="\x00", exclude_categories=("Cs",))


@settings(max_examples=60, deadline=None)
@given(
    statuses=st.lists(
        st.tuples(
            st.integers(0, 3),
            st.text(ROS_CHARS, max_size=12),
            st.text(ROS_CHARS, max_size=30),
            st.text(ROS_CHARS, max_size=5),
            st.lists(
                st.tuples(st.text(ROS_CHARS, max_size=9), st.text(ROS_CHARS, max_size=14)),
                max_size=6,
            ),
        ),
        max_size=8,
    ),
    stamp_ns=st.integers(0, 2**31 * 10**9 - 1),
    frame_id=st.text(ROS_CHARS, max_size=4),
)
def test_the_hand_packed_diagnostic_array_is_what_rclpy_serializes(statuses, stamp_ns, frame_id):
    """Every string length and alignment: names, values and levels of any size, non-ASCII.
    rclpy reads the bytes back as the same message, and they are as long as its own (its
    pad bytes hold whatever Fast DDS's buffer held, so they are not compared)."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from std_msgs.msg import Header

    from etoc_msgs_schema.diagnostics import diagnostics_bytes

    stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    msg = DiagnosticArray(
        header=Header(stamp=stamp, frame_id=frame_id),
        status=[
            DiagnosticStatus(
                level=bytes([level]), name=name, message=message, hardware_id=hardware,
                values=[KeyValue(key=k, value=v) for k, v in values],
            )
            for level, name, message, hardware, values in statuses
        ],
    )  # fmt: skip
    packed = diagnostics_bytes(stamp_ns, statuses, frame_id)
    assert deserialize_message(packed, DiagnosticArray) == msg
    assert len(packed) == len(serialize_message(msg))


@pytest.mark.parametrize("order", fast_first([3, 0, 1, 4]))
@pytest.mark.parametrize("sensed", [False, True])
def test_the_hand_packed_trajectory_is_what_rclpy_reads(order: int, sensed: bool) -> None:
    """trajectory_bytes against rclpy's own deserializer: every column's
    alignment after bools, float32s and doubles, for 0, 1, 7 and 100 rows."""
    from array import array

    from etoc_msgs.msg import Trajectory

    from etoc_msgs_schema.trajectory import TRAJECTORY_COLUMNS, read_batch, trajectory_bytes

    for n in (0, 1, 7, 100):
        k = list(range(5, 5 + n))
        cols = {
            "tick": array("q", k),
            "clock_seen": array("d", [0.01 * (t + 1) + 1e-4 for t in k]),
            "latest_seq": array("Q", [2**63 + t for t in k]),
            "x": array("d", [(-1.5) ** j for j in range(order * n)]),
            "comm_fired": bytes([t % 3 == 0 for t in k]),
            "control_fired": bytes([t % 2 == 0 for t in k]),
            "comm_events": array("Q", k),
            "control_events": array("Q", [2 * t for t in k]),
        }
        for name in ("y", "z", "v", "u", "comm_error", "comm_threshold", "control_error",
                     "control_threshold", "compute_seconds"):  # fmt: skip
            cols[name] = array("d", [0.5 ** (t % 40) * (len(name) - 7) for t in k])
        for name, code in (("sample_age", "f"), ("residual", "f"), ("samples", "I"),
                           ("residual_over", "I")):  # fmt: skip
            cols[name] = array(code, [t % 7 for t in k] if sensed else [])
        data = trajectory_bytes(
            2**32 - 1, order, 12.5, [cols[c] for c, _ in TRAJECTORY_COLUMNS], 4242, 3.25, 7
        )
        want = Trajectory(
            agent_id=2**32 - 1, n_x=order, clock_now=12.5, process_id=4242,
            process_cpu_s=3.25, incarnation=7,
            **{c: list(map(bool, cols[c])) if code == "?" else cols[c]
               for c, code in TRAJECTORY_COLUMNS},
        )  # fmt: skip
        assert deserialize_message(data, Trajectory) == want, n
        # rclpy's serializer returns its size estimate (slack after the message): only
        # the message's own bytes are compared, through its deserializer above.
        assert data[-8:] == bytes(8) and cdr_length("etoc_msgs/msg/Trajectory", data) == len(data)
        back = decoder("etoc_msgs/msg/Trajectory")(data)
        assert back.tick == k and list(back.x) == list(cols["x"]) and back.incarnation == 7
        fast = read_batch(data)  # the supervisor's reader: the same values, as arrays
        for name in ("agent_id", "n_x", "clock_now", "process_id", "process_cpu_s",
                     "incarnation", "tick", "clock_seen", "latest_seq", "samples",
                     "residual", "residual_over"):  # fmt: skip
            got, want_value = getattr(fast, name), getattr(back, name)
            assert (list(got) if isinstance(want_value, list) else got) == want_value, name
        for cut in range(len(data) - 8):  # cut anywhere before the tags: one clear error
            with pytest.raises(ValueError, match="Trajectory"):
                read_batch(data[:cut])
