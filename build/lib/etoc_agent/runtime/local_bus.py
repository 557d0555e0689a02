"""Agents hosted in one process hand each other their broadcasts and acknowledgements.

rclpy has no intra-process transport: a message between two nodes of one process goes
through DDS like any other, and on this machine each delivery costs the receiving
process about 80 us of CPU (``bench/``, a ping-pong with the events executor), more than
a tick of the protocol itself. So a node does not subscribe to the state and ack topics
of in-neighbours that live in its own process; their messages come through here instead,
as rclcpp's intra-process communication does for composed nodes. Everything still goes
out on DDS too, for the recorder and for receivers in other processes.

Deliveries are queued, not made inside the sender's publish: a ring of co-located agents
would otherwise recurse one tick deeper per lap. A receiver whose protocol does not
exist yet (its plan is still on its way) keeps its messages until it has one, as a
transient-local subscription would.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any, NamedTuple

__all__ = ["LocalAck", "LocalBus"]

Handler = Callable[[str, int, Any], None]  # (kind, sender, message)


class LocalAck(NamedTuple):
    """An acknowledgement with the fields of ``Ack.msg``, handed over without bytes."""

    agent_id: int
    tick: int
    seq: int


class LocalBus:
    """The agent nodes of this process, by id, and the messages on their way between them."""

    def __init__(self) -> None:
        self._handlers: dict[int, Handler] = {}
        self._held: dict[int, list[tuple[str, int, Any]]] = {}
        self._queue: deque[tuple[int, str, int, Any]] = deque()
        self.hosted: set[int] = set()

    def host(self, agent_id: int) -> None:
        """Agent ``agent_id`` lives in this process (before any plan arrives)."""
        self.hosted.add(agent_id)
        self._held.setdefault(agent_id, [])

    def listen(self, receiver: int, handler: Handler) -> None:
        """``receiver``'s protocol exists: hand it what its co-located senders post."""
        self._handlers[receiver] = handler
        for kind, sender, msg in self._held.pop(receiver, []):
            self._queue.append((receiver, kind, sender, msg))

    def wants(self, receiver: int, sender: int) -> bool:
        """Whether ``sender``'s messages to ``receiver`` come through here (not DDS)."""
        return sender in self.hosted and receiver in self.hosted

    def post(self, kind: str, sender: int, msg: Any, receivers: list[int]) -> None:
        """Queue ``msg`` for ``receivers`` (the sender's co-located out-neighbours)."""
        for receiver in receivers:
            if receiver in self._handlers:
                self._queue.append((receiver, kind, sender, msg))
            else:
                self._held[receiver].append((kind, sender, msg))

    @property
    def pending(self) -> bool:
        return bool(self._queue)

    def drain(self) -> int:
        """Deliver what is queued now (not what those deliveries post); how many."""
        n = len(self._queue)
        for _ in range(n):
            receiver, kind, sender, msg = self._queue.popleft()
            self._handlers[receiver](kind, sender, msg)
        return n
