"""A rosbag2-style bag directory: ``metadata.yaml`` beside one MCAP file, ``ros2`` profile.

The supervisor hands over raw CDR bytes; nothing here imports rclpy. The MCAP file is
written in small chunks and flushed as it goes, and ``metadata.yaml`` is written when
the bag opens and again when it finishes, so an interrupted run still leaves a bag
that the ``mcap`` readers and ``rosbags`` open.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.writer import CompressionType, Writer

from etoc_msgs_schema import definition, type_hash

__all__ = ["RESULT_METADATA", "RUN_METADATA", "BagWriter", "QosDict"]

RUN_METADATA = "etoc.run"
RESULT_METADATA = "etoc.result"
BAG_VERSION = 9
CHUNK_BYTES = 64 * 1024

QosDict = dict[str, Any]


@dataclass
class _Channel:
    id: int
    topic: str
    type_name: str
    qos: list[QosDict]
    count: int = 0


@dataclass
class BagWriter:
    """Writes one bag; ``finish()`` is safe to call twice and on every exit path."""

    directory: Path
    custom_data: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        self.directory.mkdir(parents=True, exist_ok=False)
        self.mcap_name = f"{self.directory.name}_0.mcap"
        self._file: IO[bytes] = open(self.directory / self.mcap_name, "wb")  # noqa: SIM115
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="etoc")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._first_ns: int | None = None
        self._last_ns = 0
        self._finished = False
        self._last_flush = time.monotonic()
        self._written = self._file.tell()
        self._write_metadata()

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

    def has_channel(self, topic: str) -> bool:
        return topic in self._channels

    def write(self, topic: str, data: bytes, log_time_ns: int | None = None) -> None:
        """Append one serialized message received (or sent) on ``topic``."""
        if self._finished:
            return
        channel = self._channels[topic]
        now = time.time_ns() if log_time_ns is None else log_time_ns
        if self._first_ns is None:
            self._first_ns = now
        self._last_ns = max(self._last_ns, now)
        channel.count += 1
        self._writer.add_message(
            channel.id, log_time=now, data=bytes(data), publish_time=now, sequence=channel.count
        )
        # A chunk just went to the file (its position moved): push it to the disk at once,
        # so a killed writer loses at most the chunk it was filling.
        position = self._file.tell()
        if position != self._written or time.monotonic() - self._last_flush > 0.5:
            self._written = position
            self.flush()

    def add_metadata(self, name: str, data: dict[str, Any]) -> None:
        """An MCAP metadata record; values are stored as JSON strings."""
        if not self._finished:
            self._writer.add_metadata(name, {k: json.dumps(v) for k, v in data.items()})

    def flush(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()

    def counts(self) -> dict[str, int]:
        return {c.topic: c.count for c in self._channels.values()}

    # -- finishing -----------------------------------------------------------------------
    def finish(self) -> None:
        """Write the MCAP summary and the final ``metadata.yaml``; idempotent."""
        if self._finished:
            return
        self._finished = True
        try:
            self._writer.finish()
        finally:
            self._file.close()
            self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def _write_metadata(self) -> None:
        start = self._first_ns or 0
        duration = max(0, self._last_ns - start) if self._first_ns else 0
        total = sum(c.count for c in self._channels.values())
        info = {
            "version": BAG_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.mcap_name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.type_name,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": c.qos,
                        "type_description_hash": type_hash(c.type_name),
                    },
                    "message_count": c.count,
                }
                for c in self._channels.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": self.mcap_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": total,
                }
            ],
            "custom_data": dict(self.custom_data),
            "ros_distro": "jazzy",
        }
        tmp = self.directory / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        os.replace(tmp, self.directory / "metadata.yaml")
