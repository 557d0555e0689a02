"""Overload named: the process that fell behind, by how much, and its CPU (no ROS)."""

from __future__ import annotations

from etoc_agent.runtime.overload import OVERLOAD_LAG_S, OverloadWatch, agent_ranges


def test_agent_ranges_are_written_as_runs():
    assert agent_ranges([52, 49, 50, 51, 70, 64]) == "49-52, 64, 70"


def test_a_process_behind_by_more_than_the_bound_is_named_with_its_cpu():
    watch = OverloadWatch()
    for k in range(10):  # process 20 (agents 1-2) keeps up; process 10 (3-4) does not
        t = float(k)
        watch.on_batch(1, 20, t, 0.1 * t, 0.002)
        watch.on_batch(2, 20, t + 0.5, 0.1 * t + 0.05, 0.003)
        watch.on_batch(3, 10, t, 0.95 * t, 0.01 if k < 5 else 0.48)
        watch.on_batch(4, 10, t + 0.5, 0.95 * t + 0.475, 0.2)
    assert watch.sentence() == (
        "overloaded: agents 3-4 (process 2) fell 480 ms behind; that process used 0.95 of a core"
    )
    (episode,) = watch.episodes()
    assert episode["agents"] == [3, 4] and episode["pid"] == 10 and episode["process"] == 2


def test_nothing_is_said_within_the_bound_or_without_a_process_id():
    watch = OverloadWatch()
    watch.on_batch(1, 5, 0.0, 0.1, OVERLOAD_LAG_S)
    watch.on_batch(2, 0, 0.0, 0.0, 10.0)  # a batch from before the field: no process
    assert watch.sentence() is None and watch.episodes() == []
