"""Shared fixtures: the paper example as a dict, small scenario builders."""

from __future__ import annotations

import copy
import os
from pathlib import Path

import pytest
import yaml

from tests.support.scenario_data import SMALL_PARAMS

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_example.yaml"


@pytest.fixture(scope="session", autouse=True)
def _plan_cache(tmp_path_factory):
    """The suite's own plan cache (runtime/plan_cache.py): its supervisors neither read
    the user's plans nor leave theirs among them."""
    os.environ["ETOC_PLAN_CACHE"] = str(tmp_path_factory.mktemp("plans"))


@pytest.fixture
def paper_dict() -> dict:
    """A fresh copy of scenarios/paper_example.yaml as a dict."""
    return copy.deepcopy(yaml.safe_load(PAPER.read_text()))


@pytest.fixture
def root() -> Path:
    """Repository root."""
    return ROOT


@pytest.fixture
def two_agent():
    """Factory for a two-agent scenario dict; keyword arguments override params."""
    return _two_agent_dict


def _two_agent_dict(**params) -> dict:
    """Two first-order agents 1 <-> 2 with quadratic costs (minimiser 1.5)."""
    p = copy.deepcopy(SMALL_PARAMS)
    p.update(params)
    return {
        "agents": [
            {
                "id": 1,
                "A": [[-1]],
                "B": [1],
                "C": [1],
                "cost": "(s - 1)**2",
                "x0": [0.5],
                "z0": 0.0,
                "v0": 0.0,
            },
            {
                "id": 2,
                "A": [[0]],
                "B": [1],
                "C": [1],
                "cost": "(s - 2)**2",
                "x0": [-0.5],
                "z0": 1.0,
                "v0": 0.0,
            },
        ],
        "graph": {"edges": ["1 -> 2", "2 -> 1"]},
        "params": p,
    }


def pytest_collection_modifyitems(items) -> None:
    """Everything under tests/ros/ starts real rclpy processes: mark it so."""
    for item in items:
        if "ros" in item.path.parts[-2:-1]:
            item.add_marker(pytest.mark.ros)
