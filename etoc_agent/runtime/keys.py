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

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
from cryptography.hazmat.primitives.kdf.hkdf import HKDF
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

from etoc_agent.atomic import atomic_dir
from etoc_agent.runtime.tags import LINKS_FORMAT, SUPERVISOR_ID, TAG_BYTES, LinkKeys, principal_name
from etoc_plant_sim.errors import EtocError

__all__ = [
    "ROSTER",
    "SUPERVISOR_ID",
    "TAG_BYTES",
    "Keystore",
    "LinkKeys",
    "derive_link_key",
    "link_keys",
    "load_keystore",
    "make_keystore",
    "private_key_file",
    "write_link_file",
]

ROSTER = "roster.json"
_FORMAT = "etoc-keystore/1"


def private_key_file(principal: int) -> str:
    return "supervisor.key" if principal == SUPERVISOR_ID else f"agent_{principal}.key"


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
        raise EtocError(f"{roster_file}: keys: no public key for {principal_name(missing[0])}")
    store = Keystore(path, public)
    for principal in mine:
        key_file = path / private_key_file(principal)
        try:
            if os.stat(key_file).st_mode & 0o077:
                raise EtocError(f"{key_file}: readable by others (chmod 600 {key_file})")
            key = X25519PrivateKey.from_private_bytes(bytes.fromhex(key_file.read_text().strip()))
        except OSError as exc:
            raise EtocError(
                f"{key_file}: cannot read the private key of {principal_name(principal)} "
                f"({exc.strerror})"
            ) from None
        except ValueError:
            raise EtocError(f"{key_file}: not an X25519 private key (64 hex digits)") from None
        if _public_hex(key) != public[principal].public_bytes(Encoding.Raw, PublicFormat.Raw).hex():
            raise EtocError(
                f"{key_file}: does not match the roster's key for {principal_name(principal)}"
            )
        store.private[principal] = key
    return store


def derive_link_key(store: Keystore, run_id: str, sender: int, receiver: int) -> bytes:
    """The link key ``sender -> receiver`` of run ``run_id`` (one end's private key held)."""
    mine, other = (sender, receiver) if sender in store.private else (receiver, sender)
    shared = store.private[mine].exchange(store.public[other])
    info = f"etoc link {sender}->{receiver}".encode()
    return HKDF(hashes.SHA256(), 32, run_id.encode(), info).derive(shared)


def link_keys(store: Keystore, me: Iterable[int], run_id: str) -> LinkKeys:
    """``me``'s tags and checks, deriving each link key from ``store`` when first needed."""

    def derive(sender: int, receiver: int) -> bytes | None:
        if sender not in store.public or receiver not in store.public:
            return None
        return derive_link_key(store, run_id, sender, receiver)

    return LinkKeys(derive, me, run_id)


def write_link_file(
    store: Keystore, run_id: str, mine: Sequence[int], peers: Mapping[int, Iterable[int]], out: Path
) -> Path:
    """The link keys ``mine`` need in run ``run_id`` (both directions with each of
    ``peers[i]``), as a 0600 file an agent process reads instead of the keystore: so the
    key agreement (and ``cryptography``, 11 MiB) stays out of the agent processes."""
    if not run_id:
        raise EtocError("run_id: required with a keystore (launch.sh makes one per run)")
    links: dict[str, str] = {}
    for i in mine:
        for j in peers[i]:
            for a, b in ((i, j), (j, i)):
                links.setdefault(f"{a}->{b}", derive_link_key(store, run_id, a, b).hex())
    body = {"format": LINKS_FORMAT, "run_id": run_id, "agents": list(mine), "links": links}
    tmp = out.with_name(out.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(body, f)
    os.replace(tmp, out)
    return out
