"""The /diagnostics rules (runtime/health.py) and the discovery helpers (ros/discovery.py)."""

from __future__ import annotations

import subprocess

import pytest

from etoc_agent.runtime.health import (
    ERROR,
    OK,
    WARN,
    AgentFacts,
    HealthLog,
    HealthRules,
    agent_level,
    run_level,
)

RULES = HealthRules(agent_timeout=5.0)


def test_silence_warns_after_a_second_and_is_an_error_at_the_agent_timeout():
    assert agent_level(AgentFacts(silent_s=0.9), RULES)[0] == OK
    level, words = agent_level(AgentFacts(silent_s=1.2), RULES)
    assert level == WARN and "silent for 1.2 s" in words
    assert agent_level(AgentFacts(silent_s=5.0), RULES)[0] == ERROR


def test_an_agent_not_heard_from_yet_is_starting_until_the_startup_bound():
    assert agent_level(AgentFacts(silent_s=3.0, heard=False), RULES) == (OK, "starting")
    level, words = agent_level(AgentFacts(silent_s=11.0, heard=False), RULES)
    assert level == WARN and "not heard from" in words


@pytest.mark.parametrize(
    ("facts", "words"),
    [
        (AgentFacts(silent_s=0.1, lag_s=0.2), "lag by 200 ms"),
        (AgentFacts(silent_s=0.1, rejected_age_s=2.0), "rejected 2 s ago"),
        (AgentFacts(silent_s=0.1, sample_age_s=0.3, sensor_timeout=0.5), "0.30 s old"),
        (AgentFacts(silent_s=0.1, rejoining=1), "restarted (incarnation 1), not running"),
    ],
)
def test_each_warning_rule_names_itself(facts, words):
    level, said = agent_level(facts, RULES)
    assert level == WARN and words in said


def test_what_is_past_its_bound_no_longer_warns():
    assert agent_level(AgentFacts(silent_s=0.1, lag_s=0.01), RULES)[0] == OK
    assert agent_level(AgentFacts(silent_s=0.1, rejected_age_s=30.0), RULES)[0] == OK
    assert (
        agent_level(AgentFacts(silent_s=0.1, sample_age_s=0.2, sensor_timeout=0.5), RULES)[0] == OK
    )


def test_an_agent_the_fault_names_is_an_error():
    assert agent_level(AgentFacts(silent_s=0.0, named_in_fault=True), RULES)[0] == ERROR


def test_realtime_silence_outlasts_a_batch_period():
    """A realtime agent says nothing between batches (1 simulated second): at a real-time
    factor of 1 a second's silence is normal, and warns only after 1.5 periods."""
    assert HealthRules.for_run(True, 5.0, 1.0).silent_warn_s == 1.0
    assert HealthRules.for_run(False, 5.0, 1.0).silent_warn_s == 1.5
    assert HealthRules.for_run(False, 5.0, 4.0).silent_warn_s == 1.0
    assert HealthRules.for_run(False, 1.0, 0.1).silent_warn_s == 1.0  # agent_timeout / 4


def test_the_run_level_follows_its_agents_its_concerns_and_its_ending():
    assert run_level({1: OK, 2: OK}, None, [], None, RULES) == (OK, "running")
    assert run_level({1: OK, 2: WARN}, None, [], None, RULES) == (WARN, "agents [2] not OK")
    assert run_level({1: OK}, None, ["discovery server x lost"], None, RULES)[0] == WARN
    assert run_level({1: OK}, None, [], 12.0, RULES)[0] == WARN
    assert run_level({1: OK}, (1, "agent 1 stopped"), [], None, RULES)[0] == ERROR
    assert run_level({1: OK}, (3, "not clean"), [], None, RULES)[0] == WARN
    assert run_level({1: OK}, (0, "run completed"), [], None, RULES) == (OK, "ended: run completed")


def test_the_log_keeps_each_worst_level_and_when_it_began():
    log = HealthLog()
    log.note("etoc/agent_1", OK, 0.0, "running")
    log.note("etoc/agent_1", WARN, 2.5, "silent for 1.1 s")
    log.note("etoc/agent_1", WARN, 3.0, "silent for 1.6 s")  # not worse: the start stays
    log.note("etoc/agent_1", OK, 4.0, "running")
    assert log.record() == {
        "etoc/agent_1": {"worst": "WARN", "since_s": 2.5, "message": "silent for 1.1 s"}
    }


def test_agents_never_discovered_are_named_with_the_way_discovery_went():
    from etoc_agent.ros.discovery import unfound

    assert unfound([1, 2], {"etoc_agent_1", "etoc_agent_2"}, None) == ""
    text = unfound([1, 2], {"etoc_agent_1"}, None)
    assert "agents [2] were never discovered" in text and "multicast" in text
    text = unfound([1, 2], set(), "10.0.0.1:11811")
    assert "agents [1, 2]" in text and "discovery server 10.0.0.1:11811" in text
    # Seen during the start-up and gone now: they left, they were not lost.
    text = unfound([1, 2, 3], {"etoc_agent_1"}, None, {"etoc_agent_1", "etoc_agent_2"})
    assert "agents [2] were discovered, then left the graph" in text
    assert "agents [3] were never discovered" in text and "[2, 3]" not in text


def test_the_server_watch_names_a_server_that_exited_once():
    from etoc_agent.ros.discovery import ServerWatch

    said: list[str] = []
    server = subprocess.Popen(["sleep", "30"])
    watch = ServerWatch("127.0.0.1:20000", server.pid, said.append)
    try:
        watch.check(10.0, 1.0)
        assert watch.lost_at is None and not said
        server.kill()
        server.wait()
        watch.check(10.5, 1.5)  # within a second of the last look: not looked at yet
        assert watch.lost_at is None
        watch.check(11.5, 2.0)
        watch.check(13.0, 3.0)
    finally:
        server.kill()
    assert watch.lost_at == 2.0 and len(said) == 1
    assert "127.0.0.1:20000" in said[0] and "respawned agent" in said[0]
    assert watch.record() == {"discovery": {"server": "127.0.0.1:20000", "lost_at_s": 2.0}}
    assert ServerWatch(None, 0, said.append).record() == {}
