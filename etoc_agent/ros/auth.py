"""The nodes' side of authenticated traffic: serialize, tag, publish raw; check on receipt.

The tags are :mod:`etoc_agent.runtime.tags` (no ROS); this module only turns messages into
the bytes those tags cover. A process reads its link keys from the file ``link_keys`` names
(``etoc keys --links``, which ``launch.sh`` runs), or derives them from the keystore.
Without either (``keystore:=""``, for the benchmarks' unauthenticated rows) messages go
out with empty tags and nothing is checked.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from rclpy.serialization import serialize_message

from etoc_agent.runtime.tags import LinkKeys, read_link_file, tail_receivers
from etoc_msgs_schema import cdr

__all__ = ["Auth", "load_auth", "serialized", "type_name", "unsealed"]


class Auth:
    """Tags for what ``me`` sends, checks for what it receives (``keys`` None: neither)."""

    def __init__(self, keys: LinkKeys | None) -> None:
        self.keys = keys

    @property
    def on(self) -> bool:
        return self.keys is not None

    def seal(self, sender: int, topic: str, msg: Any, receivers: Sequence[int]) -> bytes:
        """The bytes to publish: ``msg`` (a message, or its bytes with empty tags) tagged."""
        if isinstance(msg, bytes):
            return msg if self.keys is None else self.keys.seal(sender, topic, msg, receivers)
        if self.keys is None:
            return unsealed(msg)
        return self.keys.seal(sender, topic, unsealed(msg), receivers)

    def check(
        self,
        topic: str,
        raw: bytes,
        sender: int,
        mac_to: Sequence[int],
        receiver: int | None = None,
    ) -> str | None:
        """Why ``raw`` must be dropped, or None (always None without a keystore)."""
        if self.keys is None:
            return None
        return self.keys.check(topic, raw, sender, mac_to, receiver)

    def check_raw(
        self, topic: str, raw: bytes, sender: int, receiver: int | None = None
    ) -> str | None:
        """:meth:`check` before decoding: the tag first, so a forged message costs a tag
        and leaves the reader's queue fast (a flood: docs/security.md)."""
        if self.keys is None:
            return None
        if raw[:2] != cdr.ENCAPSULATION_CDR_LE:
            return f"malformed: not plain little-endian CDR (header {bytes(raw[:4]).hex(' ')})"
        mac_to = tail_receivers(raw)
        if mac_to is None:
            return "malformed: no mac_to and mac of 16-byte tags at its end"
        return self.keys.check(topic, raw, sender, mac_to, receiver)


# rmw_fastrtps sizes a serialized message by an estimate that can exceed its CDR length
# (an empty sequence of 8-byte elements counts its alignment), and serialize_message
# returns the whole buffer: the message, then uninitialised bytes. A marker in ``mac``
# finds the true end, so the tags replace the empty tail and the junk is dropped.
_MARKER = bytes.fromhex("9b3e5f0c7a21d84e6c0f1b2a93d7e548")
_MARKED_TAIL = b"\x00\x00\x00\x00" + len(_MARKER).to_bytes(4, "little") + _MARKER


def unsealed(msg: Any) -> bytes:
    """``msg`` serialized up to its empty ``mac_to`` and ``mac`` (their 8 bytes), exactly."""
    msg.mac_to, msg.mac = [], list(_MARKER)
    data = serialize_message(msg)
    msg.mac = []
    end = data.find(_MARKED_TAIL)
    if end < 0:
        raise ValueError(f"{type(msg).__name__}: no empty mac_to and marked mac at its end")
    return data[:end] + bytes(8)


def type_name(cls: type) -> str:
    """The ROS type name of a generated message class (``etoc_msgs/msg/Tick``)."""
    module = cls.__module__.split(".")
    return f"{module[0]}/msg/{cls.__name__}"


def serialized(msg: Any) -> bytes:
    """``msg``'s CDR bytes, exactly (any type: the message is decoded once to find its end)."""
    data = serialize_message(msg)
    return data[: cdr.cdr_length(type_name(type(msg)), data)]


def load_auth(run: dict[str, object], mine: Iterable[int], everyone: Iterable[int]) -> Auth:
    """The run's ``link_keys`` (or ``keystore``) and ``run_id`` made into an :class:`Auth`."""
    mine = tuple(mine)
    if run.get("link_keys"):  # no key agreement here: cryptography is never imported
        return Auth(read_link_file(str(run["link_keys"]), mine, str(run["run_id"])))
    if not run["keystore"]:
        return Auth(None)
    from etoc_agent.runtime.keys import link_keys, load_keystore

    store = load_keystore(str(run["keystore"]), mine, everyone)
    return Auth(link_keys(store, mine, str(run["run_id"])))
