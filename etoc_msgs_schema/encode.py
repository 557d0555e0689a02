"""Encoding of the messages the nodes build by the byte, the one place that does.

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
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

__all__ = [
    "CDR_LE_HEADER",
    "ack_body",
    "ack_bytes",
    "ack_tick",
    "clock_bytes",
    "state_bytes",
    "with_macs",
]

#: Encapsulation header of plain little-endian CDR (identifier 00 01, options 00 00).
CDR_LE_HEADER = b"\x00\x01\x00\x00"
_HEAD = len(CDR_LE_HEADER)  # alignment counts from here

# Ack: uint32 agent_id, 4 bytes of padding, int64 tick, uint64 seq, uint32 incarnation.
_ACK = struct.Struct("<I4xqQI")
_ACK_TICK = struct.Struct("<q")
_ACK_TICK_AT = _HEAD + 8  # after agent_id and its padding
# rosgraph_msgs/Clock: builtin_interfaces/Time clock (int32 sec, uint32 nanosec).
_CLOCK = struct.Struct("<iI")
# StateBroadcast: agent_id, padding, seq, tick, stamp (sec, nanosec), z, v, incarnation.
_STATE = struct.Struct("<I4xQQiIddI")
_EMPTY_MACS = struct.pack("<II", 0, 0)  # mac_to and mac with no elements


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
