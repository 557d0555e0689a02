"""A deliberately overloaded realtime run says so: which process, how far behind, its CPU.

Four agents in one process at a real-time factor of 300 must take 120 000 ticks a second
on one core. They cannot (at 40, a fast moment of a CI machine kept up; at 100, once the
process stepped its agents as one stack, it kept within 65 ms), and fall behind, some
runs far enough to end on the lag tolerance. Its record, ``etoc inspect`` and the
launcher's last line all name the overload; a failed run's detail leads with it.
"""

from __future__ import annotations

import re
import subprocess

import pytest

from etoc_agent.records.reader import read_bag
from etoc_agent.runtime.contracts import EXIT_FAULT
from etoc_agent.runtime.overload import OVERLOAD_LAG_S
from tests.support.deploy import ROOT, launch

pytestmark = pytest.mark.ros

TUNED = ROOT / "scenarios" / "paper_example_tuned.yaml"
WORDS = re.compile(
    r"overloaded: agents 1-4 \(process 1\) fell (\d+) ms behind; that process used "
    r"([0-9.]+) of a core"
)


def test_an_overloaded_run_names_the_process_its_lag_and_its_cpu(tmp_path):
    out = tmp_path / "run"
    options = ("--clock", "realtime", "--real-time-factor", "300", "--agents-per-process", "4")
    status, output = launch(TUNED, out, *options, "--duration", "240")
    assert status in (0, EXIT_FAULT), output
    (last,) = [line for line in output.splitlines() if line.startswith("launch.sh: bag: ")]
    assert WORDS.search(last), last
    result = read_bag(out / "bag").result
    assert result is not None
    words = WORDS.search(result["overloaded"])
    assert words, result["overloaded"]
    if status == EXIT_FAULT:
        assert result["detail"].startswith(result["overloaded"]), result["detail"]
    (episode,) = result["overload"]
    assert episode["agents"] == [1, 2, 3, 4] and episode["max_lag_s"] > OVERLOAD_LAG_S
    # One single-threaded process trying to do the work of more than one core: 1.05 and
    # 1.07 of a core alone on this machine, 0.27 beside the suite's other worker.
    assert 0.1 < episode["cpu_cores"] <= 1.6, episode
    assert int(words.group(1)) == round(episode["max_lag_s"] * 1e3)
    shown = subprocess.run(
        ["etoc", "inspect", str(out / "bag")], capture_output=True, text=True, check=True
    )
    assert "OVERLOADED: agents 1-4 (process 1)" in shown.stdout, shown.stdout
    # Stopped mid-catch-up, an agent once printed rcl's "publisher's context is invalid".
    # A fault's stop tick reaches the starved agents too: the supervisor stays while live
    # agents lack FINAL (contracts.STOP_LINGER_S); none waits out its patience.
    for log in (out / "logs").glob("agent_*.log"):
        text = log.read_text()
        assert "Traceback" not in text, text[-2000:]
        assert "no tick from the supervisor" not in text, text[-2000:]
