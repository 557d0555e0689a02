"""Respawn without DDS: a checkpoint round-trips the agent's state exactly, a resumed
agent continues like the one that died, and receivers order (incarnation, seq)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from etoc_agent.runtime import checkpoint
from etoc_agent.runtime.inbox import Inbox
from etoc_agent.runtime.protocol import READY, AgentProtocol
from etoc_plant_sim.plan import make_step
from tests.support.deploy import FAST
from tests.unit.test_protocol import Wire, _plan


def _realtime_agents(plan, checkpointing: bool = True) -> dict[int, AgentProtocol]:
    return {
        i: AgentProtocol(
            make_step(plan, i), plan.params.n_ticks, "realtime", 5.0, checkpointing=checkpointing
        )
        for i in plan.ids
    }


def test_a_resumed_agent_continues_exactly_as_the_one_that_died(tmp_path):
    """Agent 2's checkpoint (its batches fall on ticks 26, 126, ...: staggered) holds its
    state exactly: an agent 2 resumed from it is where the original is, bit for bit."""
    plan = _plan(FAST, duration=2.0)
    agents = _realtime_agents(plan)
    wire = Wire(agents)
    start = 1000.0
    for i, a in agents.items():
        wire.send(i, a.start(0.0))
    for i, a in agents.items():
        wire.send(i, a.on_tick(wire.tick(0, start_unix=start), 0.0, start))
    for n in range(1, 127):
        for i, a in agents.items():
            wire.send(i, a.on_clock(0.0, start + n * plan.params.h))
    saved = [d for i, k, d in wire.published if i == 2 and k == "checkpoint"][-1]
    path = checkpoint.checkpoint_path(tmp_path, 2)
    checkpoint.write(path, saved)
    data, why = checkpoint.read(path, 2, plan.params.n_ticks, plan.params.h)
    assert data == json.loads(json.dumps(saved)) and "at tick 126" in why
    twin = AgentProtocol(make_step(plan, 2), plan.params.n_ticks, "realtime", 5.0, incarnation=1)
    outs = twin.resume(0.0, data)
    assert [o.kind for o in outs] == ["state", "report"] and outs[-1].data.code == READY
    assert outs[0].data.seq == saved["seq"] + 1  # broadcast at once, under incarnation 1
    original = agents[2]
    assert twin.step.tick == original.step.tick == 126
    assert np.array_equal(twin.step.x, original.step.x) and twin.step.z == original.step.z
    assert twin.comm_events == original.comm_events + 1
    for j, link in original.inbox.links.items():
        got = twin.inbox.links[j]
        assert (got.received, got.gaps, got.last_seq) == (link.received, link.gaps, link.last_seq)
        # The latched history replays what it had: not counted, not invalid.
        assert twin.inbox.offer(j, j, link.last_seq, 0, 1.0, 1.0) is None
        assert got.received == link.received and got.invalid == 0


def test_without_a_checkpoint_the_agent_joins_at_the_current_tick_from_its_initial_state():
    plan = _plan(FAST, duration=2.0)
    fresh = AgentProtocol(make_step(plan, 2), plan.params.n_ticks, "realtime", 5.0, incarnation=1)
    outs = fresh.resume(0.0, None)
    assert [o.kind for o in outs] == ["state", "control", "report"]
    start, h = 1000.0, plan.params.h
    tick = type("T", (), {"stop": False, "start_unix": start, "real_time_factor": 1.0})()
    assert fresh.on_tick(tick, 0.0, start + 0.505) == []  # no neighbour value yet: waits
    assert fresh.step.tick == 50  # joined at the current tick, nothing replayed
    for j in fresh.neighbours:  # the neighbours' latched broadcasts arrive
        seq = 40 + j
        assert fresh.inbox.offer(j, j, seq, 30, 1.0, 0.0) is None
        assert fresh.inbox.links[j].gaps == 0  # a new baseline, not 40 lost broadcasts
    fresh.on_clock(0.0, start + 0.5151)
    assert fresh.step.tick == 51 and fresh.next_due() == pytest.approx(start + 52 * h)


def test_receivers_order_incarnation_then_seq():
    box = Inbox((1,))
    for seq in (1, 2, 3, 4):
        assert box.offer(1, 1, seq, seq, float(seq), 0.0) is None
    assert box.offer(1, 1, 3, 5, 9.0, 0.0, incarnation=1) is None  # respawned at seq 2
    assert box.offer(1, 1, 4, 6, 9.5, 0.0, incarnation=1) is None
    assert "incarnation 0 after 1" in box.offer(1, 1, 5, 7, 0.0, 0.0, incarnation=0)
    link = box.links[1]
    assert (link.received, link.gaps, link.invalid, link.restarts) == (6, 0, 1, 1)
    assert box.in_effect(7) == {1: (9.5, 0.0)}


@pytest.mark.parametrize(
    "content, reason",
    [
        (None, "no checkpoint at"),
        ("{not json", "unreadable checkpoint"),
        ('{"format": "x"}', "format: expected"),
        ('{"format": "etoc.checkpoint/1", "agent_id": 3}', "agent_id: 3, not 2"),
    ],
)
def test_a_missing_or_foreign_checkpoint_is_refused_with_the_reason(tmp_path, content, reason):
    path = tmp_path / "agent_2.json"
    if content is not None:
        path.write_text(content)
    data, why = checkpoint.read(path, 2, 100, 0.01)
    assert data is None and reason in why


def test_the_writer_thread_writes_the_newest_checkpoint_of_each_agent_and_names_a_failure(
    tmp_path,
):
    writer = checkpoint.CheckpointWriter()
    for tick in range(50):
        for i in (1, 2):
            writer.submit(checkpoint.checkpoint_path(tmp_path, i), {"agent_id": i, "tick": tick})
    blocked = tmp_path / "not_a_folder"
    blocked.write_text("a file where the checkpoint folder should be")
    writer.submit(blocked / "agent_3.json", {"agent_id": 3})
    writer.close()
    for i in (1, 2):
        saved = json.loads(checkpoint.checkpoint_path(tmp_path, i).read_text())
        assert saved == {"agent_id": i, "tick": 49}
    (error,) = writer.take_errors()
    assert "agent_3.json" in error and writer.take_errors() == []
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "agent_1.json",
        "agent_2.json",
        "not_a_folder",
    ]  # no temp file left behind


def test_the_writer_writes_within_its_period_without_being_woken(tmp_path):
    """``submit`` does not wake the thread (a notify per checkpoint on the tick path);
    the thread comes round every ``period`` and writes what was queued."""
    writer = checkpoint.CheckpointWriter(period=0.05)
    path = checkpoint.checkpoint_path(tmp_path, 1)
    try:
        writer.submit(path, {"agent_id": 1, "tick": 7})
        assert writer.wait_written(1, timeout=5.0)
        assert json.loads(path.read_text()) == {"agent_id": 1, "tick": 7}
    finally:
        writer.close()
