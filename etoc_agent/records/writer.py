"""Where a bag is written: ``metadata.yaml`` beside one MCAP file, ``ros2`` profile.

The supervisor hands over raw CDR bytes; nothing here imports rclpy. Crash safety:

- the chunk in progress is closed and the file fsynced at most ``SYNC_S`` apart, so a
  killed writer loses at most that much of the recording (``etoc recover`` keeps the rest);
- ``metadata.yaml`` is rewritten atomically at each sync with the counts that are on disk;
- on finishing, the final ``metadata.yaml`` is in place *before* the MCAP's summary and
  footer are written, so a finished MCAP never sits beside a stale ``metadata.yaml``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

import yaml
from mcap.writer import CompressionType, Writer

from etoc_agent.records.model import (
    RESULT_METADATA,
    RUN_METADATA,
    QosDict,
    TopicCount,
    bag_info,
    custom_data,
    write_bag_info,
)
from etoc_msgs_schema import definition, type_hash

__all__ = ["CHUNK_BYTES", "SYNC_S", "BagWriter", "LiveSink"]

CHUNK_BYTES = 64 * 1024
SYNC_S = 0.5  # wall seconds between syncs (chunk closed, fsync, metadata.yaml)


@dataclass
class _Channel:
    id: int
    topic: str
    type_name: str
    qos: list[QosDict]
    count: int = 0


class LiveSink(Protocol):
    """Where the messages also go as they are written (``ros/live_view.py``)."""

    def add_channel(self, topic: str, type_name: str) -> None: ...

    def log(self, topic: str, data: bytes, log_time_ns: int) -> None: ...


@dataclass
class BagWriter:
    """Writes one bag; ``finish()`` is safe to call twice and on every exit path."""

    directory: Path
    sync_s: float = SYNC_S
    live: LiveSink | None = None
    _records: dict[str, Mapping[str, Any]] = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        self.directory.mkdir(parents=True, exist_ok=False)
        self.mcap_name = f"{self.directory.name}_0.mcap"
        self._file: IO[bytes] = open(self.directory / self.mcap_name, "wb")  # noqa: SIM115
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="etoc")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._first_ns = 0
        self._last_ns = 0
        self._finished = False
        self._pending = False
        self._last_sync = time.monotonic()
        self._sync(final=False)

    # -- writing -------------------------------------------------------------------------
    def add_channel(self, topic: str, type_name: str, qos: list[QosDict]) -> None:
        """Register ``topic`` (once) with its full ``ros2msg`` schema and offered QoS."""
        if topic in self._channels:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=definition(type_name).encode()
            )
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=self._schemas[type_name],
            metadata={
                "offered_qos_profiles": yaml.safe_dump(qos, sort_keys=False),
                "topic_type_hash": type_hash(type_name),
            },
        )
        self._channels[topic] = _Channel(channel_id, topic, type_name, qos)
        if self.live is not None:
            self.live.add_channel(topic, type_name)

    def has_channel(self, topic: str) -> bool:
        return topic in self._channels

    def write(self, topic: str, data: bytes, log_time_ns: int | None = None) -> None:
        """Append one serialized message received (or sent) on ``topic``."""
        if self._finished:
            return
        channel = self._channels[topic]
        now = time.time_ns() if log_time_ns is None else log_time_ns
        self._first_ns = self._first_ns or now
        self._last_ns = max(self._last_ns, now)
        channel.count += 1
        self._pending = True
        self._writer.add_message(
            channel.id, log_time=now, data=bytes(data), publish_time=now, sequence=channel.count
        )
        if self.live is not None:
            self.live.log(topic, data, now)
        self.maybe_sync()

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """An MCAP metadata record (values as JSON strings), on disk when this returns."""
        if self._finished:
            return
        self._records[name] = data
        self._writer.add_metadata(name, {k: json.dumps(v) for k, v in data.items()})
        self._file.flush()
        os.fsync(self._file.fileno())

    def maybe_sync(self) -> None:
        """Sync if ``sync_s`` has passed since the last one; call it from a timer too, so
        a quiet run is still on disk within ``sync_s``."""
        if not self._finished and time.monotonic() - self._last_sync >= self.sync_s:
            self._sync(final=False)

    def counts(self) -> dict[str, int]:
        return {c.topic: c.count for c in self._channels.values()}

    # -- finishing -----------------------------------------------------------------------
    def finish(self) -> None:
        """Write the final ``metadata.yaml``, then the MCAP summary and footer; idempotent."""
        if self._finished:
            return
        self._finished = True
        try:
            self._sync(final=True)
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def _sync(self, final: bool) -> None:
        """Close the chunk in progress, fsync, and say in metadata.yaml what is on disk.

        ``final``: every message counts (the footer follows); the MCAP is not fsynced here,
        since the summary written next has to be too.
        """
        if self._pending:
            self._writer.flush()  # the chunk in progress goes to the file, whatever its size
            self._pending = False
        if not final:
            self._file.flush()
            os.fsync(self._file.fileno())
        # Every message added so far is in the file now: those are the counts.
        topics = [
            TopicCount(c.topic, c.type_name, c.qos, type_hash(c.type_name), c.count)
            for c in self._channels.values()
        ]
        custom = custom_data(self._records.get(RUN_METADATA), self._records.get(RESULT_METADATA))
        info = bag_info(self.mcap_name, topics, self._first_ns, self._last_ns, custom)
        write_bag_info(self.directory, info)
        self._last_sync = time.monotonic()
