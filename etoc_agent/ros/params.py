"""Declaring the runtime's ROS parameters: read-only, typed by their defaults, checked.

Read-only, so ``ros2 param set`` during a run is refused instead of silently ignored; the
defaults live in :mod:`etoc_agent.runtime.contracts`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from etoc_agent.runtime.contracts import CLOCK_MODES
from etoc_plant_sim.errors import EtocError

__all__ = ["declare"]

_POSITIVE = {"agent_timeout", "real_time_factor", "startup_timeout", "clock_tolerance"}
_NON_NEGATIVE = {"duration", "h"}


def declare(node: Node, defaults: Mapping[str, Any]) -> dict[str, Any]:
    """Declare ``defaults`` on ``node`` (read-only) and return the checked values."""
    values: dict[str, Any] = {}
    for name, default in defaults.items():
        # Dynamic typing: ``-p duration:=2`` arrives as an integer; convert it below.
        descriptor = ParameterDescriptor(dynamic_typing=True, read_only=True)
        value = node.declare_parameter(name, default, descriptor).value
        try:
            values[name] = type(default)(value)
        except (TypeError, ValueError):
            raise EtocError(
                f"{node.get_name()}: parameter {name}: expected a {type(default).__name__}, "
                f"got {value!r}"
            ) from None
        if name in _POSITIVE and not values[name] > 0:
            raise EtocError(f"{node.get_name()}: parameter {name}: expected > 0")
        if name in _NON_NEGATIVE and values[name] < 0:
            raise EtocError(f"{node.get_name()}: parameter {name}: expected >= 0 (0 = scenario's)")
    mode = values.get("clock_mode")
    if mode is not None and mode not in CLOCK_MODES:
        raise EtocError(
            f"{node.get_name()}: parameter clock_mode: expected one of {CLOCK_MODES}, got {mode!r}"
        )
    return values
