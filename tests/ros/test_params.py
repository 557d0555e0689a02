"""The runtime's ROS parameters: defaults from one place, checked, and read-only."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.parameter import Parameter

from etoc_agent.ros.params import declare
from etoc_agent.runtime.contracts import RUN_DEFAULTS, SUPERVISOR_DEFAULTS
from etoc_plant_sim.errors import EtocError
from tests.support.rosenv import fresh_domain_id

pytestmark = pytest.mark.ros


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain_id())
    yield ctx
    rclpy.shutdown(context=ctx)


def _node(context, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return rclpy.create_node("etoc_param_test", context=context, parameter_overrides=params)


def test_a_parameter_set_during_a_run_is_refused(context):
    node = _node(context, agent_timeout=2)  # an integer, as `-p agent_timeout:=2` gives
    values = declare(node, {**RUN_DEFAULTS, **SUPERVISOR_DEFAULTS})
    assert values["agent_timeout"] == 2.0 and values["clock_mode"] == "lockstep"
    result = node.set_parameters([Parameter("clock_mode", value="realtime")])[0]
    assert not result.successful and "read-only" in result.reason
    assert node.get_parameter("clock_mode").value == "lockstep"
    node.destroy_node()


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("clock_mode", "fast", "parameter clock_mode: expected one of"),
        ("agent_timeout", 0.0, "parameter agent_timeout: expected > 0"),
        ("duration", -1.0, "parameter duration: expected >= 0"),
        ("real_time_factor", "x", "parameter real_time_factor: expected a float, got 'x'"),
    ],
)
def test_a_bad_parameter_is_one_line_naming_it(context, name, value, match):
    node = _node(context, **{name: value})
    with pytest.raises(EtocError, match=match):
        declare(node, {**RUN_DEFAULTS, **SUPERVISOR_DEFAULTS})
    node.destroy_node()


@pytest.mark.parametrize("value", ["1", "x", "-3", "2.5"])
def test_a_bad_stack_threshold_is_one_line_and_exit_2(tmp_path, value):
    """``$ETOC_STACK_MIN_LANES`` is checked before any agent node starts."""
    import os
    import subprocess

    env = {**os.environ, "ETOC_STACK_MIN_LANES": value, "ROS_DOMAIN_ID": str(fresh_domain_id())}
    proc = subprocess.run(
        ["etoc-agent", "--agent-ids", "1"], env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [
        f"etoc-agent: error: ETOC_STACK_MIN_LANES: expected an integer >= 2, got {value!r}"
    ]
