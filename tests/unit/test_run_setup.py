"""The supervisor's ROS-free start-up and progress line (runtime/run_setup.py,
runtime/progress.py) and its run record (records/model.run_record)."""

from __future__ import annotations

import pytest

from etoc_agent.records.model import run_record
from etoc_agent.runtime.contracts import RESPAWN_GRACE_S, RUN_DEFAULTS, SUPERVISOR_DEFAULTS
from etoc_agent.runtime.progress import Progress, progress_line
from etoc_agent.runtime.run_setup import run_clock, run_plan, supervisor_paths
from etoc_agent.runtime.supervision import RunClock
from etoc_plant_sim.errors import EtocError
from tests.support.deploy import ROOT

FAST = str(ROOT / "tests/data/fast_consensus.yaml")


def _run(**given) -> dict:
    return {**RUN_DEFAULTS, **SUPERVISOR_DEFAULTS, **given}


def test_a_missing_or_existing_path_names_the_parameter(tmp_path):
    with pytest.raises(EtocError, match="parameter scenario_file: required"):
        supervisor_paths(_run(bag_dir=str(tmp_path / "bag")))
    with pytest.raises(EtocError, match=r"parameter bag_dir: .* exists already"):
        supervisor_paths(_run(scenario_file=FAST, bag_dir=str(tmp_path)))
    scenario, bag = supervisor_paths(_run(scenario_file=FAST, bag_dir=str(tmp_path / "b")))
    assert (scenario, bag) == (FAST, str(tmp_path / "b"))


def test_the_plan_takes_the_overrides_and_zero_means_not_given():
    plan = run_plan(FAST, _run(duration=0.5, h=0.0), [1, 2, 3])
    assert plan.params.duration == 0.5
    default = run_plan(FAST, _run(), [1, 2, 3])
    assert plan.params.h == default.params.h
    with pytest.raises(EtocError, match="changed while the supervisor read it"):
        run_plan(FAST, _run(), [1, 2])


def test_the_clock_and_the_record_carry_the_runs_parameters():
    plan = run_plan(FAST, _run(duration=0.5), [1, 2, 3])
    run = _run(real_time_factor=2.0, clock_tolerance=0.5, respawn=True, clock_mode="realtime")
    clock = run_clock(plan, run, started=7.0)
    assert (clock.tolerance, clock.rtf, clock.started) == (1.0, 2.0, 7.0)
    assert clock.respawn_grace == RESPAWN_GRACE_S and clock.n_ticks == plan.params.n_ticks
    record = run_record(plan, FAST, "realtime", 5.0, 2.0, None)
    assert record["agent_ids"] == [1, 2, 3] and record["n_ticks"] == plan.params.n_ticks
    assert record["modes"] == {
        "communication": plan.params.comm_mode,
        "control": plan.params.control_mode,
    }


def test_the_progress_line_is_written_at_most_four_times_a_second(tmp_path):
    assert progress_line(5, 10, 0.5, 0.25) == "tick 5/10  t = 0.50 s  real-time factor 2.00"
    clock = RunClock([1], 0.1, 10, "lockstep", 2.0, 30.0, 1.0, started=0.0)
    path = tmp_path / "progress"
    progress = Progress(str(path), clock, 0.1, 10)
    progress.update(1.0, 0.0)
    assert not path.exists()  # not before the run has begun
    clock.tick, clock.running_since = 5, 1.0
    progress.update(2.0, 0.0)
    assert path.read_text() == "tick 5/10  t = 0.50 s  real-time factor 0.50\n"
    clock.tick = 6
    progress.update(2.1, 0.0)
    assert path.read_text().startswith("tick 5/10")
    progress.update(2.1, 0.0, final=True)
    assert path.read_text().startswith("tick 6/10")
