"""Overload named: the process that fell behind, by how much, and its CPU (no ROS)."""

from __future__ import annotations

from etoc_agent.runtime.overload import OVERLOAD_LAG_S, OverloadWatch, agent_ranges, parse_groups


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


def test_the_launch_groups_name_every_agent_of_a_process_even_those_never_heard():
    """A CI run named "agents 4 (process 1)": agents 1-3 of that process sent no batch
    before the run ended. launch.sh gives the supervisor its groups (agent_processes)."""
    watch = OverloadWatch(groups=parse_groups("1,2,3,4;5,6", [1, 2, 3, 4, 5, 6]))
    watch.on_batch(4, 10, 0.0, 0.5, 0.147)
    watch.on_batch(5, 20, 0.0, 0.1, 0.002)
    (episode,) = watch.episodes()
    assert episode["agents"] == [1, 2, 3, 4] and episode["process"] == 1
    assert watch.sentence().startswith("overloaded: agents 1-4 (process 1) fell 147 ms behind")


def test_launch_groups_are_read_from_their_text():
    assert parse_groups("1,2;3", [1, 2, 3]) == {1: (1, 2), 2: (1, 2), 3: (3,)}
    assert parse_groups("", [1, 2]) == {}
    assert parse_groups("1,9", [1, 2]) == {1: (1,)}  # 9 is not the run's
