"""Where a bag is recovered: ``etoc recover``, ``mcap recover`` and ``ros2 bag reindex`` in one.

A writer killed mid-run leaves an MCAP without its summary, footer and end magic, which
indexed readers (rosbags, ``mcap``'s seeking reader, Foxglove) refuse. Like ``mcap
recover`` this reads the file record by record: every complete chunk is kept whole,
and of a torn last chunk whatever its zstd stream and its records still decode; the
schemas, channels and metadata records are kept. The messages are written again into a
new MCAP with a summary and an index, a result record is added if the run left none
("cut short at tick k"), and ``metadata.yaml`` is regenerated from the new file. Like
``ros2 bag reindex`` a bag that is already intact only gets ``metadata.yaml`` again.

The new file is built beside the old one and renamed over it once complete, after the
new ``metadata.yaml``: killed at any point, the bag is either as it was or recovered.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

from etoc_agent.atomic import atomic_file
from etoc_agent.records.model import (
    RESULT_METADATA,
    RUN_METADATA,
    TopicCount,
    bag_info,
    custom_data,
    cut_short_result,
    write_bag_info,
)
from etoc_agent.records.reader import mcap_file
from etoc_agent.records.writer import CHUNK_BYTES
from etoc_msgs_schema import CLOCK_TOPIC
from etoc_plant_sim.errors import EtocError

__all__ = ["Recovery", "recover"]

MAGIC = b"\x89MCAP0\r\n"
_LENGTH = struct.Struct("<BQ")  # opcode, record length


@dataclass
class Recovery:
    """What ``recover`` did, for the one line the CLI prints and for tests."""

    path: Path
    reindexed_only: bool
    messages: int
    complete_chunks: int = 0
    torn_chunk_messages: int = 0
    lost_bytes: int = 0
    added_result: bool = False
    ended: str = ""
    detail: str = ""


@dataclass
class _Salvage:
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    complete_chunks: int = 0
    torn_chunk_messages: int = 0
    end: int = 0  # bytes of the file the salvage understood


def recover(path: str | Path) -> Recovery:
    """Make the bag at ``path`` (directory or its .mcap) valid and indexed; see the module."""
    path = Path(path)
    if not path.exists():
        raise EtocError(f"{path}: no such bag")
    mcap_path = mcap_file(path)
    directory = mcap_path.parent
    data = mcap_path.read_bytes()
    if not data.startswith(MAGIC):
        raise EtocError(f"{mcap_path}: not an MCAP file (it does not start with the MCAP magic)")
    if _intact(mcap_path):
        return _reindex(mcap_path, directory)
    salvage = _salvage(data)
    meta = {m.name: {k: json.loads(v) for k, v in m.metadata.items()} for m in salvage.metadata}
    added = RESULT_METADATA not in meta
    if added:
        tick, t = _last_clock(salvage, meta.get(RUN_METADATA, {}))
        result = cut_short_result(
            tick,
            t,
            {
                "complete_chunks": salvage.complete_chunks,
                "torn_chunk_messages": salvage.torn_chunk_messages,
                "messages": len(salvage.messages),
                "lost_bytes": len(data) - salvage.end,
            },
        )
        salvage.metadata.append(
            Metadata(RESULT_METADATA, {k: json.dumps(v) for k, v in result.items()})
        )
        meta[RESULT_METADATA] = dict(result)
    with atomic_file(mcap_path) as tmp:
        _write(salvage, tmp)
        # metadata.yaml first: until the rename at the end of this block, it describes the
        # file being renamed in beside a torn MCAP (recovering again gives the same); never
        # a stale one beside a finished MCAP.
        write_bag_info(directory, _info_of(tmp, mcap_path.name))
    result = meta[RESULT_METADATA]
    return Recovery(
        path=directory,
        reindexed_only=False,
        messages=len(salvage.messages),
        complete_chunks=salvage.complete_chunks,
        torn_chunk_messages=salvage.torn_chunk_messages,
        lost_bytes=len(data) - salvage.end,
        added_result=added,
        ended=str(result.get("ended", "")),
        detail=str(result.get("detail", "")),
    )


def _intact(mcap_path: Path) -> bool:
    """True if the file ends with a footer whose summary the indexed reader can use."""
    try:
        with open(mcap_path, "rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, EOFError, ValueError, KeyError, struct.error, OSError):
        return False  # OSError: shorter than a footer (seek before the start)
    return summary is not None and summary.statistics is not None


def _reindex(mcap_path: Path, directory: Path) -> Recovery:
    info = _info_of(mcap_path, mcap_path.name)
    write_bag_info(directory, info)
    bag = info["rosbag2_bagfile_information"]
    return Recovery(
        path=directory,
        reindexed_only=True,
        messages=bag["message_count"],
        ended=bag["custom_data"].get("etoc.ended", ""),
    )


def _info_of(mcap_path: Path, name: str) -> dict[str, Any]:
    """``metadata.yaml`` from an indexed MCAP: its summary and its etoc metadata records."""
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        records = {
            m.name: {k: json.loads(v) for k, v in m.metadata.items()}
            for m in reader.iter_metadata()
        }
    stats = summary.statistics
    topics = [
        TopicCount(
            channel.topic,
            summary.schemas[channel.schema_id].name,
            yaml.safe_load(channel.metadata.get("offered_qos_profiles", "[]")) or [],
            channel.metadata.get("topic_type_hash", ""),
            stats.channel_message_counts.get(channel.id, 0),
        )
        for channel in summary.channels.values()
    ]
    start = stats.message_start_time if stats.message_count else 0
    custom = custom_data(records.get(RUN_METADATA), records.get(RESULT_METADATA))
    return bag_info(name, topics, start, stats.message_end_time, custom)


# -- reading what is there ------------------------------------------------------------------


def _salvage(data: bytes) -> _Salvage:
    """Every record of the data section that parses, chunks opened; stops at the first
    record that does not (the torn end) or at the end of the data section."""
    out = _Salvage(end=len(MAGIC))
    pos = len(MAGIC)
    while pos + _LENGTH.size <= len(data):
        opcode, length = _LENGTH.unpack_from(data, pos)
        body = data[pos + _LENGTH.size : pos + _LENGTH.size + length]
        torn = len(body) < length
        if opcode == Opcode.CHUNK:
            records, whole = _chunk_records(body, torn)
            for record in records:
                _keep(out, record, in_torn_chunk=not whole)
            out.complete_chunks += whole
            if torn:
                break
        elif torn or opcode in (Opcode.DATA_END, Opcode.FOOTER):
            break
        else:
            try:
                record = _parse(opcode, body)
            except (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError):
                break
            if record is not None:
                _keep(out, record, in_torn_chunk=False)
        pos += _LENGTH.size + length
        out.end = pos
    return out


def _keep(out: _Salvage, record: Any, in_torn_chunk: bool) -> None:
    if isinstance(record, Header):
        out.header = record
    elif isinstance(record, Schema):
        out.schemas[record.id] = record
    elif isinstance(record, Channel):
        out.channels[record.id] = record
    elif isinstance(record, Message) and record.channel_id in out.channels:
        out.messages.append(record)
        out.torn_chunk_messages += in_torn_chunk
    elif isinstance(record, Metadata):
        out.metadata.append(record)


def _parse(opcode: int, body: bytes) -> Any:
    stream = ReadDataStream(BytesIO(body))
    if opcode == Opcode.HEADER:
        return Header.read(stream)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    if opcode == Opcode.METADATA:
        return Metadata.read(stream)
    return None  # indexes and statistics: rebuilt by the writer


def _chunk_records(body: bytes, torn: bool) -> tuple[list[Any], bool]:
    """The records of one chunk, and whether the chunk was whole (complete and its CRC
    right). A torn chunk gives the records of the prefix its zstd stream still yields."""
    try:
        _start, _end, size, crc, clen = struct.unpack_from("<QQQII", body, 0)
        compression = body[32 : 32 + clen].decode()
        (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
    except (struct.error, UnicodeDecodeError):
        return [], False
    payload = body[40 + clen : 40 + clen + rlen]
    if compression == "zstd":
        try:
            plain = zstandard.ZstdDecompressor().decompressobj().decompress(payload)
        except zstandard.ZstdError:
            return [], False
    elif compression == "":
        plain = payload
    else:
        raise EtocError(f"a chunk compressed with {compression!r}: only zstd and none are read")
    whole = not torn and len(plain) == size and (crc == 0 or zlib.crc32(plain) == crc)
    return list(_inner_records(plain)), whole


def _inner_records(plain: bytes) -> Iterator[Any]:
    pos = 0
    while pos + _LENGTH.size <= len(plain):
        opcode, length = _LENGTH.unpack_from(plain, pos)
        body = plain[pos + _LENGTH.size : pos + _LENGTH.size + length]
        if len(body) < length:
            return
        try:
            record = _parse(opcode, body)
        except (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError):
            return
        if record is not None:
            yield record
        pos += _LENGTH.size + length


def _last_clock(salvage: _Salvage, run: dict[str, Any]) -> tuple[int, float]:
    """The last tick the recording shows: its last ``/clock``, as (k, t_k)."""
    clock = next((c for c in salvage.channels.values() if c.topic == CLOCK_TOPIC), None)
    last = [m for m in salvage.messages if clock is not None and m.channel_id == clock.id]
    if not last:
        return 0, 0.0
    decode = DecoderFactory().decoder_for("cdr", salvage.schemas[clock.schema_id])
    stamp = decode(last[-1].data).clock
    t = stamp.sec + stamp.nanosec * 1e-9
    h = float(run.get("h") or 0.0)
    return (round(t / h) if h > 0 else 0), t


# -- writing it again -----------------------------------------------------------------------


def _write(salvage: _Salvage, target: Path) -> None:
    """A new MCAP: same header profile, schemas, channels, messages and metadata records."""
    with open(target, "wb") as f:
        writer = Writer(f, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        profile = salvage.header.profile if salvage.header else "ros2"
        library = salvage.header.library if salvage.header else ""
        writer.start(profile=profile, library=f"{library}; recovered by etoc recover".lstrip("; "))
        schema_ids = {
            old: writer.register_schema(s.name, s.encoding, s.data)
            for old, s in sorted(salvage.schemas.items())
        }
        channel_ids = {
            old: writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            for old, c in sorted(salvage.channels.items())
        }
        for m in salvage.messages:
            writer.add_message(
                channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence
            )
        for record in salvage.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        writer.finish()
        f.flush()
        os.fsync(f.fileno())
