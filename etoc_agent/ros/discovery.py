"""Discovery as the supervisor sees it: through Fast DDS discovery servers
(``ROS_DISCOVERY_SERVER``) or by multicast; what a start-up fault adds when agents were
never found; and the watch on a server ``launch.sh --discovery-server auto`` started.

Under a server a plain client learns only the endpoints of the topics it has endpoints
on, and the intruder check must see every publisher on the domain: so the supervisor
makes itself a super client (Fast DDS reads ``ROS_SUPER_CLIENT`` when the participant is
made). docs/deployment.md#a-discovery-server.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Collection, Mapping
from pathlib import Path

from etoc_agent.runtime.contracts import agent_node_name

__all__ = ["SERVER_ENV", "ServerWatch", "become_super_client", "server_address", "unfound"]

SERVER_ENV = "ROS_DISCOVERY_SERVER"
SUPER_CLIENT_ENV = "ROS_SUPER_CLIENT"
# How often the supervisor looks whether the server it was given the pid of still runs.
SERVER_CHECK_S = 1.0


def server_address(environ: Mapping[str, str] = os.environ) -> str | None:
    """The discovery servers this process is a client of, as given, or None (multicast)."""
    return environ.get(SERVER_ENV, "").strip() or None


def become_super_client() -> None:
    """Before rclpy.init: a client of a server sees the whole graph only as a super client."""
    if server_address():
        os.environ[SUPER_CLIENT_ENV] = "TRUE"


def unfound(
    missing: list[int],
    discovered: Collection[str],
    server: str | None,
    seen: Collection[str] = (),
) -> str:
    """What a start-up fault adds about agents whose nodes DDS does not list now: never
    discovered (blocked multicast, an unreachable server), or ``seen`` before and gone
    since (the process ended, or stopped announcing itself: a frozen or crashed one)."""
    absent = [i for i in missing if agent_node_name(i) not in discovered]
    gone = [i for i in absent if agent_node_name(i) in seen]
    lost = [i for i in absent if i not in gone]
    words = ""
    if gone:
        words += (
            f"; agents {gone} were discovered, then left the graph (their processes "
            "ended, or stopped announcing themselves)"
        )
    if lost and server:
        words += (
            f"; agents {lost} were never discovered through the discovery server {server}"
            " (is it running, and reachable from every host?)"
        )
    elif lost:
        words += (
            f"; agents {lost} were never discovered: multicast discovery found no node of "
            "theirs (blocked between the hosts? --discovery-server, docs/deployment.md)"
        )
    return words


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs; a zombie (exited, not yet reaped by launch.sh) has not."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return False
    return fields[0] != "Z"


class ServerWatch:
    """The server launch.sh started (its pid): once it is gone, ``lost_at`` is the
    simulated time, and ``say`` is told once. The nodes keep the peers they have (DDS
    data goes peer to peer, not through the server), so the run goes on; a node that
    starts afterwards (a respawned agent) finds nobody."""

    def __init__(self, server: str | None, pid: int, say: Callable[[str], None]) -> None:
        self.server, self.pid, self.say = server, pid, say
        self.lost_at: float | None = None
        self.words = ""  # what was said when it was lost
        self._checked = 0.0

    def check(self, now: float, sim_now: float) -> None:
        if not self.pid or self.lost_at is not None or now - self._checked < SERVER_CHECK_S:
            return
        self._checked = now
        if _alive(self.pid):
            return
        self.lost_at = sim_now
        self.words = (
            f"the discovery server at {self.server} (pid {self.pid}) stopped at "
            f"t = {sim_now:.2f} s: the nodes keep the peers they found, but a node that "
            "starts now (a respawned agent) cannot find them"
        )
        self.say(self.words)

    def record(self) -> dict[str, object]:
        """For the result record: where discovery went, and whether its server was lost."""
        if not self.server:
            return {}
        return {"discovery": {"server": self.server, "lost_at_s": self.lost_at}}
