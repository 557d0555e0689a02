"""One small error family, so callers can catch ``EtocError`` or the standard type."""

from __future__ import annotations

__all__ = ["EtocError", "GraphError", "ModelError", "ScenarioError", "StepError", "scenario_error"]


class EtocError(Exception):
    """Base of every error the core raises on purpose."""


class ScenarioError(EtocError, ValueError):
    """A scenario file or dict is malformed (names file, field, expected vs actual)."""


class ModelError(EtocError, ValueError):
    """A plant violates the design assumptions (singular regulator equations, unstable A+BK1)."""


class GraphError(EtocError, ValueError):
    """The communication graph violates Assumption 2 or names unknown agents."""


def scenario_error(source: str, field: str, expected: str, actual: object) -> ScenarioError:
    """Build the one-line message every scenario validation failure uses."""
    return ScenarioError(f"{source}: {field}: expected {expected}, got {actual!r}")


class StepError(EtocError, ValueError):
    """The per-agent step was driven out of protocol (wrong tick, wrong neighbour set)."""
