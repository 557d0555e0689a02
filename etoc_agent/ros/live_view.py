"""The live view: the run served over the Foxglove WebSocket protocol while it runs
(``launch.sh --live PORT``), from the supervisor, out of the bytes it records.

Every message the recorder keeps on a served topic goes out as the bag holds it (the
``ros2msg`` schema with its dependencies, the ``cdr`` bytes), so Foxglove decodes it
with ``docs/foxglove/etoc.json`` live as on a bag. Each channel is rate-limited (a token
bucket of one second's worth); what the limit drops is counted. The SDK's server runs in
threads of its own and gives each client a bounded queue that drops that client's oldest
messages when it fills (``message_backlog_size``), so a slow or stuck viewer never holds
the supervisor back: ``log`` only hands bytes over. docs/deployment.md#a-live-view.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from etoc_msgs_schema import definition
from etoc_plant_sim.errors import EtocError

__all__ = ["BACKLOG", "LiveView"]

# Messages queued per client before its oldest are dropped (the SDK's default: 1024).
BACKLOG = 1024


@dataclass
class _Served:
    channel: Any  # foxglove.Channel
    tokens: float
    refilled: float
    sent: int = 0
    dropped: int = 0


class LiveView:
    """A Foxglove WebSocket server on ``host:port`` for the topics ``served``."""

    def __init__(self, host: str, port: int, rate_hz: float, served: Iterable[str]) -> None:
        if not 1 <= port <= 65535:
            raise EtocError(f"live view: port {port}: expected 1..65535")
        if not rate_hz > 0:
            raise EtocError(f"live view: rate {rate_hz:g}: expected a number > 0 (per second)")
        import foxglove  # only with --live: the SDK's import costs every other run nothing

        self._foxglove = foxglove
        self.host, self.port, self.rate = host, port, float(rate_hz)
        self.served = frozenset(served)
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name="etoc", host=host, port=port, context=self.context,
                message_backlog_size=BACKLOG,
            )  # fmt: skip
        except Exception as exc:  # the SDK raises its own error types: one line, exit 2
            raise EtocError(f"live view: cannot serve on {host}:{port}: {exc}") from None
        self._channels: dict[str, _Served] = {}

    def add_channel(self, topic: str, type_name: str) -> None:
        if topic not in self.served or topic in self._channels:
            return
        fox = self._foxglove
        schema = fox.Schema(name=type_name, encoding="ros2msg", data=definition(type_name).encode())
        channel = fox.Channel(topic, schema=schema, message_encoding="cdr", context=self.context)
        self._channels[topic] = _Served(channel, tokens=max(1.0, self.rate), refilled=0.0)

    def log(self, topic: str, data: bytes, log_time_ns: int) -> None:
        served = self._channels.get(topic)
        if served is None:
            return
        now = time.monotonic()
        burst = max(1.0, self.rate)
        served.tokens = min(burst, served.tokens + (now - served.refilled) * self.rate)
        served.refilled = now
        if served.tokens < 1.0:
            served.dropped += 1
            return
        served.tokens -= 1.0
        served.sent += 1
        served.channel.log(data, log_time=log_time_ns)

    def figures(self) -> dict[str, Any]:
        """For the result record: where it was served, and what went out or was held back."""
        return {
            "host": self.host,
            "port": self.port,
            "rate_hz_per_channel": self.rate,
            "channels": len(self._channels),
            "sent": sum(s.sent for s in self._channels.values()),
            "dropped_by_rate": sum(s.dropped for s in self._channels.values()),
        }

    def close(self) -> None:
        self.server.stop()
