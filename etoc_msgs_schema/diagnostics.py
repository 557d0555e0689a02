"""``diagnostic_msgs/DiagnosticArray`` packed by the byte: the supervisor's ``/diagnostics``
(``etoc_agent/ros/operations.py``).

At N = 128 an array holds 129 statuses of about ten key-value pairs each; as rclpy
message objects it took 1.3 ms to build and 1.9 ms to serialise here, once a second and
at every change of level, against about 0.2 ms packed directly. The layout is plain
little-endian CDR, alignment counted from the end of the 4-byte header (as
``encode.py``); ``tests/unit/test_cdr.py`` compares it byte for byte with
``rclpy.serialization.serialize_message``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from etoc_msgs_schema.encode import CDR_LE_HEADER

__all__ = ["Status", "diagnostics_bytes"]

# (level, name, message, hardware_id, ((key, value), ...)): one DiagnosticStatus.
Status = tuple[int, str, str, str, Sequence[tuple[str, str]]]
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def diagnostics_bytes(stamp_ns: int, statuses: Sequence[Status], frame_id: str = "") -> bytes:
    """The serialized array: a header stamped ``stamp_ns`` (Unix ns), then ``statuses``."""
    out = bytearray(CDR_LE_HEADER)

    def align4() -> None:
        out.extend(b"\0" * (-(len(out) - len(CDR_LE_HEADER)) % 4))

    def string(text: str) -> None:
        data = text.encode()
        align4()
        out.extend(_U32.pack(len(data) + 1))
        out.extend(data)
        out.append(0)

    out.extend(_STAMP.pack(stamp_ns // 10**9, stamp_ns % 10**9))
    string(frame_id)
    align4()
    out.extend(_U32.pack(len(statuses)))
    for level, name, message, hardware_id, values in statuses:
        out.append(level)  # byte: no alignment
        string(name)
        string(message)
        string(hardware_id)
        align4()
        out.extend(_U32.pack(len(values)))
        for key, value in values:
            string(key)
            string(value)
    return bytes(out)
