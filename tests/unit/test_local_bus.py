"""The in-process hand-over between co-located agents, without DDS."""

from __future__ import annotations

from etoc_agent.runtime.local_bus import LocalAck, LocalBus


def test_messages_wait_for_a_receiver_without_a_protocol_and_keep_their_order():
    bus = LocalBus()
    for i in (1, 2, 3):
        bus.host(i)
    got: list[tuple[int, str, int, object]] = []
    bus.post("state", 1, "first", [2])  # agent 2 has no plan yet
    bus.listen(3, lambda kind, sender, msg: got.append((3, kind, sender, msg)))
    bus.post("ack", 1, LocalAck(1, 0, 1), [2, 3])
    assert bus.drain() == 1 and got == [(3, "ack", 1, LocalAck(1, 0, 1))]
    bus.listen(2, lambda kind, sender, msg: got.append((2, kind, sender, msg)))
    assert bus.drain() == 2  # what agent 2 missed, in the order it was posted
    assert got[1:] == [(2, "state", 1, "first"), (2, "ack", 1, LocalAck(1, 0, 1))]
    assert not bus.pending


def test_a_delivery_that_posts_again_is_queued_not_recursed():
    bus = LocalBus()
    for i in (1, 2):
        bus.host(i)
    laps = []

    def pass_on(me: int, other: int):
        def handle(kind, sender, msg):
            laps.append(msg)
            if msg < 1000:
                bus.post("ack", me, msg + 1, [other])

        return handle

    bus.listen(1, pass_on(1, 2))
    bus.listen(2, pass_on(2, 1))
    bus.post("ack", 1, 0, [2])
    rounds = 0
    while bus.pending:  # a ring of two, 1000 laps deep: no RecursionError
        assert bus.drain() == 1
        rounds += 1
    assert rounds == 1001 and laps == list(range(1001))


def test_only_links_inside_the_process_use_the_bus():
    bus = LocalBus()
    bus.host(1)
    bus.host(2)
    assert bus.wants(2, 1) and bus.wants(1, 2)
    assert not bus.wants(2, 7) and not bus.wants(7, 1)
