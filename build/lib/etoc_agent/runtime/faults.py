"""Fault injection for experiments: parsed from one ``--fault`` string, never from a scenario.

    drop:J->I:P[:SEED]   agent I discards each broadcast of agent J with probability P
                         (a seeded, reproducible draw; the t = 0 broadcast is never dropped)
    delay:J->I:D         agent I uses agent J's broadcasts D ticks late
    freeze:I:T           agent I stops answering at simulated time T (s) and stays up
    skew:I:S             realtime: agent I's own clock runs S seconds (simulated) off

Faults act at the receiver, so a lockstep run with a fault is still deterministic.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from etoc_plant_sim.errors import EtocError

__all__ = ["Fault", "parse_fault"]

_LINK = r"(\d+)\s*->\s*(\d+)"
_NUMBER = r"([0-9.eE+-]+)"
_FORMS = {
    "drop": re.compile(rf"^drop:{_LINK}:{_NUMBER}(?::(\d+))?$"),
    "delay": re.compile(rf"^delay:{_LINK}:(\d+)$"),
    "freeze": re.compile(rf"^freeze:(\d+):{_NUMBER}$"),
    "skew": re.compile(rf"^skew:(\d+):{_NUMBER}$"),
}


@dataclass(frozen=True)
class Fault:
    kind: str  # "drop" | "delay" | "freeze" | "skew"
    agent: int  # the receiver (drop, delay) or the frozen agent
    sender: int | None = None
    probability: float = 0.0
    seed: int = 0
    delay_ticks: int = 0
    at_time: float = math.inf
    offset: float = 0.0

    def describe(self) -> str:
        if self.kind == "drop":
            return (
                f"agent {self.agent} drops {self.probability:.0%} of agent {self.sender}'s "
                f"broadcasts (seed {self.seed})"
            )
        if self.kind == "delay":
            return (
                f"agent {self.agent} uses agent {self.sender}'s broadcasts "
                f"{self.delay_ticks} ticks late"
            )
        if self.kind == "skew":
            return f"agent {self.agent}'s clock runs {self.offset:+g} s off"
        return f"agent {self.agent} freezes at t = {self.at_time:g} s"


def parse_fault(spec: str, agent_ids: set[int] | None = None) -> Fault | None:
    """The fault of ``spec`` (``""`` is none); a malformed spec is an ``EtocError``."""
    spec = spec.strip()
    if not spec:
        return None
    kind = spec.split(":", 1)[0]
    match = _FORMS.get(kind, re.compile("$^")).match(spec)
    if match is None:
        raise EtocError(
            "fault: expected drop:J->I:P[:SEED], delay:J->I:D, freeze:I:T or skew:I:S, "
            f"got {spec!r}"
        )
    g = match.groups()
    try:
        if kind == "drop":
            fault = Fault(kind, int(g[1]), int(g[0]), probability=float(g[2]), seed=int(g[3] or 0))
            if not 0.0 <= fault.probability <= 1.0:
                raise ValueError
        elif kind == "delay":
            fault = Fault(kind, int(g[1]), int(g[0]), delay_ticks=int(g[2]))
        elif kind == "skew":
            fault = Fault(kind, int(g[0]), offset=float(g[1]))
            if not math.isfinite(fault.offset):
                raise ValueError
        else:
            fault = Fault(kind, int(g[0]), at_time=float(g[1]))
    except ValueError:
        raise EtocError(f"fault: a number out of range in {spec!r}") from None
    involved = {fault.agent} | ({fault.sender} if fault.sender is not None else set())
    if agent_ids is not None and not involved <= agent_ids:
        raise EtocError(f"fault: {spec!r} names agents not in the scenario {sorted(agent_ids)}")
    return fault
