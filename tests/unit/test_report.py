"""Issue 5: run tables (frames), figures, report.md, the four-mode comparison, CSV export.

Twin-folder tests are fast and ROS-free; the bag tests share one short recorded run.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from etoc_agent.cli.main import main
from etoc_agent.cli.report import FIGURES, _fault_lines, fault_numbers, report
from etoc_agent.records.frames import read as read_frames
from etoc_plant_sim.metrics import baseline_count, time_to_tolerance, twin_time_to_tolerance
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.twin import run_twin
from tests.support.deploy import FAST, PAPER
from tests.support.reports import DURATION, check_png, check_report, json_of


@pytest.fixture(scope="module")
def twin_dir(tmp_path_factory) -> Path:
    """``etoc simulate PAPER --duration 2 --out DIR``."""
    out = tmp_path_factory.mktemp("twin") / "run"
    assert main(["simulate", str(PAPER), "--duration", str(DURATION), "--out", str(out)]) == 0
    return out


# -- twin folders ---------------------------------------------------------------------------


def test_simulate_out_writes_a_self_describing_run_json(twin_dir):
    run = json.loads((twin_dir / "run.json").read_text())
    assert run["scenario"] == "paper_example" and run["scenario_file"] == str(PAPER.resolve())
    assert (run["h"], run["duration"], run["n_ticks"]) == (0.01, DURATION, 200)
    assert run["modes"] == {"communication": "event", "control": "event"}
    assert run["y_star"] == load_scenario(PAPER).y_star


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_twin_report_matches_simulate_json(twin_dir, tmp_path, capsys):
    summary = json_of(["simulate", str(PAPER), "--duration", str(DURATION), "--json"], capsys)
    out = tmp_path / "report"
    assert main(["report", str(twin_dir), "--out", str(out)]) == 0
    capsys.readouterr()
    numbers = check_report(out, summary)
    assert numbers["source"] == "twin" and numbers["audit"]["available"]
    assert sorted(os.listdir(out)) == sorted([*FIGURES, "csv", "report.json", "report.md"])
    assert sorted(os.listdir(out / "csv")) == ["events.csv", "trajectory.csv"]
    for name in FIGURES:
        check_png(out / name, red=name == "events.png")
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_time_to_tolerance_of_report_equals_the_twins(tmp_path, capsys):
    """A run that converges: the report's times equal those computed on the twin result."""
    twin = tmp_path / "fast"
    assert main(["simulate", str(FAST), "--duration", "15", "--out", str(twin)]) == 0
    assert main(["report", str(twin), "--out", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    numbers = json.loads((tmp_path / "r" / "report.json").read_text())
    res = run_twin(load_scenario(FAST), duration=15, record_events=False)
    for tol in (1e-2, 1e-3):
        want = twin_time_to_tolerance(res, tol)
        got = {a["id"]: a[f"time_to_{tol:g}"] for a in numbers["agents"]}
        assert got == want
    assert all(a["time_to_0.01"] is not None for a in numbers["agents"])
    assert numbers["agents"][2]["time_to_0.001"] is None  # not within 1e-3 after 15 s
    assert "not reached" in (tmp_path / "r" / "report.md").read_text()


def _fault_section(md: str) -> str:
    return md.split("## Faults and message accounting", 1)[1].split("\n## ", 1)[0]


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_fault_section_says_a_drift_of_sum_v_does_not_move_the_optimum(twin_dir, tmp_path):
    """The correction of issue 10: sum v drifts under loss, the optimum does not move."""
    md = report(read_frames(twin_dir), tmp_path / "r")
    section = _fault_section(md.read_text())
    assert "injected fault: none" in section
    assert "its drift alone does not move the optimum" in section
    assert "moves off" not in section and "received no broadcast" not in section
    assert json.loads((md.parent / "report.json").read_text())["faults"]["held_links"] == []


def test_fault_section_names_a_link_that_delivered_nothing_after_t0(twin_dir):
    """A link whose receiver got only the t = 0 broadcast pins the network to that value."""
    run = read_frames(twin_dir)
    z1 = float(run.trajectory.query("tick == 0 and agent == 1")["z"].iloc[0])
    common = {"gaps": 0, "invalid": 0, "accounted": True}
    links = [
        {"from": 1, "to": 2, "sent": 40, "received": 1, "injected_drops": 39, **common},
        {"from": 3, "to": 1, "sent": 30, "received": 30, "injected_drops": 0, **common},
    ]
    run = dataclasses.replace(run, run={**run.run, "result": {"links": links}})
    f = fault_numbers(run)
    assert f["held_links"] == [{"from": 1, "to": 2, "lost": 39, "z_held": z1}]
    lines = "\n".join(_fault_lines(f))
    assert "agent 2 received no broadcast of agent 1 after t = 0 (39 lost)" in lines
    assert f"{abs(z1 - run.y_star):.3g} off y*" in lines and "not at y*" in lines


def test_time_to_tolerance_means_reach_and_stay():
    t = [0.0, 1.0, 2.0, 3.0, 4.0]
    assert time_to_tolerance(t, [1, 0.0, 1, 0.005, 0.0], 0.0, 1e-2) == 3.0
    assert time_to_tolerance(t, [0, 0, 0, 0, 0], 0.0, 1e-2) == 0.0
    assert time_to_tolerance(t, [1, 0, 0, 0, 1], 0.0, 1e-2) is None
    assert time_to_tolerance(t, [1, 0, 0, 0, float("nan")], 0.0, 1e-2) is None
    assert time_to_tolerance([], [], 0.0, 1e-2) is None
    assert baseline_count(3000) == 3001


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_plot_writes_the_five_figures(twin_dir, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["plot", str(twin_dir), "--out", str(out)]) == 0
    assert sorted(os.listdir(out)) == sorted(FIGURES)
    # a second plot replaces the folder whole
    assert main(["plot", str(twin_dir), "--out", str(out)]) == 0
    assert sorted(os.listdir(out)) == sorted(FIGURES)
    check_png(out / "events.png", red=True)
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]


def test_tables_have_the_documented_columns(twin_dir):
    run = read_frames(twin_dir)
    assert run.source == "twin" and run.scenario_file
    assert list(run.events.columns) == ["tick", "t", "agent", "kind"]
    assert list(run.states.columns) == ["agent", "seq", "tick", "t", "z", "v"]
    assert list(run.controls.columns) == ["agent", "seq", "tick", "t", "u", "z", "x1", "x2", "x3"]
    assert list(run.trajectory.columns) == [
        "tick", "t", "agent", "x1", "x2", "x3", "y", "z", "v", "u"
    ]  # fmt: skip
    assert run.telemetry is run.trajectory
    assert len(run.trajectory) == 4 * 201 and run.last_tick == run.n_ticks == 200


def _missing(d: Path) -> Path:
    return d / "nope"


def _neither(d: Path) -> Path:
    (d / "junk").mkdir()
    (d / "junk" / "notes.txt").write_text("not a run")
    return d / "junk"


def _bad_twin_csv(d: Path) -> Path:
    (d / "t").mkdir()
    (d / "t" / "events.csv").write_text("a,b\n1\n2,3,4,5\n")
    (d / "t" / "trajectory.csv").write_text("q\n")
    (d / "t" / "summary.json").write_text("{}")
    return d / "t"


def _bad_mcap(d: Path) -> Path:
    (d / "b").mkdir()
    (d / "b" / "bag_0.mcap").write_bytes(b"not an mcap file")
    return d / "b"


@pytest.mark.parametrize("setup", [_missing, _neither, _bad_twin_csv, _bad_mcap])
@pytest.mark.parametrize("command", ["plot", "report"])
def test_bad_source_exits_2_with_one_line_and_writes_nothing(command, setup, tmp_path, capsys):
    source = setup(tmp_path)
    out = tmp_path / "out" / "result"
    assert main([command, str(source), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("etoc: error: "), captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    assert not (tmp_path / "out").exists()


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_bad_source_from_a_real_process_has_no_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "etoc_agent.cli.main",
            "report",
            str(tmp_path),
            "--out",
            str(tmp_path / "r"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("etoc: error: ")
    assert "neither a bag" in proc.stderr and not (tmp_path / "r").exists()


# -- compare --------------------------------------------------------------------------------


def test_compare_periodic_rows_have_one_event_per_tick_and_event_rows_fewer(capsys):
    table = json_of(["compare", str(FAST), "--duration", "2", "--json"], capsys)
    n = round(2 / 0.01) + 1
    assert table["baseline_per_agent"] == n and table["agent_ids"] == [1, 2, 3]
    rows = {(m["communication"], m["control"]): m for m in table["modes"]}
    assert set(rows) == {(c, u) for c in ("event", "periodic") for u in ("event", "periodic")}
    for (comm, control), m in rows.items():
        for a in m["agents"]:
            if comm == "periodic":
                assert a["broadcasts"] == n
            else:
                assert 0 < a["broadcasts"] < n
            if control == "periodic":
                assert a["control_updates"] == n
            else:
                assert 0 < a["control_updates"] < n
        assert m["max_abs_error"] == max(a["final_error"] for a in m["agents"])
    twin = run_twin(load_scenario(FAST), duration=2, record_events=False)
    ee = rows[("event", "event")]
    assert [a["broadcasts"] for a in ee["agents"]] == [twin.comm_counts[i] for i in (1, 2, 3)]
    assert ee["max_abs_error"] == twin.max_abs_error
    assert main(["compare", str(FAST), "--duration", "2"]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[1].split()[:2] == ["communication", "control"] and len(text) == 6
    assert text[5].split()[:2] == ["periodic", "periodic"] and f"{n} / {n} / {n}" in text[5]


def test_report_shows_the_event_rate_per_window_and_it_adds_up(twin_dir, tmp_path, capsys):
    from etoc_plant_sim.summary import event_rate

    out = tmp_path / "report"
    assert main(["report", str(twin_dir), "--out", str(out)]) == 0
    capsys.readouterr()
    numbers = json.loads((out / "report.json").read_text())
    rate = numbers["event_rate"]
    assert rate["window_s"] == pytest.approx(0.2)  # 2 s run: at most 10 windows
    assert sum(w["broadcasts"] for w in rate["windows"]) == sum(
        a["broadcasts"] for a in numbers["agents"]
    )
    assert sum(w["control_updates"] for w in rate["windows"]) == sum(
        a["control_updates"] for a in numbers["agents"]
    )
    assert "## Event rate over time" in (out / "report.md").read_text()
    # every tick of one agent firing is a share of 1; none, 0
    r = event_rate({1: list(range(11))}, {1: []}, 0.1, 10)
    assert r["windows"][0]["broadcasts_max_share"] == 1.0
    assert r["windows"][0]["control_updates_max_share"] == 0.0
