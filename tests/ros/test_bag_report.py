"""``etoc inspect`` and ``etoc report`` on a real bag: equal to the twin folder in lockstep."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from etoc_agent.cli.main import main
from etoc_agent.cli.report import FIGURES
from etoc_agent.records.frames import read as read_frames
from etoc_agent.records.reader import read_bag
from tests.support.deploy import PAPER, launch
from tests.support.reports import DURATION, check_png, check_report, json_of

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def twin_dir(tmp_path_factory) -> Path:
    """``etoc simulate PAPER --duration 2 --out DIR``."""
    out = tmp_path_factory.mktemp("twin") / "run"
    assert main(["simulate", str(PAPER), "--duration", str(DURATION), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def bag_dir(tmp_path_factory) -> Path:
    """One short lockstep run of the paper example through launch.sh."""
    out = tmp_path_factory.mktemp("bag") / "run"
    status, output = launch(PAPER, out, "--duration", str(DURATION))
    assert status == 0, output
    return out / "bag"


# -- bags -----------------------------------------------------------------------------------


def test_bag_report_matches_inspect_json_and_the_twin_folder(bag_dir, twin_dir, tmp_path, capsys):
    summary = json_of(["inspect", str(bag_dir), "--json"], capsys)
    out = tmp_path / "report"
    assert main(["report", str(bag_dir), "--out", str(out)]) == 0
    capsys.readouterr()
    numbers = check_report(out, summary)
    assert numbers["source"] == "bag" and numbers["audit"]["available"]
    for name in FIGURES:
        check_png(out / name, red=name == "events.png")
    csvs = sorted(os.listdir(out / "csv"))
    assert "etoc_agent_1_state.csv" in csvs and "clock.csv" in csvs
    # lockstep: the bag's tables equal the twin folder's, column for column
    bag, twin = read_frames(bag_dir), read_frames(twin_dir)
    for name in ("events", "states", "controls", "trajectory"):
        a, b = getattr(bag, name), getattr(twin, name)
        assert list(a.columns) == list(b.columns), name
        assert len(a) == len(b), name
        for col in a.columns:
            if a[col].dtype.kind == "f":
                np.testing.assert_allclose(a[col], b[col], atol=1e-9, err_msg=f"{name}.{col}")
            else:
                assert (a[col].to_numpy() == b[col].to_numpy()).all(), f"{name}.{col}"


def test_inspect_csv_writes_one_file_per_topic(bag_dir, tmp_path, capsys):
    out = tmp_path / "csv"
    assert main(["inspect", str(bag_dir), "--json", "--csv", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    files = sorted(os.listdir(out))
    assert files == sorted(t.strip("/").replace("/", "_") + ".csv" for t in summary["topics"])
    rows = {  # a trajectory batch is one row per tick it carries
        topic: sum(len(m.tick) for m in msgs)
        for topic, msgs in read_bag(bag_dir).messages.items()
        if topic.endswith("/trajectory")
    }
    for topic, count in summary["topics"].items():
        lines = (out / (topic.strip("/").replace("/", "_") + ".csv")).read_text().splitlines()
        assert len(lines) == rows.get(topic, count) + 1, topic
    header = (out / "etoc_agent_1_state.csv").read_text().splitlines()[0].split(",")
    assert header[:6] == ["agent_id", "seq", "tick", "stamp", "z", "v"]
