"""Message validation, link accounting and fault semantics at the receiver (no ROS)."""

from __future__ import annotations

import math

import pytest

from etoc_agent.runtime.faults import parse_fault
from etoc_agent.runtime.inbox import Inbox
from etoc_agent.runtime.watch import AgentWatch, diagnose_stall
from etoc_plant_sim.errors import EtocError


def test_invalid_messages_are_dropped_counted_and_never_used():
    box = Inbox((1,))
    assert box.offer(1, 1, 1, 0, 0.5, 0.1) is None
    assert "agent id 9" in box.offer(1, 9, 2, 1, 99.0, 99.0)
    assert "sequence number 1 after 1" in box.offer(1, 1, 1, 1, 99.0, 99.0)
    assert "non-finite" in box.offer(1, 1, 2, 1, math.nan, 0.0)
    assert "non-finite" in box.offer(1, 1, 2, 1, 0.0, math.inf)
    link = box.links[1]
    assert (link.received, link.invalid, link.gaps, link.last_seq) == (1, 4, 0, 1)
    assert box.value(1, 1, 0) == (0.5, 0.1)


def test_gaps_are_counted_per_link():
    box = Inbox((1, 2))
    for seq in (1, 2, 5):
        box.offer(1, 1, seq, seq, float(seq), 0.0)
    box.offer(2, 2, 1, 0, 0.0, 0.0)
    assert box.links[1].gaps == 2 and box.links[2].gaps == 0


def test_a_tick_uses_exactly_the_announced_broadcast_not_a_later_one():
    box = Inbox((1,))
    box.offer(1, 1, 1, 0, 1.0, 0.0)
    assert box.value(1, 2, 5) is None  # seq 2 announced, not here yet: wait
    box.offer(1, 1, 2, 5, 2.0, 0.0)
    box.offer(1, 1, 3, 6, 3.0, 0.0)  # a fast neighbour's next broadcast, early
    assert box.value(1, 2, 5) == (2.0, 0.0)
    box.prune(1, 5)
    assert box.value(1, 3, 6) == (3.0, 0.0)
    assert box.missing({1: 4}) == [1]


def test_an_injected_drop_keeps_the_previous_broadcast_and_is_reproducible():
    fault = parse_fault("drop:1->2:0.5:3")
    runs = []
    for _ in range(2):
        box = Inbox((1,), fault)
        for seq in range(1, 41):
            box.offer(1, 1, seq, seq, float(seq), 0.0)
        runs.append([box.value(1, seq, seq)[0] for seq in range(1, 41)])
        assert 5 < box.links[1].injected < 35
        assert box.links[1].received + box.links[1].injected == 40
    assert runs[0] == runs[1]
    assert runs[0][0] == 1.0  # the t = 0 broadcast is never dropped
    assert any(v < seq for v, seq in zip(runs[0], range(1, 41), strict=True))


def test_a_delayed_link_uses_broadcasts_d_ticks_late():
    box = Inbox((1,), parse_fault("delay:1->2:3"))
    box.offer(1, 1, 1, 0, 0.0, 0.0)
    box.offer(1, 1, 2, 4, 4.0, 0.0)
    assert box.value(1, 2, 4) == (0.0, 0.0)
    assert box.value(1, 2, 6) == (0.0, 0.0)
    assert box.value(1, 2, 7) == (4.0, 0.0)


@pytest.mark.parametrize(
    ("spec", "kind"),
    [("drop:1->2:0.25", "drop"), ("delay:3->1:10", "delay"), ("freeze:2:1.5", "freeze")],
)
def test_fault_specs_parse(spec, kind):
    fault = parse_fault(spec, {1, 2, 3})
    assert fault.kind == kind and fault.describe()


@pytest.mark.parametrize("spec", ["drop:1->2:1.5", "drop:1-2:0.1", "melt:1", "freeze:9:1"])
def test_bad_fault_specs_are_errors(spec):
    with pytest.raises(EtocError, match="fault"):
        parse_fault(spec, {1, 2, 3})


def test_a_stall_names_the_silent_agent_and_the_blocked_ones():
    now = 100.0
    agents = {i: AgentWatch(acked_tick=6, last_heard=now - 0.1) for i in (1, 2, 3)}
    agents[2].last_heard = now - 5.0
    agents[3].waiting_for = [2]
    message = diagnose_stall(agents, 7, now, 2.0, True, now - 5.0)
    assert message.startswith("agent 2 stopped answering")
    assert "blocked waiting for them: agents [3]" in message
    agents[2].last_heard = now
    agents[2].waiting_for = [1]
    stalled = diagnose_stall(agents, 7, now, 2.0, True, now - 5.0)
    assert "stalled" in stalled and "agent 3 waits for agents [2]" in stalled
    assert diagnose_stall(agents, 7, now, 2.0, True, now - 1.0) is None


def test_skipped_sequence_numbers_are_kept_as_bounded_runs():
    from etoc_agent.runtime.inbox import MISSING_RANGES, Inbox

    inbox = Inbox((2,))
    for seq in (1, 2, 5, 6, 9):
        assert inbox.offer(2, 2, seq, seq, 0.0, 0.0) is None
    link = inbox.links[2]
    assert link.missing == [(3, 4), (7, 8)] and link.gaps == 4
    for seq in range(11, 11 + 4 * MISSING_RANGES, 2):
        inbox.offer(2, 2, seq, seq, 0.0, 0.0)
    assert len(link.missing) == MISSING_RANGES and link.gaps == 4 + 2 * MISSING_RANGES
