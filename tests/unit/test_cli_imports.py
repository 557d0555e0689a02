"""``etoc``'s parser, and the commands that need no numerics, import neither sympy nor
scipy: they cost 1.6 s of every ``etoc`` call, ``launch.sh``'s two ``etoc keys`` calls
per launch among them (launch.sh measured 7.5 s before, with the keys, 3.6 s without)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.support.deploy import PAPER

PROBE = """
import json, sys
from etoc_agent.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print(json.dumps(sorted(m for m in ("sympy", "scipy") if m in sys.modules)), file=sys.stderr)
"""


def _heavy(*argv: str) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, check=True
    )
    return json.loads(out.stderr.strip().splitlines()[-1])


def test_keys_and_help_import_no_numerics(tmp_path):
    assert _heavy("--help") == []
    assert _heavy("keys", str(PAPER), "--out", str(tmp_path / "keys")) == []
    assert _heavy("keys", str(PAPER), "--check", str(tmp_path / "keys")) == []


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_a_command_that_simulates_does_import_them():
    """The probe sees the imports where they happen (so the test above can fail)."""
    assert _heavy("audit", str(PAPER)) == ["scipy", "sympy"]
