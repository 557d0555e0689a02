"""Run parameters that the supervisor and every agent node share, declared in one place."""

from __future__ import annotations

import resource
from dataclasses import dataclass

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.scenario import Scenario, load_scenario

__all__ = [
    "CLOCK_MODES",
    "DEFAULTS",
    "RunConfig",
    "declare_run_parameters",
    "make_executor",
    "peak_rss_mib",
    "rss_mib",
    "scenario_for_run",
]

CLOCK_MODES = ("lockstep", "realtime")

DEFAULTS = {
    "scenario_file": "",
    "clock_mode": "lockstep",
    # 0 keeps the scenario's own duration / event-check period.
    "duration": 0.0,
    "h": 0.0,
    # Seconds an agent may stay silent before the supervisor ends the run.
    "agent_timeout": 5.0,
    # Simulated seconds per wall second in realtime mode.
    "real_time_factor": 1.0,
    # Fault injection for experiments (etoc_agent/faults.py); "" = none.
    "fault": "",
}


@dataclass(frozen=True)
class RunConfig:
    scenario_file: str
    clock_mode: str
    duration: float
    h: float
    agent_timeout: float
    real_time_factor: float
    fault: str


def declare_run_parameters(node: Node) -> RunConfig:
    """Declare the shared ROS parameters on ``node`` and check them."""
    values = {}
    for name, default in DEFAULTS.items():
        # Dynamic typing: ``-p duration:=2`` arrives as an integer; convert it below.
        value = node.declare_parameter(
            name, default, ParameterDescriptor(dynamic_typing=True)
        ).value
        try:
            values[name] = type(default)(value)
        except (TypeError, ValueError):
            raise EtocError(
                f"{node.get_name()}: parameter {name}: expected a {type(default).__name__}, "
                f"got {value!r}"
            ) from None
    config = RunConfig(**values)
    if not config.scenario_file:
        raise EtocError(f"{node.get_name()}: parameter scenario_file: required, got nothing")
    if config.clock_mode not in CLOCK_MODES:
        raise EtocError(
            f"{node.get_name()}: parameter clock_mode: expected one of {CLOCK_MODES}, "
            f"got {config.clock_mode!r}"
        )
    for name in ("duration", "h"):
        if getattr(config, name) < 0:
            raise EtocError(f"{node.get_name()}: parameter {name}: expected >= 0 (0 = scenario's)")
    for name in ("agent_timeout", "real_time_factor"):
        if getattr(config, name) <= 0:
            raise EtocError(f"{node.get_name()}: parameter {name}: expected > 0")
    return config


def scenario_for_run(config: RunConfig) -> Scenario:
    """The scenario with the run's overrides of ``duration`` and ``h`` applied."""
    scenario = load_scenario(config.scenario_file)
    changes = {k: getattr(config, k) for k in ("duration", "h") if getattr(config, k) > 0}
    return scenario.with_params(**changes) if changes else scenario


def make_executor() -> Executor:
    """rclpy's C++ events executor: several times less overhead per callback than the
    Python ``SingleThreadedExecutor``, which dominates the lockstep tick cost."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # an rclpy without it
        return SingleThreadedExecutor()
    return EventsExecutor()


def rss_mib() -> float:
    """This process's resident memory now (Linux ``/proc``), for the soak figures."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize() / 2**20


def peak_rss_mib() -> float:
    """This process's peak resident memory, logged at exit for the benchmarks."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
