"""An agent's view of its external plant: the newest sample, its age, the model residual
of every sample, and how long the sensor has been silent. No ROS: the node hands over the
JointState fields, the protocol asks for ``x`` at each tick.

The mapping of a JointState onto ``x`` and the residual check are the core's
(``etoc_plant_sim.external``); this holds one agent's running state of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from etoc_plant_sim.external import NOT_MINE, PlantLink, ResidualCheck, state_from_joints

__all__ = ["Sample", "Sensing"]


class Sample:
    """One accepted measurement: ``x`` at Unix time ``stamp``."""

    __slots__ = ("stamp", "x")

    def __init__(self, stamp: float, x: np.ndarray) -> None:
        self.stamp, self.x = stamp, x


class Sensing:
    """Agent ``agent_id``'s samples of its plant (order ``order``, model ``a, b``)."""

    def __init__(
        self, agent_id: int, link: PlantLink, order: int, a: np.ndarray, b: np.ndarray
    ) -> None:
        self.agent_id, self.link, self.order = agent_id, link, order
        self.residuals = ResidualCheck(np.asarray(a), np.asarray(b), link.residual_bound)
        self.newest: Sample | None = None
        self.received = 0  # accepted samples
        self.rejected = 0
        self.heard_at = math.nan  # Unix time of the newest accepted sample's arrival
        self._since: list = [0, 0, math.nan]  # since the last tick: samples, over bound, max

    def offer(
        self,
        stamp: float,
        names: Sequence[str],
        position: Sequence[float],
        velocity: Sequence[float],
        wall: float,
    ) -> str | None:
        """Take a sample; the reason it is rejected (wrong length, not finite, not newer
        than the newest: a replay or reordering), or None."""
        x, why = state_from_joints(names, position, velocity, self.link.joints, self.order)
        if why is not None and why.startswith(NOT_MINE):
            return None  # another agent's joints on a shared topic: not this agent's sample
        if why is None and not math.isfinite(stamp):
            why = f"stamp {stamp!r}"
        if why is None and self.newest is not None and stamp <= self.newest.stamp:
            why = f"stamp {stamp:.6f} not after the newest sample's {self.newest.stamp:.6f}"
        if why is not None or x is None:
            self.rejected += 1
            return why
        self.newest = Sample(stamp, x)
        self.received += 1
        self.heard_at = wall
        residual = self.residuals.sample(stamp, x)
        since = self._since
        since[0] += 1
        if residual > self.link.residual_bound:
            since[1] += 1
        if residual > since[2] or (math.isnan(since[2]) and math.isfinite(residual)):
            since[2] = residual
        return None

    def command(self, wall: float, u: float) -> None:
        """The agent sent input ``u`` at Unix time ``wall`` (the residual's model input)."""
        self.residuals.command(wall, u)

    def take(self, wall: float) -> tuple[np.ndarray, float, float, int, int]:
        """For a tick at Unix time ``wall``: ``(x, sample age, largest residual since the
        last tick (nan: none), samples since, of them over the bound)``."""
        newest = self.newest
        assert newest is not None, "an external plant's agent starts on its first sample"
        samples, over, worst = self._since
        self._since = [0, 0, math.nan]
        return newest.x, wall - newest.stamp, worst, samples, over

    def silent_for(self, wall: float) -> float:
        """Seconds since the newest accepted sample arrived (inf: none yet)."""
        return math.inf if math.isnan(self.heard_at) else wall - self.heard_at
