"""Fast decoding of raw CDR message bytes, generated from the ``.msg`` definitions.

``rclpy.serialization.deserialize_message`` goes through the C type support and builds
an rclpy message object field by field, which costs tens of microseconds per message.
A subscription made with ``raw=True`` hands over the serialized bytes instead; the
functions here decode those bytes directly with a few ``struct`` calls per message:

>>> decode = decoder("etoc_msgs/msg/Telemetry")      # doctest: +SKIP
>>> msg = decode(data)                               # doctest: +SKIP
>>> msg.agent_id, msg.tick, msg.stamp.sec, msg.x     # doctest: +SKIP

The wire format is plain (XCDR1) little-endian CDR as Fast DDS writes it for rclpy: a
4-byte encapsulation header ``00 01 <options>``, then the fields in order, each
primitive aligned to its own size (8 for 8-byte types) counted from the end of the
header; a nested message is its fields inlined; a string is a ``uint32`` length that
counts the terminating NUL, then the bytes; a sequence is a ``uint32`` element count,
then the elements, aligned to their size (no padding when the sequence is empty); a
fixed-size array is its elements with no count. Padding bytes are not read (Fast DDS
does not zero them).

For each type a decoding function is generated once (and cached): every run of
fixed-size fields, including a following sequence or string length, is one
precompiled :class:`struct.Struct`; each sequence is one more ``unpack_from``. A
Telemetry is 14 unpack calls. The result is an instance of a small generated class
with ``__slots__`` whose attributes are the message's field names (``_fields`` lists
them); nested messages are such objects too (``stamp.sec``, ``stamp.nanosec``).
Sequences are lists by default, or ``array.array`` (as rclpy returns them, and about
4x faster to decode for long sequences) with ``sequences="array"``.

Supported field types: all fixed-size primitives, ``string`` (and ``string<=N``),
nested messages, fixed-size arrays ``T[N]`` and sequences ``T[]`` / ``T[<=N]`` of
fixed-size primitives. Sequences or arrays of strings or messages, and ``wstring``,
raise :class:`NotImplementedError` when the decoder is made. The etoc messages use
only a subset of these.
"""

from __future__ import annotations

import re
import struct
import sys
from array import array
from collections.abc import Callable
from functools import cache
from typing import Any

from etoc_msgs_schema import MSG_DIR, PACKAGE, _msg_text

__all__ = ["ENCAPSULATION_CDR_LE", "decoder", "fields", "header", "message_class"]

#: The encapsulation identifier (first two bytes) of plain little-endian CDR.
ENCAPSULATION_CDR_LE = b"\x00\x01"
_HEAD = 4  # bytes of encapsulation header; alignment counts from here

# name -> (struct code, size); the size is also the alignment.
_PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("c", 1),
    "char": ("B", 1),
    "int8": ("b", 1),
    "uint8": ("B", 1),
    "int16": ("h", 2),
    "uint16": ("H", 2),
    "int32": ("i", 4),
    "uint32": ("I", 4),
    "int64": ("q", 8),
    "uint64": ("Q", 8),
    "float32": ("f", 4),
    "float64": ("d", 8),
}
# array.array type codes of the same sizes (None: no array type, decode as a list).
_ARRAY_CODES = {
    "?": None,
    "c": None,
    "b": "b",
    "B": "B",
    "h": "h",
    "H": "H",
    "i": "i",
    "I": "I",
    "q": "q",
    "Q": "Q",
    "f": "f",
    "d": "d",
}
for _code, _tc in list(_ARRAY_CODES.items()):
    if _tc is not None and array(_tc).itemsize != struct.calcsize(_code):
        _ARRAY_CODES[_code] = None  # platform whose C types differ in size: use lists
del _code, _tc
_SWAP = sys.byteorder != "little"

# Definitions of the builtin types, so that decoding needs no ROS installation.
_BUILTIN_TEXT = {
    ("builtin_interfaces", "Time"): "int32 sec\nuint32 nanosec\n",
    ("builtin_interfaces", "Duration"): "int32 sec\nuint32 nanosec\n",
}
_FIELD = re.compile(r"^(?P<type>\S+)\s+(?P<name>[A-Za-z][A-Za-z0-9_]*)(?P<rest>.*)$")
_ARRAY = re.compile(r"^(?P<base>[^\[]+)(?:\[(?P<bound><=)?(?P<size>\d*)\])?$")


def _split(type_name: str) -> tuple[str, str]:
    parts = type_name.split("/")
    if len(parts) == 2 or (len(parts) == 3 and parts[1] == "msg"):
        return parts[0], parts[-1]
    raise ValueError(f"not a message type name: {type_name!r} (want pkg/msg/Name)")


def _text(package: str, name: str) -> str:
    if package == PACKAGE:
        path = MSG_DIR / f"{name}.msg"
        if not path.is_file():
            raise ValueError(f"no etoc message {package}/msg/{name} in {MSG_DIR}")
        return path.read_text()
    if (package, name) in _BUILTIN_TEXT:
        return _BUILTIN_TEXT[(package, name)]
    return _msg_text(package, name)


def _full(type_name: str) -> str:
    package, name = _split(type_name)
    return f"{package}/msg/{name}"


def fields(type_name: str) -> tuple[tuple[str, str], ...]:
    """``(name, type)`` of each field of ``type_name``, in order (constants skipped).

    Types are as written in the ``.msg`` file except that a message type in the same
    package is qualified (``pkg/Name``), and ``Header`` means ``std_msgs/Header``.
    """
    return _fields(_full(type_name))


@cache
def _fields(type_name: str) -> tuple[tuple[str, str], ...]:
    package, name = _split(type_name)
    found = []
    for raw in _text(package, name).splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = _FIELD.match(line)
        if match is None:
            raise ValueError(f"{package}/msg/{name}: cannot parse line {raw!r}")
        if match["rest"].lstrip().startswith("="):
            continue  # a constant
        ftype = match["type"]
        parsed = _ARRAY.match(ftype)
        if parsed is None:
            raise ValueError(f"{package}/msg/{name}: bad type {ftype!r}")
        base = re.sub(r"<=\d+$", "", parsed["base"])
        if base not in _PRIMITIVES and base not in ("string", "wstring"):
            if base == "Header":
                base = "std_msgs/Header"
            elif "/" not in base:
                base = f"{package}/{base}"
            ftype = base + ftype[len(parsed["base"]) :]
        found.append((match["name"], ftype))
    return tuple(found)


# -- generated result classes -----------------------------------------------------------


def _make_class(type_name: str, names: tuple[str, ...]) -> type:
    short = _split(type_name)[1]
    args = ", ".join(names)
    body = "".join(f"    self.{n} = {n}\n" for n in names) or "    pass\n"
    namespace: dict[str, Any] = {}
    # Names are identifiers checked by _FIELD, from the project's own .msg files.
    init = f"def __init__(self, {args}):\n{body}"
    exec(init, namespace)  # safe: generated from checked identifiers

    def __repr__(self) -> str:
        inner = ", ".join(f"{n}={getattr(self, n)!r}" for n in names)
        return f"{short}({inner})"

    def __eq__(self, other: object) -> Any:
        if type(other) is not type(self):
            return NotImplemented
        return all(getattr(self, n) == getattr(other, n) for n in names)

    cls = type(
        short,
        (),
        {
            "__slots__": names,
            "__init__": namespace["__init__"],
            "__repr__": __repr__,
            "__eq__": __eq__,
            "__hash__": None,
            "__module__": __name__,
            "__qualname__": short,
            "__doc__": f"Decoded ``{type_name}`` (fields: {', '.join(names)}).",
            "_fields": names,
            "_type": type_name,
        },
    )
    return cls


def message_class(type_name: str) -> type:
    """The class of the objects :func:`decoder` returns for ``type_name``."""
    return _message_class(_full(type_name))


@cache
def _message_class(type_name: str) -> type:
    return _make_class(type_name, tuple(n for n, _ in fields(type_name)))


# -- code generation --------------------------------------------------------------------


class _Gen:
    """Builds the source of one decoding function.

    Fixed-size leaves are gathered into a *run* which is flushed as one ``unpack_from``
    when a variable-size item (a sequence's or string's contents) follows. ``known`` is
    the absolute offset while it is known when generating (everything so far was fixed
    size), else ``None`` and the code tracks the offset in the local ``o``.
    """

    def __init__(self, sequences: str) -> None:
        self.sequences = sequences
        self.lines: list[str] = []
        self.post: list[str] = []  # object construction, after all leaves are read
        self.env: dict[str, Any] = {
            "_array": array,
            "_new": object.__new__,
            "_U32": struct.Struct("<I"),
        }
        self.known: int | None = _HEAD
        self.aligned = 8  # alignment of `o` (after the header) guaranteed when known is None
        self.run: list[tuple[str, int, str]] = []  # (code, size, variable)
        self.count = 0

    def var(self) -> str:
        self.count += 1
        return f"_v{self.count}"

    def const(self, value: Any) -> str:
        name = f"_k{self.count}"
        self.count += 1
        self.env[name] = value
        return name

    # a run of fixed-size leaves -----------------------------------------------------
    @staticmethod
    def _layout(run: list[tuple[str, int, str]], start: int) -> str:
        """The struct format of ``run`` starting at absolute offset ``start``."""
        fmt, pos = ["<"], start
        for code, size, _ in run:
            pad = (_HEAD - pos) % size
            if pad:
                fmt.append(f"{pad}x")
            fmt.append(code)
            pos += pad + size
        return "".join(fmt)

    def flush(self) -> None:
        if not self.run:
            return
        run, self.run = self.run, []
        targets = ", ".join(v for _, _, v in run) + ","
        if self.known is not None:
            s = struct.Struct(self._layout(run, self.known))
            self.lines.append(f"{targets} = {self.const(s)}.unpack_from(data, {self.known})")
            self.known += s.size
            return
        first = run[0][1]
        if first > self.aligned:
            self.lines.append(f"o += (4 - o) & {first - 1}")
        # The offset is now aligned to `step`; the padding inside the run depends on
        # the offset modulo the largest alignment in the run.
        step = max(first, self.aligned)
        widest = max(size for _, size, _ in run)
        residues = range(0, widest, step) if step < widest else range(1)
        self.aligned = run[-1][1]  # the run ends just after its (aligned) last leaf
        layouts = {r: struct.Struct(self._layout(run, _HEAD + r)) for r in residues}
        if len({s.format for s in layouts.values()}) == 1:
            s = layouts[0]
            self.lines.append(f"{targets} = {self.const(s)}.unpack_from(data, o)")
            self.lines.append(f"o += {s.size}")
        else:
            table = tuple(layouts.get(r) for r in range(widest))
            self.lines.append(f"_s = {self.const(table)}[(o - 4) & {widest - 1}]")
            self.lines.append(f"{targets} = _s.unpack_from(data, o)")
            self.lines.append("o += _s.size")

    def fixed(self, code: str, size: int) -> str:
        v = self.var()
        self.run.append((code, size, v))
        return v

    def dynamic(self) -> None:
        """End the run before variable-size contents; ``o`` is the offset after it."""
        self.flush()
        if self.known is not None:
            self.lines.append(f"o = {self.known}")
            rel = self.known - _HEAD
            self.aligned = next(a for a in (8, 4, 2, 1) if rel % a == 0)
            self.known = None

    # fields -------------------------------------------------------------------------
    def message(self, type_name: str) -> str:
        """Read a message of ``type_name``; returns the variable that will hold it."""
        members = [(name, self.field(type_name, name, ftype)) for name, ftype in fields(type_name)]
        v = self.var()
        self.post.append(f"{v} = _new({self.const(message_class(type_name))})")
        self.post.extend(f"{v}.{name} = {value}" for name, value in members)
        return v

    def field(self, owner: str, name: str, ftype: str) -> str:
        parsed = _ARRAY.match(ftype)
        assert parsed is not None
        base = parsed["base"]
        is_seq = parsed["size"] == "" or parsed["bound"] is not None
        if "[" not in ftype:
            if base in _PRIMITIVES:
                return self.fixed(*_PRIMITIVES[base])
            if re.fullmatch(r"string(<=\d+)?", base):
                return self.string()
            if base.startswith("wstring"):
                raise NotImplementedError(f"{owner}.{name}: wstring is not supported")
            return self.message(base)
        if base not in _PRIMITIVES:
            raise NotImplementedError(
                f"{owner}.{name}: arrays of {base} are not supported (only of primitives)"
            )
        code, size = _PRIMITIVES[base]
        if not is_seq:
            items = [self.fixed(code, size) for _ in range(int(parsed["size"]))]
            v = self.var()
            self.post.append(f"{v} = [{', '.join(items)}]")
            return v
        return self.sequence(code, size)

    def string(self) -> str:
        n = self.fixed("I", 4)
        self.dynamic()
        v = self.var()
        self.lines.append(f"if o + {n} > len(data):")
        self.lines.append("    raise _struct_error('string runs past the end')")
        self.lines.append(f"{v} = data[o:o + {n} - 1].decode() if {n} else ''")
        self.lines.append(f"o += {n}")
        self.aligned = 1
        return v

    def sequence(self, code: str, size: int) -> str:
        n = self.fixed("I", 4)
        self.dynamic()
        v = self.var()
        tc = _ARRAY_CODES[code] if self.sequences == "array" else None
        self.lines.append(f"if {n}:")
        if size > 4:  # after the uint32 count the offset is 4-aligned already
            self.lines.append(f"    o += (4 - o) & {size - 1}")
        if tc is None:
            seq = self.const(_sequence_readers(code))
            self.lines.append(f"    {v} = list(({seq}.get({n}) or {seq}.new({n}))(data, o))")
        else:
            self.lines.append(f"    {v} = _array({tc!r}, data[o:o + {n} * {size}])")
            self.lines.append(f"    if len({v}) != {n}:")
            self.lines.append("        raise _struct_error('sequence runs past the end')")
            if _SWAP:
                self.lines.append(f"    {v}.byteswap()")
        self.lines.append(f"    o += {n} * {size}")
        self.lines.append("else:")
        self.lines.append(f"    {v} = {'[]' if tc is None else f'_array({tc!r})'}")
        self.aligned = min(4, size)  # 4 after an empty sequence (just the count)
        return v

    def source(self, name: str, result: str) -> str:
        self.flush()
        body = [
            "if data[:2] != b'\\x00\\x01':",
            "    raise ValueError(_bad_header(data))",
            "try:",
            *(f"    {line}" for line in self.lines),
            "except _struct_error as e:",
            "    raise ValueError(f'{_name}: truncated or malformed CDR data: {e}') from None",
            *self.post,
            f"return {result}",
        ]
        return f"def {name}(data):\n" + "".join(f"    {line}\n" for line in body)


class _Readers(dict):
    """``unpack_from`` of ``<n><code>`` by element count ``n``, made on first use."""

    __slots__ = ("code",)
    code: str
    LIMIT = 4096  # longer sequences are rare: do not keep a Struct for each length

    def new(self, n: int) -> Callable[..., tuple]:
        unpack = struct.Struct(f"<{n}{self.code}").unpack_from
        if n <= self.LIMIT:
            self[n] = unpack
        return unpack


@cache
def _sequence_readers(code: str) -> _Readers:
    readers = _Readers()
    readers.code = code
    return readers


def _bad_header(data: bytes) -> str:
    head = bytes(data[:4]).hex(" ")
    return f"not plain little-endian CDR: encapsulation header {head or '(empty)'} (want 00 01 ...)"


@cache
def _decoder(type_name: str, sequences: str) -> Callable[[bytes], Any]:
    gen = _Gen(sequences)
    result = gen.message(type_name)
    name = "decode_" + _split(type_name)[1]
    src = gen.source(name, result)
    env = gen.env | {
        "_bad_header": _bad_header,
        "_struct_error": struct.error,
        "_name": type_name,
    }
    # Generated from the project's own .msg files: checked identifiers, fixed types.
    code = compile(src, f"<cdr decoder {type_name}>", "exec")
    exec(code, env)  # safe: generated from checked identifiers
    fn = env[name]
    fn.__doc__ = f"Decode ``{type_name}`` from CDR bytes.\n\nGenerated source:\n\n{src}"
    fn.source = src
    return fn


def decoder(type_name: str, *, sequences: str = "list") -> Callable[[bytes], Any]:
    """The (cached) decoding function of ``type_name`` (``pkg/msg/Name`` or ``pkg/Name``).

    It takes the serialized bytes (with the 4-byte encapsulation header, as a raw
    subscription or a bag gives them) and returns an instance of
    :func:`message_class` ``(type_name)``. Sequences are lists, or ``array.array``
    with ``sequences="array"``. It raises :class:`ValueError` for an encapsulation
    other than CDR_LE (``00 01``) and for data too short for the message.
    """
    if sequences not in ("list", "array"):
        raise ValueError(f"sequences must be 'list' or 'array', not {sequences!r}")
    return _decoder(_full(type_name), sequences)


@cache
def _header(type_name: str, names: tuple[str, ...]) -> Callable[[bytes], tuple]:
    # Leaves of the leading fixed-size part, as (path, code, size), depth first.
    leaves: list[tuple[str, str, int]] = []

    def walk(tname: str, prefix: str) -> bool:
        for fname, ftype in fields(tname):
            if ftype in _PRIMITIVES:
                leaves.append((prefix + fname, *_PRIMITIVES[ftype]))
            elif "[" in ftype or ftype.startswith(("string", "wstring")):
                return False  # the fixed-size part ends here
            elif not walk(ftype, prefix + fname + "."):
                return False  # ... or inside the nested message
        return True

    walk(type_name, "")
    index = {path: k for k, (path, _, _) in enumerate(leaves)}
    for n in names:
        if n not in index:
            lead = ", ".join(index) or "none"
            raise ValueError(
                f"{type_name}: {n!r} is not a leading fixed-size field (those are: {lead})"
            )
    last = max((index[n] for n in names), default=-1)
    fmt, pos, order = ["<"], _HEAD, []
    for path, code, size in leaves[: last + 1]:
        pad = (_HEAD - pos) % size
        fmt.append(f"{pad}x" if pad else "")
        fmt.append(code if path in names else f"{size}x")
        if path in names:
            order.append(path)
        pos += pad + size
    s = struct.Struct("".join(fmt))
    unpack = s.unpack_from
    picks = [order.index(n) for n in names]
    identity = picks == list(range(len(order)))

    def read(data: bytes) -> tuple:
        if data[:2] != ENCAPSULATION_CDR_LE:
            raise ValueError(_bad_header(data))
        try:
            values = unpack(data, _HEAD)
        except struct.error as e:
            raise ValueError(f"{type_name}: truncated CDR data: {e}") from None
        return values if identity else tuple(values[p] for p in picks)

    return read


def header(type_name: str, *names: str) -> Callable[[bytes], tuple]:
    """A function reading only the named leading fixed-size fields, as a tuple.

    The names are fields before the message's first string or sequence; fields of a
    nested message are named with a dot (``"stamp.sec"``). For example
    ``header("etoc_msgs/msg/Telemetry", "agent_id", "tick")(data)`` is one
    ``unpack_from`` giving ``(agent_id, tick)``.
    """
    return _header(_full(type_name), names)
