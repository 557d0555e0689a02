"""The supervisor's watch on external plants, ROS-free: a sensor silent for longer than
its timeout is a fault, and what the agents report of their model residuals goes into the
result record (beyond the bound: the run is not clean).

The recorder tells it of every sample and command it records, the node of every batch;
the watchdog asks :meth:`PlantWatch.silent` ten times a second once the run is running.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etoc_plant_sim.external import PlantLink

__all__ = ["PlantWatch"]


@dataclass
class _Plant:
    link: PlantLink
    samples: int = 0  # recorded (checked) samples
    rejected: int = 0
    commands: int = 0
    heard_at: float = math.nan  # monotonic time of the last recorded sample
    residual_samples: int = 0  # the agent's own counts, from its batches
    residual_over: int = 0
    residual_max: float = 0.0
    ages: list[float] = field(default_factory=list)


class PlantWatch:
    """The external plants of a run (agent id -> link); empty for internal plants only."""

    def __init__(self, links: Iterable[tuple[int, PlantLink]]) -> None:
        self.plants = {i: _Plant(link) for i, link in links if link.external}

    def on_sample(self, agent_id: int, now: float) -> None:
        p = self.plants[agent_id]
        p.samples += 1
        p.heard_at = now

    def on_command(self, agent_id: int) -> None:
        self.plants[agent_id].commands += 1

    def on_batch(self, agent_id: int, batch: Any) -> None:
        """An agent's residual counts (Trajectory.msg's per-tick plant columns)."""
        p = self.plants.get(agent_id)
        if p is None:
            return
        # Lists or numpy views (trajectory.read_batch): sums and the maximum in numpy, as
        # Python numbers (the result record is JSON).
        p.residual_samples += int(np.sum(getattr(batch, "samples", ()), dtype=np.int64))
        p.residual_over += int(np.sum(getattr(batch, "residual_over", ()), dtype=np.int64))
        residual = np.asarray(getattr(batch, "residual", ()), dtype=np.float64)
        finite = residual[np.isfinite(residual)]
        if finite.size:
            p.residual_max = max(p.residual_max, float(finite.max()))

    def silent(self, now: float, since: float) -> str | None:
        """The fault of the first sensor silent beyond its timeout (``since``: monotonic
        start of ticking, the clock of a sensor not heard yet), or None."""
        for i, p in sorted(self.plants.items()):
            heard = since if math.isnan(p.heard_at) else max(p.heard_at, since)
            if now - heard > p.link.sensor_timeout:
                return (
                    f"agent {i}'s plant: no state for {now - heard:.2f} s on "
                    f"{p.link.state_topic} (sensor_timeout {p.link.sensor_timeout:g} s)"
                )
        return None

    def unheard(self, ids: list[int]) -> str:
        """The start-up fault's note on agents ``ids`` whose plant has sent no state: an
        agent starts on its plant's first sample."""
        return "".join(
            f"; agent {i}'s plant: no state yet on {self.plants[i].link.state_topic}"
            for i in ids
            if i in self.plants and self.plants[i].samples == 0
        )

    def silent_while(self, clock: Any, now: float) -> str | None:
        """:meth:`silent` while ``clock`` (a ``RunClock``) runs: not before its start, not
        once it stops (the stand-ins leave on the stop tick)."""
        running = clock.running_since
        if not self.plants or running is None or clock.stopping_since is not None:
            return None
        return self.silent(now, running)

    def figures(self) -> dict[str, dict[str, Any]]:
        """The result record's ``plants``: per external plant, its link and counts."""
        return {
            str(i): {
                "mode": "external",
                "state_topic": p.link.state_topic,
                "command_topic": p.link.command_topic,
                "samples_recorded": p.samples,
                "commands_recorded": p.commands,
                "residual": {
                    "bound": p.link.residual_bound,
                    "samples": p.residual_samples,
                    "over_bound": p.residual_over,
                    "max": p.residual_max,
                },
            }
            for i, p in sorted(self.plants.items())
        }
