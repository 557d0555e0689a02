"""The intruder check's grace for a publisher the graph cannot name yet.

The graph is a stand-in: the moment a real respawned process's publishers are unknown
lasts about 20 ms (docs/faults.md) and cannot be produced on demand; the graph calls
are the three ``GraphWatch`` makes of its node."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from etoc_agent.ros import graph_watch
from etoc_agent.ros.graph_watch import UNKNOWN_GRACE_S, UNKNOWN_NODE, GraphWatch


class Graph:
    def __init__(self) -> None:
        self.publishers: dict[str, list[str]] = {}
        self.warnings: list[str] = []

    def get_topic_names_and_types(self):
        return [(t, ["etoc_msgs/msg/StateBroadcast"]) for t in self.publishers]

    def get_publishers_info_by_topic(self, topic):
        return [SimpleNamespace(node_name=n) for n in self.publishers[topic]]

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
