"""Where a bag is read: one sequential pass with the ``mcap`` stream reader.

Agents publish their per-tick reports in batches (``Trajectory``, many ticks per
message); :meth:`Recording.per_agent` ``("telemetry")`` expands them back into one
report per tick, with the fields of a ``Telemetry`` tick report, between the agent's
READY and its WAITING/FINAL reports, so readers see the per-tick trajectory as before.

The pass needs no summary section, so a bag whose writer was killed still reads up to
its last complete chunk; ``Recording.complete`` says whether the file was finished.
Messages are decoded with ``mcap-ros2-support`` from the schemas in the file itself.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from etoc_agent.records.model import RESULT_METADATA, RUN_METADATA, ResultRecord, RunRecord
from etoc_msgs_schema import agent_topic_id, cdr
from etoc_plant_sim.errors import EtocError

__all__ = ["Recording", "expand_trajectory", "mcap_file", "read_bag"]

_REPORT = cdr.message_class("etoc_msgs/msg/Telemetry")
_TIME = cdr.message_class("builtin_interfaces/msg/Time")
_NOT_TICKS = float("inf")  # WAITING and FINAL sort after every tick report
# The Telemetry fields a Trajectory has a column of (one value per tick), and those a
# tick report leaves empty (the link counters: FINAL only).
_PER_TICK = (
    "latest_seq", "y", "z", "v", "u", "comm_fired", "control_fired", "comm_error",
    "comm_threshold", "control_error", "control_threshold", "comm_events", "control_events",
    "compute_seconds",
)  # fmt: skip
_EMPTY_LINKS = {
    name: []
    for name, kind in cdr.fields("etoc_msgs/msg/Telemetry")
    if kind.endswith("[]") and name not in ("x",)
}


def _time(t: float) -> Any:
    ns = round(t * 1e9)
    return _TIME(ns // 10**9, ns % 10**9)


def expand_trajectory(batch: Any, h: float) -> list[Any]:
    """One ``Telemetry``-shaped report per tick of a ``Trajectory`` batch."""
    nx = batch.n_x
    reports = []
    for n, tick in enumerate(batch.tick):
        row = {name: getattr(batch, name)[n] for name in _PER_TICK}
        reports.append(
            _REPORT(
                **_EMPTY_LINKS,
                **row,
                agent_id=batch.agent_id,
                tick=tick,
                stamp=_time((tick + 1) * h),
                clock_seen=_time(batch.clock_seen[n]),
                x=list(batch.x[n * nx : (n + 1) * nx]),
                incarnation=getattr(batch, "incarnation", 0),
            )
        )
    return reports


def _one_ready(reports: list[Any]) -> list[Any]:
    """The READY and tick reports, a READY repeated before the start taken once (an agent
    repeats it every START_REPORT_S until tick 0: a slow start recorded two)."""
    kept: list[Any] = []
    for m in reports:
        if m.tick < -1:
            continue
        again = m.tick == -1 and kept and kept[-1].tick == -1
        if again and getattr(m, "incarnation", 0) == getattr(kept[-1], "incarnation", 0):
            continue
        kept.append(m)
    return kept


@dataclass
class Recording:
    """Everything in one bag, decoded; ``messages[topic]`` in file order."""

    path: Path
    run: RunRecord
    result: ResultRecord | None
    messages: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))
    types: dict[str, str] = field(default_factory=dict)
    complete: bool = False
    read_error: str | None = None

    @property
    def ended_normally(self) -> bool:
        return self.complete and bool(self.result) and self.result.get("ended") == "normal"

    def tick_reports(self) -> dict[int, list[Any]]:
        """Per agent, its READY report and one report per completed tick (tick >= -1):
        the FINAL and WAITING reports, which are not states, left out."""
        return {i: _one_ready(msgs) for i, msgs in self.per_agent("telemetry").items()}

    def per_agent(self, kind: str) -> dict[int, list[Any]]:
        """``{agent id: [messages]}`` of the per-agent topics of one kind; for
        ``"telemetry"``, READY, every tick report (batches expanded), WAITING and FINAL."""
        if kind == "telemetry":
            return self._reports()
        return self._topics(kind)

    def _topics(self, kind: str) -> dict[int, list[Any]]:
        found: dict[int, list[Any]] = {i: [] for i in self.run.get("agent_ids", [])}
        for topic, msgs in self.messages.items():
            parsed = agent_topic_id(topic)
            if parsed and parsed[1] == kind:
                found.setdefault(parsed[0], []).extend(msgs)
        return found

    def _reports(self) -> dict[int, list[Any]]:
        h = float(self.run["h"])
        found = self._topics("telemetry")
        for i, batches in self._topics("trajectory").items():
            rows = [r for b in batches for r in expand_trajectory(b, h)]
            found[i] = sorted(
                found.get(i, []) + rows, key=lambda m: m.tick if m.tick >= -1 else _NOT_TICKS
            )
        return found


def mcap_file(path: Path) -> Path:
    """The MCAP file of a bag directory (or ``path`` itself if it is a file)."""
    if path.is_file():
        return path
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise EtocError(f"{path}: not a bag: no .mcap file in it")
    return files[0]


def read_bag(path: str | Path) -> Recording:
    """Decode every message of the bag at ``path`` (a bag directory or an .mcap file)."""
    path = Path(path)
    if not path.exists():
        raise EtocError(f"{path}: no such bag")
    mcap_path = mcap_file(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    meta: dict[str, dict[str, Any]] = {}
    rec = Recording(path=path, run={}, result=None)
    with open(mcap_path, "rb") as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    rec.types[record.topic] = schemas[record.schema_id].name
                    rec.messages.setdefault(record.topic, [])
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    if record.channel_id not in decoders:
                        decoders[record.channel_id] = factory.decoder_for(
                            channel.message_encoding, schemas[channel.schema_id]
                        )
                    rec.messages[channel.topic].append(decoders[record.channel_id](record.data))
                elif isinstance(record, Metadata):
                    meta[record.name] = {k: json.loads(v) for k, v in record.metadata.items()}
                elif isinstance(record, Footer):
                    rec.complete = True
        except (McapError, EOFError, ValueError, KeyError) as exc:
            # A writer killed mid-chunk leaves a torn last record: keep what came before.
            rec.complete = False
            rec.read_error = f"{type(exc).__name__}: {exc}"
    if RUN_METADATA not in meta:
        raise EtocError(f"{mcap_path}: not an etoc bag: no {RUN_METADATA} metadata record")
    rec.run = meta[RUN_METADATA]
    rec.result = meta.get(RESULT_METADATA)
    return rec
