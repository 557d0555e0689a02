"""The live view's own rules (ros/live_view.py), on a real Foxglove SDK server in this
process: which topics it serves, its rate limit, and its bad input."""

from __future__ import annotations

import socket

import pytest

from etoc_agent.ros.live_view import LiveView
from etoc_plant_sim.errors import EtocError

STATE = "/etoc/agent_1/state"


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def view():
    live = LiveView("127.0.0.1", _port(), 10.0, {STATE})
    yield live
    live.close()


def test_only_the_served_topics_get_a_channel(view):
    view.add_channel(STATE, "etoc_msgs/msg/StateBroadcast")
    view.add_channel("/etoc/agent_1/telemetry", "etoc_msgs/msg/Telemetry")
    view.log("/etoc/agent_1/telemetry", b"\x00\x01\x00\x00", 1)  # not served: ignored
    assert view.figures()["channels"] == 1


def test_a_burst_beyond_the_rate_is_held_back_and_counted(view):
    view.add_channel(STATE, "etoc_msgs/msg/StateBroadcast")
    for k in range(100):  # far faster than 10 a second
        view.log(STATE, b"\x00\x01\x00\x00", k)
    figures = view.figures()
    assert figures["sent"] + figures["dropped_by_rate"] == 100
    assert 10 <= figures["sent"] <= 11, figures  # a second's burst, and what refilled since


@pytest.mark.parametrize(
    ("port", "rate", "words"),
    [(0, 20.0, "port 0: expected 1..65535"), (70000, 20.0, "expected 1..65535"),
     (8765, 0.0, "rate 0: expected a number > 0")],
)  # fmt: skip
def test_bad_settings_are_one_line(port, rate, words):
    with pytest.raises(EtocError, match=words):
        LiveView("127.0.0.1", port, rate, set())


def test_a_port_in_use_is_one_line():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        with pytest.raises(EtocError, match=f"cannot serve on 127.0.0.1:{port}"):
            LiveView("127.0.0.1", port, 20.0, set())
