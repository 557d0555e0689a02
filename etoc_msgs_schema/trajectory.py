"""A ``Trajectory`` packed by hand: the columns' bytes one after another, as CDR lays them.

An agent sends one batch of 100 tick reports per simulated second. Through rclpy, a
batch became a message object first (about 20 column attributes, each checked by its
setter) and was then serialized by the C type support; here each column is already an
``array.array`` (or numpy) buffer, and the message is those buffers with their lengths and
alignment between them. ``tests/unit/test_cdr.py`` reads the bytes back with rclpy's own
deserializer, for plant orders 0 to 4, internal and external plants, 0 to 100 rows. A
100-row batch of an order-3 agent, columns included, took 0.75-0.80 of the time through
rclpy (thread CPU, 30 interleaved rounds of 50, three runs: 273-561 against 341-737 us on a
host whose speed swung 2x meanwhile). As Fast CDR does, an empty sequence is its length
alone: no padding for elements that are not there.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from etoc_msgs_schema.encode import CDR_LE_HEADER

__all__ = ["TRAJECTORY_COLUMNS", "BatchFields", "read_batch", "trajectory_bytes"]

# The per-tick columns of Trajectory.msg in its order, with their element codes (struct).
TRAJECTORY_COLUMNS: tuple[tuple[str, str], ...] = (
    ("tick", "q"),
    ("clock_seen", "d"),
    ("latest_seq", "Q"),
    ("x", "d"),
    ("y", "d"),
    ("z", "d"),
    ("v", "d"),
    ("u", "d"),
    ("comm_fired", "?"),
    ("control_fired", "?"),
    ("comm_error", "d"),
    ("comm_threshold", "d"),
    ("control_error", "d"),
    ("control_threshold", "d"),
    ("comm_events", "Q"),
    ("control_events", "Q"),
    ("compute_seconds", "d"),
    ("sample_age", "f"),
    ("residual", "f"),
    ("samples", "I"),
    ("residual_over", "I"),
)
_SIZES = tuple(struct.calcsize(code) for _, code in TRAJECTORY_COLUMNS)
_HEAD = struct.Struct("<IId")  # agent_id, n_x, clock_now: 16 bytes, the double at 8
_COUNT = struct.Struct("<I")
_DOUBLE = struct.Struct("<d")
_EMPTY_MACS = bytes(8)  # mac_to and mac with no elements: what ``seal`` replaces


def trajectory_bytes(
    agent_id: int,
    n_x: int,
    clock_now: float,
    columns: Sequence[Any],
    process_id: int,
    process_cpu_s: float,
    incarnation: int,
) -> bytes:
    """The serialized ``Trajectory`` (no MACs). ``columns``: one buffer per entry of
    ``TRAJECTORY_COLUMNS``, in that order, of its element type (``array.array``, a numpy
    array, or ``bytes`` for the bools), an empty one for a column the batch has not."""
    if len(columns) != len(TRAJECTORY_COLUMNS):
        raise ValueError(f"Trajectory: {len(columns)} columns, want {len(TRAJECTORY_COLUMNS)}")
    out = bytearray(CDR_LE_HEADER)
    out += _HEAD.pack(agent_id, n_x, clock_now)
    for data, size in zip(columns, _SIZES, strict=True):
        raw = memoryview(data).cast("B")
        out += bytes(-(len(out) - 4) % 4)  # the length is a uint32
        out += _COUNT.pack(len(raw) // size)
        if raw:  # the elements align to their size; an empty sequence is its length alone
            out += bytes(-(len(out) - 4) % size)
            out += raw
    out += bytes(-(len(out) - 4) % 4)
    out += _COUNT.pack(process_id)
    out += bytes(-(len(out) - 4) % 8)
    out += _DOUBLE.pack(process_cpu_s)
    out += _COUNT.pack(incarnation)  # after a double: aligned to 4 already
    out += _EMPTY_MACS
    return bytes(out)


@dataclass(frozen=True, slots=True)
class BatchFields:
    """What the supervisor reads of a ``Trajectory``: its clock and liveness columns as
    numpy views of the bytes (never copied, never lists), the plant columns, the tail."""

    agent_id: int
    n_x: int
    clock_now: float
    tick: np.ndarray
    clock_seen: np.ndarray
    latest_seq: np.ndarray
    samples: np.ndarray
    residual: np.ndarray
    residual_over: np.ndarray
    process_id: int
    process_cpu_s: float
    incarnation: int


_DTYPES = tuple(np.dtype("<" + ("b1" if code == "?" else code)) for _, code in TRAJECTORY_COLUMNS)
_KEPT = {"tick", "clock_seen", "latest_seq", "samples", "residual", "residual_over"}


def read_batch(data: bytes) -> BatchFields:
    """The fields of a serialized ``Trajectory`` the supervisor uses, walking the columns'
    lengths (``ValueError`` for bytes that are not plain little-endian CDR or end early,
    as the full decoder's). The rosbags decoder turned every column into a list, and the
    supervisor turned two of them back into arrays, for every batch of every agent."""
    view = memoryview(data)
    if bytes(view[:2]) != CDR_LE_HEADER[:2] or len(view) < 20:
        raise ValueError("etoc_msgs/msg/Trajectory: not plain little-endian CDR, or too short")
    agent_id, n_x, clock_now = _HEAD.unpack_from(view, 4)
    pos, end = 20, len(view)
    kept: dict[str, np.ndarray] = {}
    for (name, _), dtype in zip(TRAJECTORY_COLUMNS, _DTYPES, strict=True):
        pos += -(pos - 4) % 4
        if pos + 4 > end:
            raise ValueError(f"etoc_msgs/msg/Trajectory: ends in {name}'s length")
        (n,) = _COUNT.unpack_from(view, pos)
        pos += 4
        if n:
            pos += -(pos - 4) % dtype.itemsize
            if pos + n * dtype.itemsize > end:
                raise ValueError(f"etoc_msgs/msg/Trajectory: ends in {name} ({n} elements)")
        if name in _KEPT:
            kept[name] = np.frombuffer(view, dtype, count=n, offset=pos)
        pos += n * dtype.itemsize
    pos += -(pos - 4) % 4
    after_pid = pos + 4
    cpu_at = after_pid + (-(after_pid - 4) % 8)  # the double aligns to 8
    if cpu_at + 12 + 8 > end:
        raise ValueError("etoc_msgs/msg/Trajectory: ends before its process and tag fields")
    (process_id,) = _COUNT.unpack_from(view, pos)
    (process_cpu_s,) = _DOUBLE.unpack_from(view, cpu_at)
    (incarnation,) = _COUNT.unpack_from(view, cpu_at + 8)
    return BatchFields(
        agent_id, n_x, clock_now, kept["tick"], kept["clock_seen"], kept["latest_seq"],
        kept["samples"], kept["residual"], kept["residual_over"],
        process_id, process_cpu_s, incarnation,
    )  # fmt: skip
