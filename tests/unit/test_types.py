"""The type check is what stops an output kind nobody handles: mypy fails on one."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.support.deploy import ROOT

GOOD = """
from typing import assert_never

from etoc_agent.runtime.protocol import Publish
from etoc_agent.runtime.supervision import ClockTo, Order, RunEnd, Running, SendTick


def agent(out: Publish) -> None:
    kind = out.kind
    match kind:
        case "state" | "control" | "ack" | "batch" | "report" | "checkpoint" | "command":
            return
        case "dropped":
            return
        case _:
            assert_never(kind)


def supervisor(out: Order) -> None:
    match out:
        case ClockTo() | SendTick() | Running():
            return
        case RunEnd():
            return
        case _:
            assert_never(out)
"""


def _mypy(tmp_path: Path, source: str) -> subprocess.CompletedProcess:
    path = tmp_path / "snippet.py"
    path.write_text(textwrap.dedent(source))
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"), str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )


def test_handling_every_kind_type_checks(tmp_path):
    done = _mypy(tmp_path, GOOD)
    assert done.returncode == 0, done.stdout


@pytest.mark.parametrize(
    ("change", "complaint"),
    [
        (("Publish", "Publish\n\nPublish('stat', 1)\n"), "incompatible type \"Literal['stat']\""),
        (('        case "dropped":\n            return\n', ""), "assert_never"),
        (("        case RunEnd():\n            return\n", ""), "assert_never"),
    ],
)
def test_an_unknown_or_unhandled_kind_fails_the_type_check(tmp_path, change, complaint):
    old, new = change
    assert old in GOOD
    done = _mypy(tmp_path, GOOD.replace(old, new, 1) if old != "Publish" else GOOD + new)
    assert done.returncode == 1 and complaint in done.stdout, done.stdout
