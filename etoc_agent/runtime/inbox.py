"""What an agent has received from each in-neighbour, validated and accounted per link.

A state message reaches the generator only through here. It is dropped, counted and
named when its agent id does not match its topic, its sequence number repeats or goes
backwards, or it carries NaN or infinity. Gaps in the sequence numbers are counted per
link. Broadcasts are kept by sequence number, so a lockstep tick uses exactly the one it
announces, never a later one that arrived early.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from etoc_agent.runtime.faults import Fault

__all__ = ["MISSING_RANGES", "Inbox", "LinkCounters"]

MISSING_RANGES = 8  # skipped sequence numbers kept per link, as ranges (bounded: a flood)


@dataclass
class LinkCounters:
    """Per link ``sender -> this agent``."""

    received: int = 0  # valid broadcasts taken in
    gaps: int = 0  # sequence numbers skipped (lost on the way)
    invalid: int = 0  # dropped: unauthenticated, wrong id, repeat/backwards, non-finite
    injected: int = 0  # dropped on purpose by a fault
    last_seq: int = 0
    reasons: dict[str, int] = field(default_factory=dict)
    # The first MISSING_RANGES runs of skipped sequence numbers, (first, last): a link
    # that is not accounted names them (records/model.py).
    missing: list[tuple[int, int]] = field(default_factory=list)
    # The sender's incarnation (a respawned sender counts on from 1 more): messages are
    # ordered by (incarnation, seq), so its new sequence numbers are no gap or repeat.
    incarnation: int = 0
    restarts: int = 0  # new incarnations of the sender seen on this link
    # A receiver resumed from a checkpoint: what it had taken in by then, (incarnation,
    # seq). The latched history replays those; they are neither counted nor invalid.
    replay_upto: tuple[int, int] | None = None
    # A receiver respawned without a checkpoint: its counts died with it, so the first
    # broadcast it takes in is the new baseline (no gap counted for what came before).
    rebase: bool = False


class Inbox:
    """Broadcasts of the in-neighbours of one agent."""

    def __init__(
        self, neighbours: tuple[int, ...], fault: Fault | None = None, keep_values: bool = True
    ) -> None:
        self.keep_values = keep_values
        self.links = {j: LinkCounters() for j in neighbours}
        self._values: dict[int, dict[int, tuple[int, float, float]]] = {j: {} for j in neighbours}
        self._lost: dict[int, set[int]] = {j: set() for j in neighbours}
        self._drop = None
        self._delay = {}
        if fault is not None and fault.kind == "drop":
            self._drop = (fault.sender, fault.probability, random.Random(fault.seed))
        if fault is not None and fault.kind == "delay":
            self._delay = {fault.sender: fault.delay_ticks}

    def offer(
        self,
        topic_sender: int,
        agent_id: int,
        seq: int,
        tick: int,
        z: float,
        v: float,
        incarnation: int = 0,
    ):
        """Take in one message from ``topic_sender``'s topic; returns why it was dropped."""
        link = self.links[topic_sender]
        reason = None
        if link.replay_upto is not None and agent_id == topic_sender:
            if (incarnation, seq) <= link.replay_upto:
                return None  # taken in before this receiver's checkpoint: already counted
            link.replay_upto = None
        if agent_id == topic_sender and incarnation > link.incarnation:
            # A respawned sender: its sequence numbers count on from its own checkpoint.
            link.incarnation = incarnation
            link.restarts += 1
            link.last_seq = seq - 1
            self._values[topic_sender].clear()
        if agent_id != topic_sender:
            reason = f"agent id {agent_id} on agent {topic_sender}'s topic"
        elif incarnation < link.incarnation:
            reason = f"incarnation {incarnation} after {link.incarnation}"
        elif seq <= link.last_seq:
            reason = f"sequence number {seq} after {link.last_seq}"
        elif not (math.isfinite(z) and math.isfinite(v)):
            reason = f"non-finite value (z = {z}, v = {v})"
        if reason is not None:
            link.invalid += 1
            kind = reason.split(" ", 1)[0]
            link.reasons[kind] = link.reasons.get(kind, 0) + 1
            return reason
        if link.rebase:
            link.rebase = False
        elif seq > link.last_seq + 1:
            link.gaps += seq - link.last_seq - 1
            if len(link.missing) < MISSING_RANGES:
                link.missing.append((link.last_seq + 1, seq - 1))
        link.last_seq = seq
        drop = self._drop
        if drop is not None and drop[0] == topic_sender and seq > 1 and drop[2].random() < drop[1]:
            link.injected += 1
            self._lost[topic_sender].add(seq)
            return None
        link.received += 1
        if self.keep_values:
            self._values[topic_sender][seq] = (tick, z, v)
        return None

    def reject(self, topic_sender: int, kind: str) -> None:
        """Count a message from ``topic_sender``'s topic that failed its authentication
        check: it never reached :meth:`offer`, so it moved no sequence number."""
        link = self.links[topic_sender]
        link.invalid += 1
        link.reasons[kind] = link.reasons.get(kind, 0) + 1

    def value(self, j: int, upto_seq: int, k: int) -> tuple[float, float] | None:
        """``(z, v)`` of ``j`` in effect on tick ``k`` given its announced latest ``upto_seq``.

        ``None`` while a broadcast up to ``upto_seq`` is still on its way. With a fault,
        a dropped broadcast leaves the previous one in effect, and a delayed link only
        counts broadcasts made at least ``D`` ticks before ``t_k``.
        """
        if self.links[j].last_seq < upto_seq:
            return None
        delay = self._delay.get(j, 0)
        values = self._values[j]
        if not values:  # respawned without a checkpoint: nothing taken in yet
            return None
        for seq in range(upto_seq, 0, -1):
            got = values.get(seq)
            if got is not None and got[0] <= k - delay:
                return got[1], got[2]
        first = values[min(values)]
        return first[1], first[2]

    def in_effect(self, k: int) -> dict[int, tuple[float, float]] | None:
        """Realtime: ``(z, v)`` of every in-neighbour in effect on tick ``k``, whatever has
        arrived (and is due, under a delay), in their order; None while one has nothing
        yet (respawned: its broadcast is on its way). One call a tick, not one a link."""
        out = {}
        links, delay = self.links, self._delay
        for j, values in self._values.items():
            last = links[j].last_seq
            got = values.get(last)
            if got is not None and got[0] <= k - delay.get(j, 0):  # the common case
                out[j] = (got[1], got[2])
                continue
            zv = self.value(j, last, k)
            if zv is None:
                return None
            out[j] = zv
        return out

    def prune_all(self, k: int) -> None:
        """:meth:`prune` of every in-neighbour after tick ``k``."""
        for j, values in self._values.items():
            if len(values) >= 2:
                self.prune(j, k)

    def newest(self, j: int) -> tuple[int, float, float] | None:
        """``(tick, z, v)`` of the newest broadcast of ``j`` taken in (a checkpoint's)."""
        values = self._values[j]
        return values[max(values)] if values else None

    def put(self, j: int, seq: int, tick: int, z: float, v: float) -> None:
        """A broadcast of ``j`` restored from a checkpoint (already counted)."""
        self._values[j][seq] = (tick, z, v)
        link = self.links[j]
        link.replay_upto = (link.incarnation, link.last_seq)

    def has_first(self) -> bool:
        return not self.without_first()

    def without_first(self) -> tuple[int, ...]:
        """The in-neighbours whose first broadcast has not come (before the start)."""
        return tuple(j for j in self._values if 1 not in self._values[j])

    def prune(self, j: int, k: int) -> None:
        """Forget what no tick after ``k`` can use: all but the newest broadcast due by then."""
        values = self._values[j]
        if len(values) < 2:  # the common case, every tick: nothing to forget
            return
        due = k + 1 - self._delay.get(j, 0)
        keep = max((seq for seq, got in values.items() if got[0] <= due), default=None)
        if keep is not None:
            for seq in [s for s in values if s < keep]:
                del values[seq]

    def missing(self, announced: dict[int, int]) -> list[int]:
        """In-neighbours whose announced broadcast has not arrived yet."""
        return [j for j in self.links if self.links[j].last_seq < announced[j]]
