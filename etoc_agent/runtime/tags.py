"""The tags on every message: keyed BLAKE2b under per-run link keys (``hashlib`` only).

Apart from :mod:`etoc_agent.runtime.keys` (the keystore and the X25519 key agreement, which
need ``cryptography``) so that an agent process launched with a link-key file
(:func:`read_link_file`, written by ``etoc keys --links``) never imports it: 11 MiB of
resident memory per process (docs/security.md#where-the-keys-are-agreed).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

from etoc_plant_sim.errors import EtocError

__all__ = [
    "LINKS_FORMAT",
    "SUPERVISOR_ID",
    "TAG_BYTES",
    "LinkKeys",
    "principal_name",
    "read_link_file",
    "tail_receivers",
]

SUPERVISOR_ID = 0
TAG_BYTES = 16
LINKS_FORMAT = "etoc-links/1"
_U32 = struct.Struct("<I")
_blake2b = hashlib.blake2b  # keyed: RFC 7693's MAC mode

# A link key, or None where the run has no such link.
Derive = Callable[[int, int], "bytes | None"]


def principal_name(principal: int) -> str:
    return "the supervisor" if principal == SUPERVISOR_ID else f"agent {principal}"


def tail_receivers(raw: bytes) -> list[int] | None:
    """``mac_to`` read from the end of a serialized message, nothing else decoded; None
    if the bytes end in no ``mac_to`` and ``mac`` of 16-byte tags. What lets a receiver
    drop a forged message for the cost of one tag, before decoding it."""
    size = len(raw)
    for n in range((size - 12) // (4 + TAG_BYTES) + 1):
        end = size - 8 - (4 + TAG_BYTES) * n  # where mac_to's length is
        if (
            _U32.unpack_from(raw, size - 4 - TAG_BYTES * n)[0] == TAG_BYTES * n
            and _U32.unpack_from(raw, end)[0] == n
        ):
            return list(struct.unpack_from(f"<{n}I", raw, end + 4))
    return None


def read_link_file(path: str | Path, mine: Iterable[int], run_id: str) -> LinkKeys:
    """The link keys of a file ``etoc keys --links`` wrote for ``mine`` in run ``run_id``;
    refuses one readable by others, of another run, or for other agents (one line)."""
    path = Path(path)
    try:
        if os.stat(path).st_mode & 0o077:
            raise EtocError(f"{path}: readable by others (chmod 600 {path})")
        body = json.loads(path.read_text())
        if body.get("format") != LINKS_FORMAT:
            raise ValueError(f"format {body.get('format')!r}, expected {LINKS_FORMAT!r}")
        table = {}
        for name, key in body["links"].items():
            a, _, b = name.partition("->")
            table[int(a), int(b)] = bytes.fromhex(key)
        held = set(body["agents"])
    except OSError as exc:
        raise EtocError(f"{path}: cannot read the link keys ({exc.strerror})") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise EtocError(f"{path}: not an etoc link-key file ({exc})") from None
    mine = tuple(mine)
    if body.get("run_id") != run_id:
        raise EtocError(f"{path}: run_id {body.get('run_id')!r}: not this run's ({run_id!r})")
    if missing := [i for i in mine if i not in held]:
        raise EtocError(f"{path}: agents: no keys for {principal_name(missing[0])}")
    return LinkKeys(table, mine, run_id)


class LinkKeys:
    """One principal's view of a run's links: tags what it sends, checks what it receives.

    ``derive(sender, receiver)`` gives a link key (None: the run has no such link); each
    is asked for once.
    """

    def __init__(self, derive: Derive | Mapping, me: Iterable[int], run_id: str) -> None:
        if not run_id:
            raise EtocError("run_id: required with a keystore (launch.sh makes one per run)")
        if isinstance(derive, Mapping):
            table = derive
            derive = lambda sender, receiver: table.get((sender, receiver))  # noqa: E731
        self._derive = derive
        self.me = tuple(me)
        self._keys: dict[tuple[int, int], bytes | None] = {}
        self._seals: dict[tuple[int, str, tuple[int, ...]], tuple[bytes, bytes, list[bytes]]] = {}
        self._checks: dict[tuple[str, int, int], tuple[bytes, bytes]] = {}

    def key(self, sender: int, receiver: int) -> bytes | None:
        """The link key ``sender -> receiver`` of this run (one end must be ours)."""
        if (sender, receiver) not in self._keys:
            self._keys[sender, receiver] = self._derive(sender, receiver)
        return self._keys[sender, receiver]

    def _sealing(self, sender: int, topic: str, receivers: Sequence[int]):
        """What tagging ``sender``'s messages on ``topic`` for ``receivers`` needs, made once:
        the topic's prefix, the mac_to and mac length fields, the link keys."""
        plan = self._seals.get((sender, topic, tuple(receivers)))
        if plan is None:
            n = len(receivers)
            head = struct.pack(f"<I{n}II", n, *receivers, n * TAG_BYTES)
            keys = []
            for r in receivers:
                key = self.key(sender, r)
                if key is None:
                    raise EtocError(f"no link key {sender} -> {r} for this run")
                keys.append(key)
            plan = (topic.encode() + b"\0", head, keys)
            self._seals[(sender, topic, tuple(receivers))] = plan
        return plan

    def tail(self, sender: int, topic: str, covered: bytes, receivers: Sequence[int]) -> bytes:
        """The CDR bytes of ``mac_to`` and ``mac`` for a message whose other bytes are
        ``covered`` (which end 4-aligned: every etoc message's field before mac_to does)."""
        prefix, head, keys = self._sealing(sender, topic, receivers)
        signed = prefix + covered
        return head + b"".join(
            [_blake2b(signed, key=k, digest_size=TAG_BYTES).digest() for k in keys]
        )

    def seal(self, sender: int, topic: str, unsealed: bytes, receivers: Sequence[int]) -> bytes:
        """``unsealed`` (a serialized message with empty mac_to and mac) with its tags."""
        covered = unsealed[:-8]
        return covered + self.tail(sender, topic, covered, receivers)

    def check(
        self,
        topic: str,
        raw: bytes,
        sender: int,
        mac_to: Sequence[int],
        receiver: int | None = None,
    ) -> str | None:
        """Why ``raw`` (as received on ``topic``) is not ``sender``'s to us; None if it is.

        ``mac_to`` is the message's decoded ``mac_to`` field. ``receiver`` checks the tag
        of another receiver instead (the supervisor checking its own topics' messages).
        """
        if receiver is None:
            me = self.me
            # An agent node's keys are its own (``me`` holds one id): a membership test.
            if len(me) == 1:
                receiver = me[0] if me[0] in mac_to else None
            else:
                receiver = next((r for r in mac_to if r in me), None)
        elif receiver not in mac_to:
            receiver = None
        if receiver is None:
            return "no tag" if not mac_to else f"no tag for {principal_name(self.me[0])}"
        plan = self._checks.get((topic, sender, receiver))
        if plan is None:
            key = self.key(sender, receiver)
            if key is None:
                link = f"{principal_name(sender)} -> {principal_name(receiver)}"
                return f"{link}: no such link in this run"
            plan = (topic.encode() + b"\0", key)
            self._checks[(topic, sender, receiver)] = plan
        n = len(mac_to)
        size = len(raw)
        end = size - 8 - (4 + TAG_BYTES) * n
        if end < 4 or _U32.unpack_from(raw, end)[0] != n:
            return "malformed tags"
        start = size - TAG_BYTES * (n - mac_to.index(receiver))
        want = _blake2b(plan[0] + raw[:end], key=plan[1], digest_size=TAG_BYTES).digest()
        if not hmac.compare_digest(want, raw[start : start + TAG_BYTES]):
            return "bad tag (not the sender's, or not this run's)"
        return None
