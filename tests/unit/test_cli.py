"""The etoc command line: JSON shape, outputs, one-line errors with exit status 2."""

import json
import os
import subprocess
import sys

import pytest
import yaml

from etoc_agent.cli.main import main


def _write(tmp_path, data, name="s.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return str(p)


def test_simulate_json(root, capsys):
    rc = main(
        ["simulate", str(root / "scenarios" / "paper_example.yaml"), "--duration", "2", "--json"]
    )
    out, err = capsys.readouterr()
    assert rc == 0 and err == ""
    data = json.loads(out)
    assert set(data) == {"scenario", "y_star", "t_final", "max_abs_error", "agents"}
    assert data["t_final"] == pytest.approx(2.0)
    assert [a["id"] for a in data["agents"]] == [1, 2, 3, 4]
    assert set(data["agents"][0]) == {
        "id",
        "comm_events",
        "control_events",
        "y",
        "z",
        "min_comm_interval",
        "min_control_interval",
    }


def test_simulate_out_and_table(root, tmp_path, capsys):
    out_dir = tmp_path / "run"
    rc = main(
        [
            "simulate",
            str(root / "scenarios" / "paper_example.yaml"),
            "--duration",
            "1",
            "--h",
            "0.02",
            "--out",
            str(out_dir),
        ]
    )
    out, _ = capsys.readouterr()
    assert rc == 0 and "agent" in out
    assert sorted(os.listdir(out_dir)) == [
        "events.csv",
        "run.json",
        "summary.json",
        "trajectory.csv",
    ]
    summary = json.loads((out_dir / "summary.json").read_text())
    lines = (out_dir / "events.csv").read_text().splitlines()
    assert lines[0] == "tick,t,agent,kind,z,v,u"
    n_events = sum(a["comm_events"] + a["control_events"] for a in summary["agents"])
    assert len(lines) - 1 == n_events
    traj = (out_dir / "trajectory.csv").read_text().splitlines()
    assert traj[0] == "tick,t,agent,x1,x2,x3,y,z,v,u" and len(traj) == 1 + 4 * 51
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]


def test_audit_reports_and_exits_zero(root, capsys):
    assert main(["audit", str(root / "scenarios" / "paper_example.yaml")]) == 0
    out, _ = capsys.readouterr()
    assert "FAILS  Lemma 1: beta" in out and "holds  A2 strongly connected" in out
    assert main(["audit", str(root / "scenarios" / "paper_example.yaml"), "--json"]) == 0
    assert not json.loads(capsys.readouterr().out)["all_hold"]


def _base(paper_dict):
    return paper_dict


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(parms={}), "unknown key parms"),
        (lambda d: d["agents"][2].update(B=[0, 1, 1], C=[0, 1, 0]), "agent 3: regulator equations"),
        (lambda d: d["agents"][0].update(K1=[0.5]), "agent 1: A \\+ B K1 is not Hurwitz"),
        (
            lambda d: d["graph"].update(edges=["1 -> 2", "3 -> 1", "2 -> 3", "3 -> 4"]),
            "strongly connected",
        ),
        (
            lambda d: d["graph"].update(
                edges=["1 -> 2", "3 -> 1", "2 -> 3", "3 -> 4", "4 -> 3", [1, 3, 2.0], [3, 2, 2.0]]
            ),
            "weight-balanced",
        ),
        (lambda d: d["agents"][0].update(cost="__import__('os').system('x')"), "not allowed"),
    ],
)
@pytest.mark.parametrize("command", ["simulate", "audit"])
def test_errors_one_line_exit_2(paper_dict, tmp_path, capsys, mutate, match, command):
    mutate(paper_dict)
    rc = main([command, _write(tmp_path, paper_dict), "--json"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("etoc: error: ") and "Traceback" not in err
    import re

    assert re.search(match, err)


def test_missing_and_non_yaml_files(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "nope.yaml")]) == 2
    assert "No such file" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("agents: [\n  - {")
    assert main(["audit", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("etoc: error: ") and err.count("\n") == 1


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_subprocess_printed_agent3(root):
    env = dict(os.environ, PYTHONPATH=str(root))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "etoc_agent.cli.main",
            "simulate",
            str(root / "tests" / "data" / "paper_printed_agent3.yaml"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=root,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "regulator equations" in proc.stderr and "singular" in proc.stderr


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_etoc_agent_does_not_import_rclpy():
    code = (
        "import sys, etoc_agent.cli.main, etoc_agent.runtime.supervision, etoc_plant_sim.twin;"
        " print('rclpy' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=os.getcwd()),
        timeout=120,
    )
    assert out.stdout.strip() == "False"
