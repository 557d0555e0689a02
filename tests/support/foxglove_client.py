"""A Foxglove WebSocket client of our own, speaking the protocol as the app does
(https://github.com/foxglove/ws-protocol): the server's info and advertised channels as
JSON text, subscriptions by channel id, messages as binary frames (opcode 1, the
subscription id, a log time, the payload)."""

from __future__ import annotations

import json
import socket
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

__all__ = ["FoxgloveClient"]

# The SDK's server takes only its own name for the protocol (0.30: an HTTP 400 for the
# older "foxglove.websocket.v1").
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


@dataclass
class FoxgloveClient:
    """``receive_buffer`` (bytes) and ``max_queue`` (frames) bound what it takes in while it
    does not read: a viewer that stops reading then pushes back on the server."""

    url: str
    receive_buffer: int | None = None
    max_queue: int = 16
    server_info: dict[str, Any] | None = None
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  # topic -> channel
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)  # (ns, cdr)

    def __post_init__(self) -> None:
        host, port = self.url.removeprefix("ws://").split("/")[0].rsplit(":", 1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if self.receive_buffer is not None:  # before connecting: the window is agreed then
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.receive_buffer)
        try:
            sock.settimeout(10)
            sock.connect((host, int(port)))
            sock.settimeout(None)
            # What ``with connect(...) as ws`` does; close() leaves it (the plain call is
            # websockets' deprecated form).
            self._connection = connect(
                self.url, sock=sock, subprotocols=[SUBPROTOCOL], open_timeout=10,
                max_size=None, max_queue=self.max_queue,
            )  # fmt: skip
            self.ws = self._connection.__enter__()
        except BaseException:
            sock.close()
            raise
        self._subscribed: dict[int, str] = {}
        self.closed = False

    def pump(self, timeout: float = 0.1) -> None:
        """Read what the server sent within ``timeout``; once it has closed, an error."""
        if self.closed:
            raise ConnectionError(f"{self.url}: the server has closed the connection")
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            except ConnectionClosed:  # the run ended: the server went with it
                self.closed = True
                return
            if isinstance(frame, str):
                self._control(json.loads(frame))
            elif frame[0] == MESSAGE_DATA:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = self._subscribed[sub]
                self.messages.setdefault(topic, []).append((log_time, bytes(frame[13:])))

    def _control(self, msg: dict[str, Any]) -> None:
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for channel in msg["channels"]:
                self.channels[channel["topic"]] = channel
        elif msg["op"] == "unadvertise":
            gone = set(msg["channelIds"])
            self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub = len(self._subscribed) + 1
            self._subscribed[sub] = topic
            subs.append({"id": sub, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def close(self) -> None:
        self._connection.__exit__(None, None, None)
