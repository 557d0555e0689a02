"""The external plant's core: the JointState mapping, exact ZOH over any interval, the
stand-in's model, the residual check, the agent's sensing and the supervisor's watch."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg

from etoc_agent.runtime.plant_watch import PlantWatch
from etoc_agent.runtime.sensing import Sensing
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.external import (
    PlantLink,
    PlantModel,
    ResidualCheck,
    joints_from_state,
    state_from_joints,
    zoh,
)
from etoc_plant_sim.plan import RunPlan, plan_from_scenario
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict
from tests.support.deploy import ROOT

TUNED = ROOT / "scenarios" / "paper_example_tuned.yaml"
PLANTS = (sys.executable, "-m", "etoc_agent.cli.launch_plan", str(TUNED))
A3 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -3.0]])
B3 = np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("dt", [1e-4, 0.01, 0.37, 5.0])
def test_zoh_is_scipys_expm_of_the_augmented_matrix(dt: float):
    rng = np.random.default_rng(1)
    for n in (1, 2, 3, 4):
        a, b = rng.normal(size=(n, n)), rng.normal(size=n)
        m = np.zeros((n + 1, n + 1))
        m[:n, :n], m[:n, n] = a, b
        e = scipy.linalg.expm(m * dt)
        ad, bd = zoh(a, b, dt)
        np.testing.assert_allclose(ad, e[:n, :n], rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(bd, e[:n, n], rtol=1e-12, atol=1e-13)


def test_the_stand_in_integrates_exactly_between_command_changes():
    model = PlantModel(A3, B3, np.array([1.0, 0.0, 0.0]), 0.0)
    model.command(0.0, 2.0)
    for t in np.linspace(0.001, 0.5, 37):  # many small steps equal one big one
        model.advance(float(t))
    model.command(0.5, -1.0)
    x = model.advance(1.2)
    ad1, bd1 = zoh(A3, B3, 0.5)
    ad2, bd2 = zoh(A3, B3, 0.7)
    expected = ad2 @ (ad1 @ np.array([1.0, 0.0, 0.0]) + bd1 * 2.0) + bd2 * -1.0
    np.testing.assert_allclose(x, expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize(
    ("joints", "order", "x"),
    [
        (("a",), 1, [0.5]),
        (("a",), 2, [0.5, -1.5]),  # one joint: position and velocity
        (("a", "b"), 2, [0.5, -1.5]),  # two joints: positions
        (("a", "b", "c"), 3, [1.0, 2.0, 3.0]),
    ],
)
def test_the_jointstate_mapping_round_trips(joints, order, x):
    names, position, velocity = joints_from_state(np.array(x), joints)
    got, why = state_from_joints(names, position, velocity, joints, order)
    assert why is None and got is not None
    np.testing.assert_array_equal(got, x)


def test_joints_are_found_by_name_on_a_shared_topic():
    names = ["other", "agent_2", "wheel"]
    got, why = state_from_joints(names, [9.0, 1.0, 8.0], [7.0, 2.0, 6.0], ("agent_2",), 2)
    assert why is None and list(got) == [1.0, 2.0]


@pytest.mark.parametrize(
    ("names", "position", "velocity", "reason"),
    [
        (["a"], [1.0, 2.0], [], "1 names but 2 positions"),
        (["b"], [1.0], [0.0], "no joint 'a'"),
        (["a"], [math.nan], [0.0], "not finite"),
        (["a"], [1.0], [math.inf], "not finite"),
        (["a"], [1.0], [], "1 names but 0 velocities"),
    ],
)
def test_bad_samples_are_rejected_with_a_reason(names, position, velocity, reason):
    x, why = state_from_joints(names, position, velocity, ("a",), 2)
    assert x is None and why is not None and reason in why


def test_the_residual_of_the_models_own_samples_is_rounding_only():
    check = ResidualCheck(A3, B3, bound=1e-6)
    model = PlantModel(A3, B3, np.array([1.0, -1.0, 0.5]), 0.0)
    assert math.isnan(check.sample(0.0, model.x.copy()))  # no input yet: nothing predicted
    check.command(0.0, 0.7)
    model.command(0.0, 0.7)
    t = 0.0
    for k in range(1, 200):
        t = k * 0.01 + 0.001 * math.sin(k)  # jittered sampling
        if k % 37 == 0:
            check.command(t - 0.004, -0.3 * k)
            model.command(t - 0.004, -0.3 * k)
        check.sample(t, model.advance(t).copy())
    assert check.stats.samples == 198 and check.stats.over_bound == 0
    assert check.stats.max < 1e-9


def test_a_sensor_that_lies_is_beyond_the_bound():
    check = ResidualCheck(A3, B3, bound=0.05)
    model = PlantModel(A3, B3, np.zeros(3), 0.0)
    check.command(0.0, 1.0)
    model.command(0.0, 1.0)
    check.sample(0.0, model.x.copy())
    for k in range(1, 50):
        x = model.advance(k * 0.01).copy()
        if k == 25:
            x[0] += 0.2  # one lying sample: it and the one after it are off
        check.sample(k * 0.01, x)
    assert check.stats.over_bound == 2 and check.stats.max == pytest.approx(0.2, rel=1e-6)


def test_sensing_takes_the_newest_sample_and_rejects_replays():
    link = PlantLink.default_external(4, 2)
    s = Sensing(4, link, 2, np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]))
    assert s.offer(100.0, ["agent_4"], [1.0], [0.0], 100.001) is None
    assert s.offer(100.01, ["agent_4"], [1.0], [0.0], 100.011) is None
    assert "not after" in s.offer(100.005, ["agent_4"], [5.0], [0.0], 100.02)  # a replay
    assert "not finite" in s.offer(100.02, ["agent_4"], [math.nan], [0.0], 100.02)
    x, age, residual, samples, over = s.take(100.015)
    assert list(x) == [1.0, 0.0] and age == pytest.approx(0.005) and samples == 2
    assert math.isnan(residual) and over == 0 and s.rejected == 2
    assert s.silent_for(100.511) == pytest.approx(0.5)


def test_the_supervisor_names_a_silent_sensor_after_its_timeout():
    watch = PlantWatch([(1, PlantLink()), (2, PlantLink.default_external(2, 2))])
    assert set(watch.plants) == {2}
    watch.on_sample(2, 10.0)
    assert watch.silent(10.4, since=9.0) is None
    fault = watch.silent(10.6, since=9.0)
    assert fault is not None and fault.startswith("agent 2's plant: no state for 0.60 s on ")
    assert "/etoc/agent_2/plant/joint_states" in fault


def _tuned(**plant) -> dict:
    import yaml

    data = yaml.safe_load(TUNED.read_text())
    data["agents"][1]["plant"] = plant
    return data


def test_a_scenario_plant_link_with_defaults_travels_in_the_plan():
    scenario = scenario_from_dict(_tuned(mode="external"), "t.yaml")
    plan = RunPlan.from_json(plan_from_scenario(scenario).to_json())
    assert plan.external_ids == [2]
    link = plan.agent(2).link
    assert link.state_topic == "/etoc/agent_2/plant/joint_states"
    assert link.command_topic == "/etoc/agent_2/plant/commands"
    assert link.joints == ("agent_2",) and link.publisher == "etoc_plant_2"
    assert np.array(plan.agent(2).a).shape == (2, 2) and len(plan.agent(2).b) == 2
    assert not plan.agent(1).link.external
    every = plan_from_scenario(load_scenario(TUNED).with_external_plants())
    assert every.external_ids == [1, 2, 3, 4]
    assert every.agent(3).link.joints == ("agent_3/x0", "agent_3/x1", "agent_3/x2")


def test_a_plan_from_before_external_plants_still_reads():
    import json

    data = json.loads(plan_from_scenario(load_scenario(TUNED)).to_json())
    for a in data["agents"]:
        del a["a"], a["b"], a["plant"]
    plan = RunPlan.from_json(json.dumps(data))
    assert plan.external_ids == [] and plan.agent(1).a == []


@pytest.mark.parametrize(
    ("plant", "field"),
    [
        ({"mode": "outside"}, "agents[1].plant.mode"),
        ({"mode": "external", "joints": ["a", "b", "c"]}, "agents[1].plant.joints"),
        ({"mode": "external", "joints": ["a", "a"]}, "agents[1].plant.joints"),
        ({"mode": "external", "state_topic": "no/slash"}, "agents[1].plant.state_topic"),
        ({"mode": "external", "command_topic": "/etoc/agent_2/plant/joint_states"}, "command"),
        ({"mode": "external", "sensor_timeout": 0}, "agents[1].plant.sensor_timeout"),
        ({"mode": "external", "residual_bound": -1}, "agents[1].plant.residual_bound"),
        ({"mode": "external", "publisher": "two words"}, "agents[1].plant.publisher"),
        ({"mode": "internal", "joints": ["a"]}, "agents[1].plant"),
        ({"mode": "external", "speed": 3}, "agents[1].plant"),
    ],
)
def test_a_bad_plant_link_is_refused_naming_the_field(plant, field):
    with pytest.raises(EtocError) as err:
        scenario_from_dict(_tuned(**plant), "t.yaml")
    assert field in str(err.value) and "\n" not in str(err.value)


def test_two_agents_cannot_read_one_joint_or_write_one_command_topic():
    data = _tuned(mode="external", state_topic="/joint_states", joints=["j"])
    data["agents"][3]["plant"] = {"mode": "external", "state_topic": "/joint_states"}
    scenario_from_dict(data, "t.yaml")  # one topic, distinct joints: fine
    data["agents"][3]["plant"]["joints"] = ["j"]
    with pytest.raises(EtocError, match=r"agents\[3\]\.plant\.joints"):
        scenario_from_dict(data, "t.yaml")


@pytest.mark.parametrize(
    ("args", "why"),
    [
        (["lockstep", "1"], "need --clock realtime"),
        (["realtime", "2"], "need --real-time-factor 1"),
    ],
)
def test_the_launch_plan_refuses_external_plants_it_cannot_run(args, why):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "etoc_agent.cli.launch_plan",
            str(TUNED),
            "1",
            "plants",
            "all",
            *args,
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and done.stdout == ""
    assert len(done.stderr.splitlines()) == 1 and why in done.stderr, done.stderr


def test_the_launch_plan_groups_the_stand_ins_like_the_agents():
    done = subprocess.run(
        [*PLANTS, "3", "plants", "all", "realtime", "1"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0 and done.stdout.split() == ["1,2,3", "4"]


@pytest.mark.parametrize(
    ("plant", "why"),
    [
        ({"mode": "external", "state_topic": "/etoc/tick"}, "outside etoc's own"),
        ({"mode": "external", "command_topic": "/etoc/agent_1/plant/commands"}, "outside"),
        ({"mode": "external", "command_topic": "/etoc/agent_4/plant/joint_states"}, "reads"),
    ],
)
def test_plant_topics_stay_off_etocs_own_and_each_others(plant, why):
    data = _tuned(**plant)
    data["agents"][3]["plant"] = {"mode": "external"}
    with pytest.raises(EtocError, match="agents\\[1\\]") as err:
        scenario_from_dict(data, "t.yaml")
    assert why in str(err.value)


def test_another_agents_message_on_a_shared_topic_is_not_a_rejection():
    link = PlantLink.default_external(4, 2)
    s = Sensing(4, link, 2, np.eye(2), np.array([0.0, 1.0]))
    assert s.offer(1.0, ["agent_5"], [1.0], [0.0], 1.0) is None
    assert s.received == 0 and s.rejected == 0 and s.newest is None


@pytest.mark.parametrize("sensed", [False, True])
def test_a_batch_ends_in_its_two_empty_tag_arrays(sensed: bool):
    """What ``seal`` replaces with the tags: the serialized batch's last 8 bytes must be the
    empty ``mac_to`` and ``mac`` (an empty float64[] column once left 8 bytes of slack)."""
    from etoc_agent.ros.convert import trajectory_bytes
    from etoc_agent.runtime.protocol import Batch, Row
    from etoc_plant_sim.plan import make_step

    step = make_step(plan_from_scenario(load_scenario(TUNED)), 3)
    rows = tuple(
        Row(k, step.start() if k == 0 else step.advance(k - 1, {}), 0.0, 0.0, 1, 1)
        for k in range(1)
    )
    for n in (1, 2, 3):
        data = trajectory_bytes(3, Batch(rows * n, 0.0), sensed, 0)
        assert data[-8:] == bytes(8), (n, data[-12:].hex())
