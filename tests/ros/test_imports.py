"""What an agent process loads: rclpy and its step, none of the scenario machinery, and
neither cryptography nor rosbags (its link keys come in a file: docs/security.md)."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros


def test_an_agent_process_imports_no_scenario_machinery():
    code = (
        "import sys, etoc_agent.ros.agent_node, etoc_agent.runtime.protocol;"
        "print(sorted({m.split('.')[0] for m in sys.modules}"
        " & {'sympy', 'control', 'scipy', 'networkx', 'pandas', 'mcap', 'cryptography',"
        " 'rosbags'}))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
