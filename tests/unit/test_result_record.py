"""The supervisor's result record is built without ROS: every key the bench and tests
read, in the order bags have always had them, and only realtime runs carry the spreads."""

from __future__ import annotations

import dataclasses
import json
import typing

import pytest

from etoc_agent.records.model import ResultRecord, RunEnding, suspicions
from etoc_agent.runtime.watch import AgentWatch, realtime_figures

LOCKSTEP_KEYS = [
    "ended",
    "exit_code",
    "detail",
    "ticks_completed",
    "t_final",
    "wall_seconds",
    "startup_seconds",
    "ready_unix_time",
    "supervisor_cpu_s_ticking",
    "supervisor_rss_mib",
    "links",
    "invalid_messages",
    "gaps_seen_by_recorder",
    "unexpected_publishers",
    "fault",
    "authenticated",
    "rejected_messages",
]


def _ending(code: int = 0, interrupted: bool = False, realtime: bool = False) -> RunEnding:
    return RunEnding(
        code=code,
        detail="run completed",
        interrupted=interrupted,
        ticks_completed=100,
        t_final=1.0,
        wall_seconds=0.5,
        startup_seconds=1.5,
        ready_unix_time=1.7e9,
        cpu_s_ticking=0.25,
        rss_mib_running=80.0,
        rss_mib_end=81.0,
        in_neighbours={1: (2,), 2: (1,)},
        sent={1: 7, 2: 9},
        finals={
            1: {2: {"received": 9, "gaps": 0, "invalid": 0, "injected": 0}},
            2: {1: {"received": 7, "gaps": 0, "invalid": 0, "injected": 0}},
        },
        invalid_messages={},
        gaps_seen_by_recorder={},
        unexpected_publishers={},
        fault=None,
        realtime=_figures() if realtime else None,
        restarts=[{"agent": 2, "incarnation": 1, "t": 0.5}] if realtime else None,
    )


def test_a_lockstep_record_has_every_key_in_order():
    record = _ending().record()
    assert list(record) == LOCKSTEP_KEYS
    assert set(record) <= set(typing.get_type_hints(ResultRecord))
    assert record["supervisor_rss_mib"] == {"running": 80.0, "end": 81.0}
    assert [(link["from"], link["to"], link["accounted"]) for link in record["links"]] == [
        (2, 1, True),
        (1, 2, True),
    ]
    unreported = dataclasses.replace(_ending(), finals={1: _ending().finals[1], 2: None})
    assert [link["accounted"] for link in unreported.record()["links"]] == [True, False]
    json.dumps(record)  # the bag stores it as JSON


def _figures() -> dict:
    """The bounded realtime figures of two agents, as the supervisor's watch makes them."""
    agents = {1: AgentWatch(), 2: AgentWatch()}
    for lag in (0.01, 0.03):
        agents[1].lag.add(lag)
    for skew in (0.001, 0.003):
        agents[2].skew.add(skew)
    return realtime_figures(agents)


def test_a_realtime_record_adds_the_figures_and_the_restarts():
    record = _ending(realtime=True).record()
    assert list(record) == [
        *LOCKSTEP_KEYS,
        "lag_seconds",
        "clock_skew_seconds",
        "realtime",
        "restarts",
    ]
    assert set(record["lag_seconds"]) == {"1"} and set(record["clock_skew_seconds"]) == {"2"}
    assert record["lag_seconds"]["1"]["max"] == 0.03 and record["lag_seconds"]["1"]["count"] == 2
    assert record["realtime"]["lag_s"]["max"] == 0.03
    assert record["restarts"] == [{"agent": 2, "incarnation": 1, "t": 0.5}]
    json.dumps(record)


@pytest.mark.parametrize(("checkpoint_tick", "ended"), [(426, "normal"), (None, "suspect")])
def test_a_restart_without_its_checkpoint_makes_the_run_suspect(checkpoint_tick, ended):
    """The agent's generator state was reset: named, even when every link adds up (its
    in-links' latched history can replay every broadcast it had lost)."""
    restart = {"agent": 2, "incarnation": 1, "t": 0.5, "checkpoint_tick": checkpoint_tick}
    ending = dataclasses.replace(_ending(realtime=True), restarts=[restart])
    record = ending.record()
    assert record["ended"] == ended and all(link["accounted"] for link in record["links"])
    named = "agent 2 restarted without a checkpoint (incarnation 1" in record["detail"]
    assert named == (checkpoint_tick is None), record["detail"]


@pytest.mark.parametrize(
    ("code", "interrupted", "ended"),
    [(0, False, "normal"), (1, False, "fault"), (130, True, "interrupted")],
)
def test_how_the_run_ended(code, interrupted, ended):
    record = _ending(code, interrupted).record()
    assert (record["ended"], record["exit_code"]) == (ended, code)


def test_a_completed_run_that_is_not_clean_is_suspect_not_normal():
    """Rejected or invalid messages, an unaccounted link: exit 3 and each one named."""
    clean = _ending()
    for change, named in (
        ({"invalid_messages": {"/etoc/agent_1/state": 1}}, "1 invalid on /etoc/agent_1/state"),
        ({"finals": {1: clean.finals[1], 2: None}}, "link 1 -> 2: not accounted"),
        (
            {"rejected_messages": {"/etoc/tick": {"count": 2, "reasons": {"no tag": 2}}}},
            "2 rejected on /etoc/tick (no tag x2",
        ),
    ):
        record = dataclasses.replace(clean, **change).record()
        assert (record["ended"], record["exit_code"]) == ("suspect", 3)
        assert named in record["detail"] and record["detail"].startswith("run completed, but")
    assert clean.record()["ended"] == "normal"


def test_an_unaccounted_link_names_its_missing_sequence_numbers():
    """Agent 1 skipped 4-5 of agent 2's broadcasts and never got 9-10 before its FINAL:
    the suspicion names both runs and that agent 2's count shows them sent."""
    base = _ending()
    final = {2: {"received": 5, "gaps": 2, "invalid": 0, "injected": 0, "last_seq": 8}}
    final[2]["missing"] = [[4, 5]]
    ending = dataclasses.replace(base, sent={1: 3, 2: 10}, finals={**base.finals, 1: final})
    record = ending.record()
    link = next(x for x in record["links"] if (x["from"], x["to"]) == (2, 1))
    assert link["missing"] == [[4, 5], [9, 10]] and link["missing_sent"] is True
    assert not link["accounted"]
    (why,) = [s for s in suspicions(record) if s.startswith("link 2 -> 1")]
    assert why == (
        "link 2 -> 1: not accounted: 4 broadcast(s) missing, seq 4-5, 9-10; "
        "agent 2's count (10 sent) shows them sent"
    )
    silent = dataclasses.replace(base, sent={1: 3, 2: 10}, finals={**base.finals, 1: None})
    link = next(x for x in silent.record()["links"] if (x["from"], x["to"]) == (2, 1))
    assert link["missing"] is None
    assert "agent 1 sent no FINAL" in " ".join(suspicions(silent.record()))
