"""Resolved plans kept on disk (runtime/plan_cache.py): a hit never resolves, and any
change to what the plan is made from is a miss."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from etoc_agent.runtime import plan_cache
from etoc_agent.runtime.contracts import RUN_DEFAULTS, SUPERVISOR_DEFAULTS
from etoc_agent.runtime.run_setup import resolve_plan, run_plan
from etoc_plant_sim.errors import EtocError
from tests.support.deploy import ROOT

FAST = ROOT / "tests/data/fast_consensus.yaml"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "plans"
    monkeypatch.setenv("ETOC_PLAN_CACHE", str(folder))
    return folder


def _resolving(path, calls: list, duration=None):
    def resolve():
        calls.append(1)
        return resolve_plan(str(path), duration, None)

    return resolve


def test_a_second_start_reads_the_plan_it_kept_and_resolves_nothing(cache, tmp_path):
    scenario = tmp_path / "s.yaml"
    shutil.copy(FAST, scenario)
    calls: list = []
    first, said = plan_cache.cached_plan(
        str(scenario), (None, None, False), _resolving(scenario, calls)
    )
    assert calls == [1] and said.startswith("resolved and kept") and len(list(cache.iterdir())) == 1

    def refuse():
        raise AssertionError("resolved although the plan was kept")

    again, said = plan_cache.cached_plan(str(scenario), (None, None, False), refuse)
    assert said.startswith("from the plan cache") and again.to_json() == first.to_json()


def test_another_file_content_or_override_is_another_plan(cache, tmp_path):
    scenario = tmp_path / "s.yaml"
    shutil.copy(FAST, scenario)
    calls: list = []
    plan_cache.cached_plan(str(scenario), (None, None, False), _resolving(scenario, calls))
    plan_cache.cached_plan(str(scenario), (0.5, None, False), _resolving(scenario, calls, 0.5))
    scenario.write_text(scenario.read_text() + "\n# a comment is a change of the file\n")
    plan_cache.cached_plan(str(scenario), (None, None, False), _resolving(scenario, calls))
    assert calls == [1, 1, 1] and len(list(cache.iterdir())) == 3


def test_the_same_bytes_under_another_name_are_another_plan(cache, tmp_path):
    """A scenario without a ``name`` is named by its path in the plan (and the bag): a
    copy under another name is a miss, and each plan names its own file."""
    kept = [line for line in FAST.read_text().splitlines() if not line.startswith("name:")]
    calls: list = []
    for name in ("a.yaml", "b.yaml"):
        scenario = tmp_path / name
        scenario.write_text("\n".join(kept) + "\n")
        plan, _ = plan_cache.cached_plan(
            str(scenario), (None, None, False), _resolving(scenario, calls)
        )
        assert plan.scenario == resolve_plan(str(scenario), None, None).scenario
    assert calls == [1, 1]


def test_a_damaged_plan_is_resolved_again_and_an_unwritable_cache_costs_only_time(cache, tmp_path):
    scenario = tmp_path / "s.yaml"
    shutil.copy(FAST, scenario)
    calls: list = []
    plan_cache.cached_plan(str(scenario), (None, None, False), _resolving(scenario, calls))
    (kept,) = cache.iterdir()
    kept.write_text('{"format": "etoc-plan/1", "agents": [')  # cut short
    plan, said = plan_cache.cached_plan(
        str(scenario), (None, None, False), _resolving(scenario, calls)
    )
    assert calls == [1, 1] and said.startswith("resolved and kept") and plan.ids == [1, 2, 3]
    shutil.rmtree(cache)
    cache.write_text("a file where the cache folder should be")
    plan, said = plan_cache.cached_plan(
        str(scenario), (None, None, False), _resolving(scenario, calls)
    )
    assert plan.ids == [1, 2, 3] and "not kept in the plan cache" in said


def test_off_resolves_every_time(monkeypatch, tmp_path):
    monkeypatch.setenv("ETOC_PLAN_CACHE", "off")
    calls: list = []
    for _ in range(2):
        _, said = plan_cache.cached_plan(str(FAST), (None, None, False), _resolving(FAST, calls))
    assert calls == [1, 1] and said == "resolved (no plan cache)"


def test_the_default_folder_is_the_users_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("ETOC_PLAN_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert plan_cache.cache_folder() == tmp_path / "etoc" / "plans"


def test_the_supervisors_plan_says_where_it_came_from_and_bad_input_still_fails(cache, tmp_path):
    run = {**RUN_DEFAULTS, **SUPERVISOR_DEFAULTS}
    notes: list[str] = []
    for _ in range(2):
        plan = run_plan(str(FAST), run, [1, 2, 3], notes.append)
    assert plan.ids == [1, 2, 3]
    assert notes[0].startswith("plan resolved and kept") and notes[1].startswith(
        "plan from the plan cache"
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("agents: [")
    with pytest.raises(EtocError):
        run_plan(str(bad), run, [1], notes.append)
    assert not any(p.read_text().startswith("agents") for p in cache.iterdir())
    assert os.listdir(cache) and len(os.listdir(cache)) == 1  # nothing kept of the bad file


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_a_supervisor_on_a_kept_plan_imports_no_scenario_machinery(tmp_path):
    """The point of the cache: sympy, scipy and networkx were 1.2-1.6 s of the 2.3-2.7 s of
    CPU a supervisor took for the tuned example (docs/deployment.md#the-plan-cache)."""
    code = (
        "import sys, etoc_agent.ros.supervisor_node;"
        "from etoc_agent.runtime.run_setup import run_plan;"
        "from etoc_agent.runtime.contracts import RUN_DEFAULTS, SUPERVISOR_DEFAULTS;"
        f"run_plan({str(FAST)!r}, {{**RUN_DEFAULTS, **SUPERVISOR_DEFAULTS}}, [1, 2, 3], print);"
        "print(sorted({m.split('.')[0] for m in sys.modules}"
        " & {'sympy', 'control', 'scipy', 'networkx'}))"
    )
    env = {**os.environ, "ETOC_PLAN_CACHE": str(tmp_path / "plans")}
    runs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
        for _ in range(2)
    ]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr + runs[1].stderr
    first, second = (r.stdout.splitlines() for r in runs)
    assert first[0].startswith("plan resolved and kept") and first[1] != "[]"
    assert second[0].startswith("plan from the plan cache") and second[1] == "[]"
