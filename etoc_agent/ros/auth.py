"""The nodes' side of authenticated traffic: serialize, tag, publish raw; check on receipt.

The keys and the tags are :mod:`etoc_agent.runtime.keys` (no ROS); this module only turns
messages into the bytes those tags cover. Without a keystore (``keystore:=""``, for the
benchmarks' unauthenticated rows) messages go out with empty tags and nothing is checked.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from rclpy.serialization import serialize_message

from etoc_agent.runtime.keys import LinkKeys, load_keystore

__all__ = ["Auth", "load_auth"]


class Auth:
    """Tags for what ``me`` sends, checks for what it receives (``keys`` None: neither)."""

    def __init__(self, keys: LinkKeys | None) -> None:
        self.keys = keys

    @property
    def on(self) -> bool:
        return self.keys is not None

    def seal(self, sender: int, topic: str, msg: Any, receivers: Sequence[int]) -> bytes:
        """The bytes to publish: ``msg`` (a message, or its bytes with empty tags) tagged."""
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        if self.keys is None:
            return data
        return self.keys.seal(sender, topic, data, receivers)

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


def load_auth(run: dict[str, object], mine: Iterable[int], everyone: Iterable[int]) -> Auth:
    """The run's ``keystore`` and ``run_id`` parameters made into an :class:`Auth`."""
    if not run["keystore"]:
        return Auth(None)
    mine = tuple(mine)
    store = load_keystore(str(run["keystore"]), mine, everyone)
    return Auth(LinkKeys(store, mine, str(run["run_id"])))
