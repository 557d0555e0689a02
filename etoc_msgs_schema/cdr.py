"""Decoding raw CDR message bytes: rosbags' codec, generated from the ``.msg`` files here.

A subscription made with ``raw=True`` hands over the serialized bytes; the nodes decode
them here instead of through ``rclpy.serialization.deserialize_message`` (the C type
support, building an rclpy object field by field, several times slower). The two an
agent takes in every tick, ``Ack`` and ``StateBroadcast``, it reads with the structs in
:mod:`etoc_msgs_schema.encode` instead (0.8 against 2.6 us an ``Ack``):

>>> decode = decoder("etoc_msgs/msg/Telemetry")      # doctest: +SKIP
>>> msg = decode(data)                               # doctest: +SKIP
>>> msg.agent_id, msg.tick, msg.stamp.sec, msg.x     # doctest: +SKIP

The codec is rosbags' typestore (``rosbags.typesys``): it generates one deserialising
function per type, registered here from the project's own ``.msg`` files (the Jazzy
store supplies ``builtin_interfaces`` and ``rosgraph_msgs``). This module used to be a
500-line hand-written generator of the same kind; ``bench/codec.py`` measured what the
library costs at the nodes' per-tick use (``bench/results/codec.json`` against
``codec_handwritten.json``: 4 to 7 us more per agent tick over three runs, under 1 % of the 761 us
lockstep tick of the N = 4 deployment), so the library does it now.

Results are rosbags' message dataclasses (attributes named as the fields, nested
messages as such objects: ``stamp.sec``) with every sequence or array of primitives a
plain ``list`` (top-level fields; the etoc messages nest only ``Time``), as the nodes and
the records have always read them (rosbags gives numpy arrays, whose scalars would leak
into fault messages and JSON). Bytes that are not plain
little-endian CDR, or that end early, raise :class:`ValueError`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from functools import cache
from typing import Any

from etoc_msgs_schema import MSG_DIR, PACKAGE, message_types

__all__ = ["ENCAPSULATION_CDR_LE", "decoder", "field_names", "fields", "message_class"]

#: The encapsulation identifier (first two bytes) of plain little-endian CDR.
ENCAPSULATION_CDR_LE = b"\x00\x01"
_HEAD = 4  # bytes of encapsulation header; the fields start here


def _full(type_name: str) -> str:
    parts = type_name.split("/")
    if len(parts) == 2 or (len(parts) == 3 and parts[1] == "msg"):
        return f"{parts[0]}/msg/{parts[-1]}"
    raise ValueError(f"not a message type name: {type_name!r} (want pkg/msg/Name)")


# What the etoc messages nest, as in builtin_interfaces (Jazzy): all they need of ROS.
_TIME = "int32 sec\nuint32 nanosec\n"


@cache
def _store(jazzy: bool = False) -> Any:
    """The etoc types on an empty typestore, or (``jazzy``) on the whole Jazzy one: that
    costs an agent process 5 MiB, for the foreign types (JointState ...) only the
    recorder and the tools read."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY if jazzy else Stores.EMPTY)
    types: dict[str, Any] = {}
    if not jazzy:
        types.update(get_types_from_msg(_TIME, "builtin_interfaces/msg/Time"))
    for name in message_types():
        text = (MSG_DIR / f"{name.rsplit('/', 1)[1]}.msg").read_text()
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def _store_of(full: str) -> Any:
    """The typestore that holds ``full`` (etoc's own types: the small one)."""
    if full.startswith(f"{PACKAGE}/") or full == "builtin_interfaces/msg/Time":
        return _store()
    return _store(jazzy=True)


def _msgdef(type_name: str) -> Any:
    full = _full(type_name)
    store = _store_of(full)
    if full not in store.types:
        where = f" in {MSG_DIR}" if full.startswith(f"{PACKAGE}/") else ""
        raise ValueError(f"no message type {full}{where}")
    return store.get_msgdef(full)


def message_class(type_name: str) -> type:
    """The class :func:`decoder` returns for ``type_name`` (fields in order, positional)."""
    return _msgdef(type_name).cls


def field_names(type_name: str) -> tuple[str, ...]:
    """The fields of ``type_name``, in order (constants left out)."""
    return tuple(name for name, _ in _msgdef(type_name).fields)


def fields(type_name: str) -> tuple[tuple[str, str], ...]:
    """``(name, type)`` of each field, the type written as in a ``.msg`` file (``float64[]``,
    ``uint8[<=16]``, ``int32[3]``, ``builtin_interfaces/Time``, ``string<=8``)."""
    from rosbags.interfaces import Nodetype

    def spell(desc: Any) -> str:
        kind, rest = desc
        if kind == Nodetype.BASE:
            name, bound = rest
            return f"{name}<={bound}" if bound else name
        if kind == Nodetype.NAME:
            package, _, name = rest.split("/")
            return f"{package}/{name}"
        element, size = rest
        if kind == Nodetype.ARRAY:
            return f"{spell(element)}[{size}]"
        return f"{spell(element)}[<={size}]" if size else f"{spell(element)}[]"

    return tuple((name, spell(desc)) for name, desc in _msgdef(type_name).fields)


def _sequences(msgdef: Any) -> tuple[str, ...]:
    """Fields that rosbags decodes as a numpy array: sequences and arrays of primitives."""
    from rosbags.interfaces import Nodetype

    return tuple(
        name
        for name, (kind, rest) in msgdef.fields
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE)
        and rest[0][0] == Nodetype.BASE
        and rest[0][1][0] != "string"
    )


def cdr_length(type_name: str, data: bytes) -> int:
    """How many of ``data``'s bytes are the serialized ``type_name``: rmw_fastrtps's
    ``serialize_message`` can return more (its size estimate, then uninitialised bytes),
    which strict readers such as rosbags' ``deserialize_cdr`` refuse."""
    msgdef, store = _msgdef(type_name), _store_of(_full(type_name))
    return _HEAD + msgdef.deserialize_cdr_le(data[_HEAD:], 0, msgdef.cls, store)[1]


def decoder(type_name: str) -> Callable[[bytes], Any]:
    """A function from a serialized ``type_name`` (bytes) to its decoded message; one per
    type (``pkg/Name`` and ``pkg/msg/Name`` are the same)."""
    return _decoder(_full(type_name))


@cache
def _decoder(full: str) -> Callable[[bytes], Any]:
    from rosbags.serde import SerdeError

    malformed = (SerdeError, struct.error, ValueError, UnicodeDecodeError, IndexError)
    msgdef, store = _msgdef(full), _store_of(full)
    read, cls, lists = msgdef.deserialize_cdr_le, msgdef.cls, _sequences(msgdef)

    def decode(data: bytes) -> Any:
        if data[:2] != ENCAPSULATION_CDR_LE or len(data) < _HEAD:
            head = bytes(data[:4]).hex(" ")
            raise ValueError(
                f"{full}: not plain little-endian CDR: encapsulation header "
                f"{head or '(empty)'} (want 00 01 ...)"
            )
        try:
            msg = read(data[_HEAD:], 0, cls, store)[0]
        except malformed as e:
            raise ValueError(f"{full}: truncated or malformed CDR data: {e}") from None
        for name in lists:
            setattr(msg, name, getattr(msg, name).tolist())
        return msg

    return decode
