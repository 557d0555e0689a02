"""Authenticated traffic: the keystore, the per-run link keys and the tags on every message.

Every principal (the supervisor, id 0, and each agent) has a static X25519 key pair. The
roster holds the public keys; a host holds the private keys of the principals it runs.
For a run with id ``run_id``, the key of the link ``a -> b`` is

    HKDF-SHA256(X25519(a, b), salt = run_id, info = "etoc link a->b")

which only ``a`` and ``b`` can compute. A message carries one 16-byte tag per receiver
(``mac_to``, ``mac``: the last two fields of every etoc message): keyed BLAKE2b (RFC 7693's
MAC mode; a third of HMAC-SHA256's cost on a short message here) under the link key, over
the topic and every byte of the message before ``mac_to``. So a process without the run's private
keys cannot make a message any receiver takes, an agent's host cannot speak for an agent
it does not host, and nothing from another run (another ``run_id``) passes a check.
Co-located agents hand each other messages in memory and do not check them (one
process, one trust domain). See docs/security.md for the threat model.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
from cryptography.hazmat.primitives.kdf.hkdf import HKDF
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

from etoc_agent.atomic import atomic_dir
from etoc_plant_sim.errors import EtocError

__all__ = [
    "ROSTER",
    "SUPERVISOR_ID",
    "TAG_BYTES",
    "Keystore",
    "LinkKeys",
    "load_keystore",
    "make_keystore",
    "private_key_file",
]

SUPERVISOR_ID = 0
TAG_BYTES = 16
ROSTER = "roster.json"
_FORMAT = "etoc-keystore/1"


def private_key_file(principal: int) -> str:
    return "supervisor.key" if principal == SUPERVISOR_ID else f"agent_{principal}.key"


def _name(principal: int) -> str:
    return "the supervisor" if principal == SUPERVISOR_ID else f"agent {principal}"


def _public_hex(key: X25519PrivateKey) -> str:
    return key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw).hex()


def make_keystore(scenario: str, ids: Sequence[int], out: str | Path) -> Path:
    """Write a fresh keystore for agents ``ids`` and the supervisor; it appears whole or not.

    Private keys are files of mode 0600 (64 hex digits); the roster is public.
    """
    out = Path(out)
    if out.exists():
        raise EtocError(f"{out}: exists already (a keystore is never overwritten)")
    with atomic_dir(out) as tmp:
        os.chmod(tmp, 0o700)
        roster: dict[str, object] = {"format": _FORMAT, "scenario": scenario, "keys": {}}
        for principal in [SUPERVISOR_ID, *ids]:
            key = X25519PrivateKey.generate()
            path = tmp / private_key_file(principal)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(key.private_bytes_raw().hex() + "\n")
            roster["keys"][str(principal)] = _public_hex(key)  # type: ignore[index]
        (tmp / ROSTER).write_text(json.dumps(roster, indent=1) + "\n")
    return out


@dataclass
class Keystore:
    """The roster's public keys and the private keys this host holds."""

    path: Path
    public: dict[int, X25519PublicKey]
    private: dict[int, X25519PrivateKey] = field(default_factory=dict)


def load_keystore(path: str | Path, mine: Iterable[int], everyone: Iterable[int]) -> Keystore:
    """The keystore at ``path`` with the private keys of ``mine``; one-line errors.

    Refuses a roster that lacks any of ``everyone``, a private key file that is missing,
    unreadable, readable by others, or whose public key is not the roster's.
    """
    path = Path(path)
    roster_file = path / ROSTER
    try:
        roster = json.loads(roster_file.read_text())
        if roster.get("format") != _FORMAT:
            raise ValueError(f"format {roster.get('format')!r}, expected {_FORMAT!r}")
        public = {
            int(k): X25519PublicKey.from_public_bytes(bytes.fromhex(v))
            for k, v in roster["keys"].items()
        }
    except OSError as exc:
        raise EtocError(f"{roster_file}: cannot read the roster ({exc.strerror})") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise EtocError(f"{roster_file}: not an etoc roster ({exc})") from None
    missing = [p for p in everyone if p not in public]
    if missing:
        raise EtocError(f"{roster_file}: keys: no public key for {_name(missing[0])}")
    store = Keystore(path, public)
    for principal in mine:
        key_file = path / private_key_file(principal)
        try:
            if os.stat(key_file).st_mode & 0o077:
                raise EtocError(f"{key_file}: readable by others (chmod 600 {key_file})")
            key = X25519PrivateKey.from_private_bytes(bytes.fromhex(key_file.read_text().strip()))
        except OSError as exc:
            raise EtocError(
                f"{key_file}: cannot read the private key of {_name(principal)} ({exc.strerror})"
            ) from None
        except ValueError:
            raise EtocError(f"{key_file}: not an X25519 private key (64 hex digits)") from None
        if _public_hex(key) != public[principal].public_bytes(Encoding.Raw, PublicFormat.Raw).hex():
            raise EtocError(f"{key_file}: does not match the roster's key for {_name(principal)}")
        store.private[principal] = key
    return store


_U32 = struct.Struct("<I")


_blake2b = hashlib.blake2b  # keyed: RFC 7693's MAC mode


class LinkKeys:
    """One principal's view of a run's links: tags what it sends, checks what it receives."""

    def __init__(self, store: Keystore, me: Iterable[int], run_id: str) -> None:
        if not run_id:
            raise EtocError("run_id: required with a keystore (launch.sh makes one per run)")
        self.store = store
        self.me = tuple(me)
        self._salt = run_id.encode()
        self._keys: dict[tuple[int, int], bytes] = {}
        self._seals: dict[tuple[int, str, tuple[int, ...]], tuple[bytes, bytes, list[bytes]]] = {}
        self._checks: dict[tuple[str, int, int], tuple[bytes, bytes]] = {}

    def key(self, sender: int, receiver: int) -> bytes:
        """The link key ``sender -> receiver`` of this run (one end must be ours)."""
        got = self._keys.get((sender, receiver))
        if got is None:
            mine, other = (sender, receiver) if sender in self.store.private else (receiver, sender)
            shared = self.store.private[mine].exchange(self.store.public[other])
            got = HKDF(
                hashes.SHA256(), 32, self._salt, f"etoc link {sender}->{receiver}".encode()
            ).derive(shared)
            self._keys[(sender, receiver)] = got
        return got

    def _sealing(self, sender: int, topic: str, receivers: Sequence[int]):
        """What tagging ``sender``'s messages on ``topic`` for ``receivers`` needs, made once:
        the topic's prefix, the mac_to and mac length fields, the link keys."""
        plan = self._seals.get((sender, topic, tuple(receivers)))
        if plan is None:
            n = len(receivers)
            head = struct.pack(f"<I{n}II", n, *receivers, n * TAG_BYTES)
            keys = [self.key(sender, r) for r in receivers]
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
            return "no tag" if not mac_to else f"no tag for {_name(self.me[0])}"
        plan = self._checks.get((topic, sender, receiver))
        if plan is None:
            if sender not in self.store.public:
                return f"{_name(sender)} is not in the roster"
            plan = (topic.encode() + b"\0", self.key(sender, receiver))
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
