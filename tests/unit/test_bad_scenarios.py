"""Malformed scenario files: exit status 2, one line naming file and field, nothing written.

Each file in ``tests/bad_scenarios/`` says on a ``# expect: REGEX`` line (one of its first
two) what its message must contain; files that cannot carry a comment are in ``_EXPECT``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from etoc_agent.cli.main import main
from etoc_plant_sim import scenario_yaml
from etoc_plant_sim.errors import ScenarioError
from etoc_plant_sim.scenario import MAX_FILE_BYTES, load_scenario, scenario_from_dict

CORPUS_DIR = Path(__file__).resolve().parents[1] / "bad_scenarios"
CORPUS = sorted(CORPUS_DIR.glob("*.yaml"))
_EXPECT = {"empty.yaml": r"<top level>: expected a mapping, got an empty document"}


def _expected(path: Path) -> str:
    if path.name in _EXPECT:
        return _EXPECT[path.name]
    for line in path.read_bytes().splitlines()[:2]:
        if line.startswith(b"# expect: "):
            return line[len(b"# expect: ") :].decode("ascii")
    raise AssertionError(f"{path.name} has no '# expect: ' line")


def _assert_one_line(err: str, path: Path, expect: str) -> None:
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert err.startswith(f"etoc: error: {path}: "), err
    assert "Traceback" not in err
    assert re.search(expect, err), f"{expect!r} not in {err!r}"


def test_corpus_is_large_enough():
    assert len(CORPUS) >= 25


@pytest.mark.parametrize("path", CORPUS, ids=lambda p: p.stem)
def test_simulate_rejects(path, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["simulate", str(path), "--out", str(out)])
    stdout, err = capsys.readouterr()
    assert rc == 2 and stdout == ""
    _assert_one_line(err, path, _expected(path))
    assert not out.exists() and os.listdir(tmp_path) == []


_AUDIT_SAMPLE = ["empty", "yaml_bomb", "not_utf8", "nonconvex_cost", "printed_agent3", "tabs"]


@pytest.mark.parametrize("name", _AUDIT_SAMPLE)
def test_audit_rejects(name, capsys):
    path = CORPUS_DIR / f"{name}.yaml"
    assert main(["audit", str(path), "--json"]) == 2
    stdout, err = capsys.readouterr()
    assert stdout == ""
    _assert_one_line(err, path, _expected(path))


def test_existing_out_dir_left_alone(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["simulate", str(CORPUS_DIR / "nonconvex_cost.yaml"), "--out", str(out)]) == 2
    capsys.readouterr()
    assert os.listdir(out) == ["keep.txt"] and sorted(os.listdir(tmp_path)) == ["out"]


def _huge_file(tmp_path: Path, size: int) -> Path:
    """A valid scenario padded with comment lines to ``size`` bytes."""
    p = tmp_path / "huge.yaml"
    head = (CORPUS_DIR / "nonconvex_cost.yaml").read_text().replace('"-s**2"', '"s**2"')
    pad = "# " + "x" * 77 + "\n"
    with p.open("w") as fh:
        fh.write(head)
        fh.write(pad * ((size - len(head)) // len(pad)))
        fh.write("#" * (size - fh.tell() - 1) + "\n")
    assert p.stat().st_size == size
    return p


def test_huge_file_rejected_before_parsing(tmp_path, capsys, monkeypatch):
    p = _huge_file(tmp_path, 20 * 2**20)

    def no_parse(*args, **kwargs):
        raise AssertionError("parsed a file over the size limit")

    monkeypatch.setattr(scenario_yaml._StrictLoader, "__init__", no_parse)
    monkeypatch.setattr(Path, "open", no_parse)  # not even read
    t0 = time.perf_counter()
    out = tmp_path / "out"
    assert main(["simulate", str(p), "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 1.0
    _assert_one_line(
        capsys.readouterr().err,
        p,
        rf"<file>: expected at most {MAX_FILE_BYTES} bytes, got {20 * 2**20} bytes",
    )
    assert not out.exists()


def test_file_at_the_limit_loads(tmp_path):
    assert load_scenario(_huge_file(tmp_path, MAX_FILE_BYTES)).name == "nonconvex_cost"


def test_missing_file_and_directory(tmp_path, capsys):
    missing = tmp_path / "nope.yaml"
    assert main(["simulate", str(missing), "--out", str(tmp_path / "o")]) == 2
    _assert_one_line(
        capsys.readouterr().err, missing, r"<file>: expected a readable file, got 'No such file"
    )
    assert main(["audit", str(tmp_path)]) == 2
    _assert_one_line(
        capsys.readouterr().err, tmp_path, r"<file>: expected a regular file, got a directory"
    )
    assert os.listdir(tmp_path) == []


def test_bomb_is_never_expanded(monkeypatch):
    """The composer stops at the first anchor: no alias is ever resolved."""
    calls = []
    original = scenario_yaml._StrictLoader.compose_node

    def counting(self, parent, index):
        calls.append(1)
        return original(self, parent, index)

    monkeypatch.setattr(scenario_yaml._StrictLoader, "compose_node", counting)
    with pytest.raises(ScenarioError, match="YAML aliases are not allowed"):
        load_scenario(CORPUS_DIR / "yaml_bomb.yaml")
    assert len(calls) < 5


@pytest.mark.parametrize(
    "cost", ["abs(s)**2", "s**4 + s**2", "exp(s) + s**2", "cosh(s - 1)", "sqrt(s**2 + 1)"]
)
def test_convex_smooth_costs_accepted(two_agent, cost):
    d = two_agent()
    d["agents"][0]["cost"] = cost
    assert scenario_from_dict(d, "s.yaml").agent(1).cost.text == cost


def test_nonconvex_outside_sample_interval_accepted(two_agent):
    """Convexity is checked on the audit interval when it is given, not everywhere."""
    d = two_agent(audit_interval=[-1, 3])
    d["agents"][0]["cost"] = "s**2 - s**4 / 100"  # f'' = 2 - 0.12 s**2 < 0 for |s| > 4.1
    scenario_from_dict(d, "s.yaml")
    d["params"]["audit_interval"] = [-5, 3]
    with pytest.raises(ScenarioError, match=r"agents\[0\]\.cost: expected a convex cost"):
        scenario_from_dict(d, "s.yaml")


@pytest.mark.parametrize("name", ["yaml_bomb.yaml", "not_utf8.yaml"])
def test_subprocess(name, root, tmp_path):
    path = CORPUS_DIR / name
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "etoc_agent.cli.main", "simulate", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(root)),
        cwd=root,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    _assert_one_line(proc.stderr, path, _expected(path))
    assert not out.exists()


def test_degree_overflow_rejected(two_agent):
    """Finite weights whose in-degree overflows would pass the balance check as nan."""
    d = two_agent()
    d["agents"].append({**d["agents"][1], "id": 3})
    big = 1e308
    d["graph"]["edges"] = [[1, 2, big], [3, 2, big], [2, 1, big], [2, 3, big]]
    with pytest.raises(ScenarioError, match=r"graph\.edges: expected weights with finite"):
        scenario_from_dict(d, "s.yaml")


def test_overrides_are_checked_like_the_file(capsys):
    from etoc_agent.cli.main import main

    good = "scenarios/paper_example.yaml"
    assert main(["simulate", good, "--h", "1e-300"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "override of params" in err and "ticks" in err
    assert main(["simulate", good, "--duration", "0.001"]) == 2
    assert "override of params.duration" in capsys.readouterr().err
