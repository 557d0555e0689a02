"""The run's health for ``/diagnostics``: one status per agent and one for the run, each
OK, WARN or ERROR by the rules below; ROS-free (``ros/operations.py`` builds the message).

The rules warn before the faults do: a fault ends the run after ``agent_timeout`` of
silence, a WARN says so after a second or two (docs/deployment.md#health-on-diagnostics).

- agent ERROR: silent for ``agent_timeout`` (the run is ending on it), or the run ended
  on a fault that names it.
- agent WARN: silent for ``silent_warn_s`` (nothing from it: no batch, report or
  broadcast); realtime, its latest tick lagging its due time by more than ``lag_warn_s``;
  a message on one of its topics rejected within the last ``rejected_warn_s``; an
  external plant whose latest sample is older than half its ``sensor_timeout``; respawned
  (its READY came) but no batch of the new incarnation yet: it is not running again.
- run ERROR: ended on a fault. run WARN: an agent at WARN or ERROR, an unexpected
  publisher, an overload named, the discovery server lost, or still starting after
  ``startup_warn_s``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from etoc_agent.runtime.contracts import BATCH_SIM_S, EXIT_FAULT, EXIT_OK

__all__ = ["LEVELS", "AgentFacts", "HealthLog", "HealthRules", "agent_level", "run_level"]

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels
LEVELS = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}


@dataclass(frozen=True)
class HealthRules:
    agent_timeout: float
    silent_warn_s: float = 1.0
    lag_warn_s: float = 0.05
    rejected_warn_s: float = 10.0
    startup_warn_s: float = 10.0

    @classmethod
    def for_run(cls, lockstep: bool, agent_timeout: float, rtf: float) -> HealthRules:
        """Silence warns after a second, or 1.5 realtime batch periods when those are
        longer (a realtime agent may say nothing between batches: BATCH_SIM_S simulated
        seconds, or agent_timeout / 4 wall seconds)."""
        silent = 1.0
        if not lockstep:
            silent = max(silent, 1.5 * min(BATCH_SIM_S / rtf, agent_timeout / 4))
        return cls(agent_timeout=agent_timeout, silent_warn_s=min(silent, agent_timeout))


@dataclass(slots=True)  # one per agent, twice a second: cheap to make (not frozen)
class AgentFacts:
    silent_s: float  # wall seconds since anything came from it
    rejected_age_s: float | None = None  # since a message of its was last rejected
    lag_s: float | None = None  # realtime: its latest tick's lag on its own clock
    sample_age_s: float | None = None  # external plant: its latest sample's age
    sensor_timeout: float | None = None
    named_in_fault: bool = False
    heard: bool = True  # anything from it yet (at start-up an agent is still starting)
    rejoining: int | None = None  # the incarnation respawned whose first batch is not in yet


def agent_level(f: AgentFacts, rules: HealthRules) -> tuple[int, str]:
    """The worst rule that holds, and the words for it ("running" when none does)."""
    if f.named_in_fault:
        return ERROR, "named in the run's fault"
    if not f.heard:
        if f.silent_s >= rules.startup_warn_s:
            return WARN, f"not heard from {f.silent_s:.0f} s after the start"
        return OK, "starting"
    if f.silent_s >= rules.agent_timeout:
        return ERROR, f"silent for {f.silent_s:.1f} s (agent_timeout {rules.agent_timeout:g} s)"
    warnings = []
    if f.silent_s >= rules.silent_warn_s:
        warnings.append(f"silent for {f.silent_s:.1f} s")
    if f.lag_s is not None and f.lag_s > rules.lag_warn_s:
        warnings.append(f"its ticks lag by {f.lag_s * 1e3:.0f} ms")
    if f.rejected_age_s is not None and f.rejected_age_s < rules.rejected_warn_s:
        warnings.append(f"a message on its topics was rejected {f.rejected_age_s:.0f} s ago")
    if f.sample_age_s is not None and f.sensor_timeout and f.sample_age_s > f.sensor_timeout / 2:
        warnings.append(f"its plant's latest sample is {f.sample_age_s:.2f} s old")
    if f.rejoining is not None:
        warnings.append(f"restarted (incarnation {f.rejoining}), not running again yet")
    if warnings:
        return WARN, "; ".join(warnings)
    return OK, "running"


def run_level(
    agents: dict[int, int],
    ending: tuple[int, str] | None,
    concerns: list[str],
    starting_s: float | None,
    rules: HealthRules,
) -> tuple[int, str]:
    """The run's level from its agents' (id -> level), its ending ((exit status, detail);
    None while it runs) and ``concerns`` (sentences: intruders, an overload, a lost server)."""
    if ending is not None and ending[0] == EXIT_FAULT:
        return ERROR, f"ended on a fault: {ending[1]}"
    warnings = list(concerns)
    if ending is not None and ending[0] != EXIT_OK:
        warnings.insert(0, f"ended (exit status {ending[0]}): {ending[1]}")
    if bad := [i for i, level in agents.items() if level]:
        warnings.append(f"agents {bad} not OK")
    if starting_s is not None and starting_s > rules.startup_warn_s:
        warnings.append(f"still starting after {starting_s:.0f} s")
    if warnings:
        return WARN, "; ".join(warnings)
    if ending is not None:
        return OK, f"ended: {ending[1]}"
    return OK, "starting" if starting_s is not None else "running"


@dataclass
class HealthLog:
    """Per status name, the worst level it reached, when that began (simulated time) and
    what it said then: the result record's ``health`` and ``etoc inspect``'s column."""

    worst: dict[str, dict[str, Any]] = field(default_factory=dict)

    def note(self, name: str, level: int, t: float, message: str) -> None:
        seen = self.worst.get(name)
        if seen is None or level > seen["level"]:
            self.worst[name] = {"level": level, "since_s": t, "message": message}

    def record(self) -> dict[str, dict[str, Any]]:
        return {
            name: {"worst": LEVELS[w["level"]], "since_s": round(w["since_s"], 6),
                   "message": w["message"]}
            for name, w in sorted(self.worst.items())
        }  # fmt: skip
