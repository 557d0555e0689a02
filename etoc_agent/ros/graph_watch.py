"""The intruder check: any publisher on an /etoc topic, on /diagnostics, or on an external
plant's sensor or command topic wherever it lives, that the scenario does not account for
is named once (a warning and a RUNNING status note) and kept for the result record.

Apart from the supervisor node because it is its own concern (the ROS graph, not the
messages), with its own pacing (a slice of the topics per second).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.node import Node, NodeNameNonExistentError

from etoc_agent.runtime.contracts import SUPERVISOR_NODE, agent_node_name
from etoc_msgs_schema import (
    DIAGNOSTICS_TOPIC,
    PLAN_TOPIC,
    STATUS_TOPIC,
    TICK_TOPIC,
    TOPIC_PREFIX,
    ack_topic,
    control_topic,
    state_topic,
    telemetry_topic,
    trajectory_topic,
)
from etoc_plant_sim.plan import RunPlan

__all__ = ["GRAPH_CHECK_TOPICS", "GraphWatch", "plant_publishers"]

# Topics one graph check (once a second) counts the publishers of, in turn, for a writer
# of no node: at N = 128 (643 topics) each within 40 s. Counting is dear (7.2 ms for 64
# topics of 640, measured with a probe node beside an N = 128 run), and such a writer's
# messages are rejected and recorded with the publishers seen all the same (recorder.py).
# Every named node's publishers are looked at on every check.
GRAPH_CHECK_TOPICS = 16

# The name the RMW gives a publisher whose node it does not know (yet). A process that
# starts (a respawned agent) announces its endpoints before its node's name, so for a
# moment its publishers have this name (about 20 ms, docs/faults.md): a CI run of the
# respawn test caught it. Such a publisher is named only when it is still unknown this
# long after it was first seen; a raw DDS writer (which never announces a node) stays
# unknown and is named then.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
UNKNOWN_GRACE_S = 5.0


def plant_publishers(plan: RunPlan) -> dict[str, set[str]]:
    """External plants' topics -> who may publish: the plant's node (the stand-in's, or the
    driver the scenario names) on the sensor topic, the agent's node on the command topic."""
    expected: dict[str, set[str]] = {}
    for a in plan.agents:
        link = a.link
        if link.external:
            expected.setdefault(link.state_topic, set()).add(link.publisher)
            expected.setdefault(link.command_topic, set()).add(agent_node_name(a.id))
    return expected


def expected_publishers(ids: list[int]) -> dict[str, set[str]]:
    """Topic -> the node names that may publish on it."""
    mine = {SUPERVISOR_NODE}
    expected = {TICK_TOPIC: mine, STATUS_TOPIC: mine, PLAN_TOPIC: mine, DIAGNOSTICS_TOPIC: mine}
    for i in ids:
        for topic in (state_topic(i), control_topic(i), telemetry_topic(i)):
            expected[topic] = {agent_node_name(i)}
        for topic in (trajectory_topic(i), ack_topic(i)):
            expected[topic] = {agent_node_name(i)}
    return expected


class GraphWatch:
    """``intruders``: topic -> the unexpected publishers seen on it; ``note`` is told each."""

    def __init__(
        self,
        node: Node,
        ids: list[int],
        note: Callable[[str], None],
        plants: dict[str, set[str]] | None = None,
    ) -> None:
        self.node, self.ids, self.note = node, ids, note
        self.expected = {**expected_publishers(ids), **(plants or {})}
        # Watched outside /etoc: the plants' topics, and /diagnostics (the supervisor's).
        self._outside = frozenset(plants or ()) | {DIAGNOSTICS_TOPIC}
        self.intruders: dict[str, list[str]] = {}
        self._last_check = 0.0
        self._turn = 0  # where the next graph check starts in the list of topics
        self._unknown_since: dict[str, float] = {}  # topic -> when an unknown node was seen

    def maybe_check(self, now: float) -> None:
        """At most one check a second (the watchdog runs ten times as often)."""
        if now - self._last_check > 1.0:
            self._last_check = now
            self.check()

    def check(self, every_topic: bool = False) -> None:
        """Report any publisher on a watched topic that the scenario does not account for.

        Every named node's publishers, on every check: one query per node, 5.1 ms for the
        130 nodes of an N = 128 run, where asking 64 topics for their publishers took 24
        ms. A writer of no node shows only in its topic's count: ``GRAPH_CHECK_TOPICS``
        topics are counted per call, in turn (all of them when ``every_topic``, at the
        end), and a count above the nodes' is looked at publisher by publisher."""
        now = time.monotonic()
        owners = self._owners()
        topics = sorted(t for t, _ in self.node.get_topic_names_and_types() if self._watched(t))
        for topic in sorted(t for t in owners if self._watched(t)):
            self._judge(topic, sorted(set(owners[topic])), now)
        if not every_topic and len(topics) > GRAPH_CHECK_TOPICS:
            first = self._turn % len(topics)
            self._turn = first + GRAPH_CHECK_TOPICS
            topics = (topics + topics)[first : first + GRAPH_CHECK_TOPICS]
        for topic in topics:
            if self.node.count_publishers(topic) > len(owners.get(topic, ())):
                names = sorted({p.node_name for p in self.node.get_publishers_info_by_topic(topic)})
                self._judge(topic, names, now)
            else:
                self._unknown_since.pop(topic, None)

    def _watched(self, topic: str) -> bool:
        return topic.startswith(TOPIC_PREFIX + "/") or topic in self._outside

    def _owners(self) -> dict[str, list[str]]:
        """Topic -> the named nodes publishing on it (a node once per publisher entry)."""
        owners: dict[str, list[str]] = {}
        for name, namespace in self.node.get_node_names_and_namespaces():
            try:
                published = self.node.get_publisher_names_and_types_by_node(name, namespace)
            except NodeNameNonExistentError:  # it left the graph since it was listed
                continue
            for topic, _ in published:
                owners.setdefault(topic, []).append(name)
        return owners

    def _judge(self, topic: str, owners: list[str], now: float) -> None:
        """Name who on ``topic`` the scenario does not expect (once each)."""
        expected = self.expected
        strangers = [n for n in owners if n not in expected.get(topic, set())]
        if UNKNOWN_NODE in strangers:
            since = self._unknown_since.setdefault(topic, now)
            if now - since < UNKNOWN_GRACE_S:
                strangers.remove(UNKNOWN_NODE)
        new = [n for n in strangers if n not in self.intruders.get(topic, [])]
        if new:
            self.intruders.setdefault(topic, []).extend(new)
            note = f"unexpected publisher(s) {new} on {topic}" + (
                "" if topic in expected else " (a topic not in the scenario)"
            )
            self.node.get_logger().warning(note)
            self.note(note)
