"""The wire format of the messages the nodes build (and read) by the byte, the one place.

Four messages go out so often that an rclpy message object and its serialisation were a
visible share of the sender's time (py-spy, bench/): the lockstep acknowledgement
(``Ack``, one per agent and tick; 47 vs 38 us per publish), the state broadcast (whose
bytes are tagged before publishing, and ``serialize_message`` cost 18 us a message
here), the control update (on 93 % of the paper example's ticks, 124 us a send with a
message object, the largest share of an agent's lockstep tick) and ``/clock`` (one per
batch). They are packed here with one precompiled
:class:`struct.Struct` each, in the wire format :mod:`etoc_msgs_schema.cdr` reads
(plain little-endian CDR, alignment counted from the end of the 4-byte header); tests
compare them byte for byte with ``rclpy.serialization.serialize_message``. The
authentication tail (``mac_to``, ``mac``) is appended by :func:`with_macs`, over a body
the MAC covers whole.

The two messages an agent takes in on every tick, ``Ack`` and ``StateBroadcast``, are
also read here (:func:`read_ack`, :func:`read_state`) with the same structs: rosbags'
generated decoder (:mod:`etoc_msgs_schema.cdr`, which everything else uses) took 2.6 us
an ``Ack`` against 0.3 us for this, and py-spy put the decoding at more than half of the
agent's CPU added since issue 11 in the N = 4 lockstep run. ``Tick`` and ``Plan``
are read here too (:func:`read_tick`, :func:`read_plan`), so that an agent process never
imports rosbags (4.7 MiB of its resident memory). Tests compare every reader with rosbags'
decoder on the same bytes, malformed ones included.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import NamedTuple

__all__ = [
    "CDR_LE_HEADER",
    "AckFields",
    "PlanFields",
    "StateFields",
    "TickFields",
    "ack_body",
    "ack_bytes",
    "ack_tick",
    "clock_bytes",
    "control_bytes",
    "read_ack",
    "read_plan",
    "read_state",
    "read_tick",
    "state_bytes",
    "with_macs",
]

#: Encapsulation header of plain little-endian CDR (identifier 00 01, options 00 00).
CDR_LE_HEADER = b"\x00\x01\x00\x00"
_HEAD = len(CDR_LE_HEADER)  # alignment counts from here

# Ack: uint32 agent_id, 4 bytes of padding, int64 tick, uint64 seq, uint32 incarnation.
_ACK = struct.Struct("<I4xqQI")
_ACK_UNTAGGED = struct.Struct("<4sI4xqQIII").pack  # header, fields, empty mac_to and mac
_ACK_TICK = struct.Struct("<q")
_ACK_TICK_AT = _HEAD + 8  # after agent_id and its padding
# rosgraph_msgs/Clock: builtin_interfaces/Time clock (int32 sec, uint32 nanosec).
_CLOCK = struct.Struct("<iI")
# StateBroadcast: agent_id, padding, seq, tick, stamp (sec, nanosec), z, v, incarnation.
_STATE = struct.Struct("<I4xQQiIddI")
# ControlUpdate up to x's elements: agent_id, padding, seq, tick, stamp, u, len(x), padding
# (the doubles align to 8); then x, z and incarnation (_CONTROL_TAIL, by len(x)).
_CONTROL_HEAD = struct.Struct("<I4xQQiIdI4x")
_CONTROL_TAIL: dict[int, struct.Struct] = {}
_EMPTY_MACS = struct.pack("<II", 0, 0)  # mac_to and mac with no elements
_COUNT = struct.Struct("<I")
_ENCAPSULATION = CDR_LE_HEADER[:2]
_IDS: dict[int, struct.Struct] = {}  # n -> the struct of a mac_to of n ids, made once


def ack_body(agent_id: int, tick: int, seq: int, incarnation: int = 0) -> bytes:
    """An ``Ack`` up to (not including) ``mac_to``: the bytes its MAC covers."""
    return CDR_LE_HEADER + _ACK.pack(agent_id, tick, seq, incarnation)


def with_macs(body: bytes, mac_to: Sequence[int] = (), mac: bytes = b"") -> bytes:
    """``body`` with the trailing ``uint32[] mac_to`` and ``uint8[] mac`` fields."""
    pad = b"\x00" * (-(len(body) - _HEAD) % 4)
    if not mac_to and not mac:
        return body + pad + _EMPTY_MACS
    head = struct.pack(f"<I{len(mac_to)}I", len(mac_to), *mac_to)
    out = body + pad + head
    return out + struct.pack("<I", len(mac)) + bytes(mac)


def ack_bytes(
    agent_id: int,
    tick: int,
    seq: int,
    incarnation: int = 0,
    mac_to: Sequence[int] = (),
    mac: bytes = b"",
) -> bytes:
    """The serialized ``Ack`` (no MACs unless given)."""
    if not mac_to and not mac:  # the per-tick case: one pack, tail included
        return _ACK_UNTAGGED(CDR_LE_HEADER, agent_id, tick, seq, incarnation, 0, 0)
    return with_macs(ack_body(agent_id, tick, seq, incarnation), mac_to, mac)


def state_bytes(
    agent_id: int, seq: int, tick: int, t: float, z: float, v: float, incarnation: int = 0
) -> bytes:
    """The serialized ``StateBroadcast`` at simulated time ``t`` (no MACs)."""
    ns = round(t * 1e9)
    body = _STATE.pack(agent_id, seq, tick, ns // 10**9, ns % 10**9, z, v, incarnation)
    return CDR_LE_HEADER + body + _EMPTY_MACS


def control_bytes(
    agent_id: int,
    seq: int,
    tick: int,
    t: float,
    u: float,
    x: Sequence[float],
    z: float,
    incarnation: int = 0,
) -> bytes:
    """The serialized ``ControlUpdate`` of a control event at simulated time ``t`` (no MACs)."""
    ns = round(t * 1e9)
    n = len(x)
    tail = _CONTROL_TAIL.get(n)
    if tail is None:
        tail = _CONTROL_TAIL[n] = struct.Struct(f"<{n}ddI")
    head = _CONTROL_HEAD.pack(agent_id, seq, tick, ns // 10**9, ns % 10**9, u, n)
    return CDR_LE_HEADER + head + tail.pack(*x, z, incarnation) + _EMPTY_MACS


def ack_tick(data: bytes) -> int:
    """The ``tick`` field of a serialized ``Ack``, read without decoding the rest."""
    return _ACK_TICK.unpack_from(data, _ACK_TICK_AT)[0]


def clock_bytes(t: float) -> bytes:
    """The serialized ``rosgraph_msgs/Clock`` at ``t`` seconds (``t >= 0``)."""
    ns = round(t * 1e9)
    return CDR_LE_HEADER + _CLOCK.pack(ns // 10**9, ns % 10**9)


class AckFields(NamedTuple):
    """A decoded ``Ack``: its fields by name, as the protocol and the tag check read them."""

    agent_id: int
    tick: int
    seq: int
    incarnation: int
    mac_to: list[int]


class StateFields(NamedTuple):
    """A decoded ``StateBroadcast`` (``stamp`` as whole nanoseconds of simulated time)."""

    agent_id: int
    seq: int
    tick: int
    stamp_ns: int
    z: float
    v: float
    incarnation: int
    mac_to: list[int]


def _mac_to(data: bytes, at: int, name: str) -> list[int]:
    """The ``mac_to`` field starting at ``at``, checking that ``mac`` ends within ``data``."""
    size = len(data)
    if size < at + 8:
        raise ValueError(f"{name}: truncated or malformed CDR data: {size} bytes")
    n = _COUNT.unpack_from(data, at)[0]
    after = at + 4 + 4 * n
    if size < after + 4:
        raise ValueError(f"{name}: truncated or malformed CDR data: mac_to of {n} elements")
    if size < after + 4 + _COUNT.unpack_from(data, after)[0]:
        raise ValueError(f"{name}: truncated or malformed CDR data: mac ends past the data")
    if not n:
        return []
    ids = _IDS.get(n)
    if ids is None:
        ids = struct.Struct(f"<{n}I")
        if n <= 64:  # bounded: a forged count does not grow the cache
            _IDS[n] = ids
    return list(ids.unpack_from(data, at + 4))


def _header(data: bytes, name: str) -> None:
    if data[:2] != _ENCAPSULATION:
        head = bytes(data[:4]).hex(" ")
        raise ValueError(
            f"{name}: not plain little-endian CDR: encapsulation header "
            f"{head or '(empty)'} (want 00 01 ...)"
        )


def read_ack(data: bytes) -> AckFields:
    """A serialized ``Ack``; :class:`ValueError` if it is not one."""
    _header(data, "etoc_msgs/msg/Ack")
    mac_to = _mac_to(data, _HEAD + _ACK.size, "etoc_msgs/msg/Ack")
    agent_id, tick, seq, incarnation = _ACK.unpack_from(data, _HEAD)
    return AckFields(agent_id, tick, seq, incarnation, mac_to)


def read_state(data: bytes) -> StateFields:
    """A serialized ``StateBroadcast``; :class:`ValueError` if it is not one."""
    _header(data, "etoc_msgs/msg/StateBroadcast")
    mac_to = _mac_to(data, _HEAD + _STATE.size, "etoc_msgs/msg/StateBroadcast")
    agent_id, seq, tick, sec, nanosec, z, v, incarnation = _STATE.unpack_from(data, _HEAD)
    return StateFields(agent_id, seq, tick, sec * 10**9 + nanosec, z, v, incarnation, mac_to)


class TickFields(NamedTuple):
    """A decoded ``Tick`` (``stamp`` as whole nanoseconds of simulated time)."""

    tick: int
    stamp_ns: int
    agent_ids: list[int]
    latest_seq: list[int]
    stop: bool
    start_unix: float
    real_time_factor: float
    mac_to: list[int]


class PlanFields(NamedTuple):
    format: str
    plan: str
    run_id: str
    mac_to: list[int]


class _Cursor:
    """Reads CDR fields in order from ``data`` (alignment from the end of the header)."""

    def __init__(self, data: bytes, name: str) -> None:
        _header(data, name)
        self.data, self.at, self.name = data, _HEAD, name

    def _fail(self, what: str) -> ValueError:
        return ValueError(f"{self.name}: truncated or malformed CDR data: {what}")

    def take(self, fmt: struct.Struct, align: int) -> tuple:
        self.at += -(self.at - _HEAD) % align
        if self.at + fmt.size > len(self.data):
            raise self._fail(f"{len(self.data)} bytes")
        out = fmt.unpack_from(self.data, self.at)
        self.at += fmt.size
        return out

    def sequence(self, code: str, size: int) -> list:
        n = self.take(_COUNT, 4)[0]
        if n * size > len(self.data):
            raise self._fail(f"a sequence of {n} elements")
        return list(self.take(struct.Struct(f"<{n}{code}"), size)) if n else []

    def string(self) -> str:
        n = self.take(_COUNT, 4)[0]
        if n < 1 or self.at + n > len(self.data) or self.data[self.at + n - 1] != 0:
            raise self._fail("a string without its terminating zero")
        text = bytes(self.data[self.at : self.at + n - 1])
        self.at += n
        try:
            return text.decode()
        except UnicodeDecodeError as exc:
            raise self._fail(str(exc)) from None


_TICK_HEAD = struct.Struct("<QiI")
_BOOL = struct.Struct("<?")
_TWO_DOUBLES = struct.Struct("<dd")


def read_tick(data: bytes) -> TickFields:
    """A serialized ``Tick``; :class:`ValueError` if it is not one."""
    c = _Cursor(data, "etoc_msgs/msg/Tick")
    tick, sec, nanosec = c.take(_TICK_HEAD, 8)
    ids, seqs = c.sequence("I", 4), c.sequence("Q", 8)
    stop = c.take(_BOOL, 1)[0]
    start_unix, rtf = c.take(_TWO_DOUBLES, 8)
    mac_to = _mac_to(data, c.at + -(c.at - _HEAD) % 4, c.name)
    return TickFields(tick, sec * 10**9 + nanosec, ids, seqs, stop, start_unix, rtf, mac_to)


def read_plan(data: bytes) -> PlanFields:
    """A serialized ``Plan``; :class:`ValueError` if it is not one."""
    c = _Cursor(data, "etoc_msgs/msg/Plan")
    fmt, plan, run_id = c.string(), c.string(), c.string()
    return PlanFields(fmt, plan, run_id, _mac_to(data, c.at + -(c.at - _HEAD) % 4, c.name))
