"""The wire format of the messages the nodes build (and read) by the byte, the one place.

Three messages go out so often that an rclpy message object and its serialisation were a
visible share of the sender's time (py-spy, bench/): the lockstep acknowledgement
(``Ack``, one per agent and tick; 47 vs 38 us per publish), the state broadcast (whose
bytes are tagged before publishing, and ``serialize_message`` cost 18 us a message
here) and ``/clock`` (one per batch). They are packed here with one precompiled
:class:`struct.Struct` each, in the wire format :mod:`etoc_msgs_schema.cdr` reads
(plain little-endian CDR, alignment counted from the end of the 4-byte header); tests
compare them byte for byte with ``rclpy.serialization.serialize_message``. The
authentication tail (``mac_to``, ``mac``) is appended by :func:`with_macs`, over a body
the MAC covers whole.

The two messages an agent takes in on every tick, ``Ack`` and ``StateBroadcast``, are
also read here (:func:`read_ack`, :func:`read_state`) with the same structs: rosbags'
generated decoder (:mod:`etoc_msgs_schema.cdr`, which everything else uses) took 2.6 us
an ``Ack`` against 0.3 us for this, and py-spy put the decoding at more than half of the
agent's CPU added since issue 11 in the N = 4 lockstep run. Tests compare both readers
with rosbags' decoder on the same bytes, malformed ones included.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import NamedTuple

__all__ = [
    "CDR_LE_HEADER",
    "AckFields",
    "StateFields",
    "ack_body",
    "ack_bytes",
    "ack_tick",
    "clock_bytes",
    "read_ack",
    "read_state",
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
