"""An agent process serves every queued subscription after a wait, not one per round.

rclpy's events executor runs one subscription's messages per ``spin_once``. The agent
loop does a round of ticks between spins, so at N = 256 (overloaded) the tick topic
waited behind every state topic and the stop never arrived (executor.serve_ready).
Real DDS, one process. A round may end before every publish has arrived, so up to 3
rounds pass; a bare spin_once needs one round per topic (the control test: over 10).
"""

from __future__ import annotations

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32

from etoc_agent.ros.executor import make_executor, serve_ready
from tests.support.rosenv import fresh_domain_id, wait_until

pytestmark = pytest.mark.ros

TOPICS = 20


def _rounds(drain: bool) -> tuple[int, int]:
    """Rounds of (one wait, then serve_ready if ``drain``) until a message on each of
    ``TOPICS`` topics is taken; and the messages taken in the first round."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain_id())
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        sender = rclpy.create_node("sender", context=context)
        receiver = rclpy.create_node("receiver", context=context)
        taken = [0]

        def on_message(_: Int32) -> None:
            taken[0] += 1

        names = [f"serve_ready_{k}" for k in range(TOPICS)]
        for name in names:
            receiver.create_subscription(Int32, name, on_message, qos)
        pubs = [sender.create_publisher(Int32, name, qos) for name in names]
        executor = make_executor(context)
        executor.add_node(receiver)
        wait_until(
            lambda: all(p.get_subscription_count() for p in pubs),
            10,
            lambda: executor.spin_once(timeout_sec=0.05),
        )
        for pub in pubs:
            pub.publish(Int32(data=1))
        rounds, first = 0, None
        while taken[0] < TOPICS and rounds < 10 * TOPICS:
            executor.spin_once(timeout_sec=1.0)
            if drain:
                serve_ready(executor, lambda: taken[0], budget_s=1.0)
            rounds += 1
            first = taken[0] if first is None else first
        assert taken[0] == TOPICS
        return rounds, first or 0
    finally:
        rclpy.shutdown(context=context)


def test_one_wait_serves_every_subscription_that_has_messages():
    rounds, first = _rounds(drain=True)
    assert rounds <= 3, (rounds, first)


def test_without_it_a_spin_serves_one_subscription():
    # The executor behaviour serve_ready is for: if this fails, rclpy changed.
    rounds, first = _rounds(drain=False)
    assert first < TOPICS and rounds > TOPICS // 2, (rounds, first)
