"""Checks of what ``etoc report`` writes, shared by the twin and the bag tests."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from matplotlib.image import imread

from etoc_agent.cli.main import main
from etoc_agent.cli.report import DPI, FIGSIZE

DURATION = 2.0
PIXELS = (round(FIGSIZE[1] * DPI), round(FIGSIZE[0] * DPI))


def json_of(argv: list[str], capsys) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


# -- report.md parsing ----------------------------------------------------------------------


def _tables(md: str) -> dict[str, list[list[str]]]:
    """``{section title: rows of cells}`` of every per-agent table (first cell an integer)."""
    found: dict[str, list[list[str]]] = {}
    section = ""
    for line in md.splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
        elif line.startswith("| "):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cells[0].isdigit():
                found.setdefault(section, []).append(cells)
    return found


def _num(cell: str) -> float | None:
    return None if cell in ("-", "not reached") else float(cell)


def _close(a: float | None, b: float | None, rel: float = 1e-5) -> bool:
    if a is None or b is None:
        return a is b
    return math.isclose(a, b, rel_tol=rel, abs_tol=1e-12)


def check_report(out: Path, expected: dict) -> dict:
    """report.md and report.json agree with each other and with ``expected`` (a summary)."""
    numbers = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text()
    tables = _tables(md)
    conv = {int(r[0]): r for r in tables["Convergence per agent"]}
    events = {int(r[0]): r for r in tables["Events per agent"]}
    base = {int(r[0]): r for r in tables["Against the time-scheduled baseline"]}
    by_id = {a["id"]: a for a in expected["agents"]}
    assert [a["id"] for a in numbers["agents"]] == list(by_id)
    assert (
        numbers["scenario"] == expected["scenario"] and f"# Run report: {numbers['scenario']}" in md
    )
    assert f"y* = {expected['y_star']:.12g}" in md
    assert _close(numbers["max_abs_error"], expected["max_abs_error"], 1e-12)
    for a in numbers["agents"]:
        i, want = a["id"], by_id[a["id"]]
        # report.json against etoc simulate/inspect --json
        assert a["broadcasts"] == want["comm_events"], f"agent {i} broadcasts"
        assert a["control_updates"] == want["control_events"], f"agent {i} control updates"
        assert a["y"] == want["y"]
        assert _close(a["final_error"], abs(want["y"] - expected["y_star"]), 1e-12)
        assert _close(a["min_comm_interval"], want["min_comm_interval"], 1e-12)
        assert _close(a["min_control_interval"], want["min_control_interval"], 1e-12)
        # report.md against report.json
        assert int(events[i][1]) == a["broadcasts"] and int(events[i][2]) == a["control_updates"]
        assert _close(_num(events[i][3]), a["min_comm_interval"])
        assert _close(_num(events[i][4]), a["median_comm_interval"])
        assert _close(_num(conv[i][2]), a["final_error"])
        assert _close(_num(conv[i][3]), a["time_to_0.01"])
        assert _close(_num(conv[i][4]), a["time_to_0.001"])
        b = a["baseline"]
        assert b == numbers["n_ticks"] + 1
        assert (
            int(base[i][2]) == b - a["broadcasts"] and int(base[i][5]) == b - a["control_updates"]
        )
        assert _close(float(base[i][3]), round(100 * a["broadcasts"] / b, 2), 1e-9)
    assert "## Audit" in md and ("FAILS" in md or "holds" in md)
    return numbers


def check_png(path: Path, red: bool = False) -> None:
    img = imread(path)
    assert img.shape[:2] == PIXELS, f"{path.name}: {img.shape}"
    rgb = img[..., :3]
    background = rgb[0, 0]
    differs = np.any(np.abs(rgb - background) > 0.05, axis=-1).mean()
    assert differs > 0.02, f"{path.name}: only {differs:.1%} of pixels drawn"
    if red:
        reds = (rgb[..., 0] > 0.8) & (rgb[..., 1] < 0.3) & (rgb[..., 2] < 0.3)
        assert reds.sum() > 50, f"{path.name}: no red (communication) marks"
