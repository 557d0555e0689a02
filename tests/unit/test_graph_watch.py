"""The intruder check's grace for a publisher the graph cannot name yet.

The graph is a stand-in: the moment a real respawned process's publishers are unknown
lasts about 20 ms (docs/faults.md) and cannot be produced on demand; the graph calls
are the ones ``GraphWatch`` makes of its node, answered from one table (topic -> the names
of its publishers, ``_NODE_NAME_UNKNOWN_`` for a writer of no node)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from etoc_agent.ros import graph_watch
from etoc_agent.ros.graph_watch import UNKNOWN_GRACE_S, UNKNOWN_NODE, GraphWatch


class Graph:
    def __init__(self) -> None:
        self.publishers: dict[str, list[str]] = {}
        self.warnings: list[str] = []
        self.info_asked: list[str] = []

    def get_topic_names_and_types(self):
        return [(t, ["etoc_msgs/msg/StateBroadcast"]) for t in self.publishers]

    def get_publishers_info_by_topic(self, topic):
        self.info_asked.append(topic)
        return [SimpleNamespace(node_name=n) for n in self.publishers[topic]]

    def count_publishers(self, topic):
        return len(self.publishers.get(topic, []))

    def get_node_names_and_namespaces(self):
        names = {n for owners in self.publishers.values() for n in owners} - {UNKNOWN_NODE}
        return [(n, "/") for n in sorted(names)]

    def get_publisher_names_and_types_by_node(self, name, namespace):
        return [(t, ["x"]) for t, owners in self.publishers.items() if name in owners]

    def get_logger(self):
        return SimpleNamespace(warning=self.warnings.append)


@pytest.fixture
def clock(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(graph_watch.time, "monotonic", lambda: now[0])
    return now


def test_a_publisher_unknown_for_a_moment_is_not_named(clock):
    graph, notes = Graph(), []
    watch = GraphWatch(graph, [1], notes.append)
    graph.publishers["/etoc/agent_1/state"] = ["etoc_agent_1", UNKNOWN_NODE]
    watch.check()
    clock[0] += 1.0
    graph.publishers["/etoc/agent_1/state"] = ["etoc_agent_1"]  # its name arrived
    watch.check()
    clock[0] += UNKNOWN_GRACE_S
    graph.publishers["/etoc/agent_1/state"] = ["etoc_agent_1", UNKNOWN_NODE]  # another one
    watch.check(every_topic=True)
    assert watch.intruders == {} and notes == []


def test_a_publisher_that_stays_unknown_is_named_and_a_named_stranger_at_once(clock):
    graph, notes = Graph(), []
    watch = GraphWatch(graph, [1], notes.append)
    graph.publishers["/etoc/agent_1/state"] = ["etoc_agent_1", UNKNOWN_NODE]
    graph.publishers["/etoc/agent_1/control"] = ["etoc_agent_1", "mallory"]
    watch.check()
    assert watch.intruders == {"/etoc/agent_1/control": ["mallory"]}
    clock[0] += UNKNOWN_GRACE_S
    watch.check()
    assert watch.intruders["/etoc/agent_1/state"] == [UNKNOWN_NODE]
    assert len(notes) == 2 and len(graph.warnings) == 2


def test_at_scale_a_named_stranger_is_named_on_the_first_check_and_a_nameless_one_in_turn(clock):
    """N = 128: 643 topics. A named node's publishers are all looked at on every check; a
    writer of no node shows in its topic's count, which is taken 64 topics a check."""
    ids = list(range(1, 129))
    graph, notes = Graph(), []
    watch = GraphWatch(graph, ids, notes.append)
    for topic, nodes in graph_watch.expected_publishers(ids).items():
        graph.publishers[topic] = sorted(nodes)
    graph.publishers["/etoc/agent_128/trajectory"].append("mallory")
    graph.publishers["/etoc/agent_127/ack"].append(UNKNOWN_NODE)
    watch.check()
    assert watch.intruders == {"/etoc/agent_128/trajectory": ["mallory"]}
    assert graph.info_asked == []  # every count on the first slice matched the nodes'
    sweep = len(graph.publishers) // graph_watch.GRAPH_CHECK_TOPICS + 1  # checks a sweep takes
    for _ in range(sweep):
        watch.check()
    assert "/etoc/agent_127/ack" not in watch.intruders  # first seen: its grace begins
    clock[0] += UNKNOWN_GRACE_S
    for _ in range(sweep):
        watch.check()
    assert watch.intruders["/etoc/agent_127/ack"] == [UNKNOWN_NODE]
    assert graph.info_asked and set(graph.info_asked) == {"/etoc/agent_127/ack"}
