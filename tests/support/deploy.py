"""Start ``scripts/launch.sh`` the way a user does, and read what it leaves behind."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

from tests.support.rosenv import fresh_domain_id, wait_until

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "scripts" / "launch.sh"
PAPER = ROOT / "scenarios" / "paper_example.yaml"
FAST = ROOT / "tests" / "data" / "fast_consensus.yaml"


def start(scenario: Path, out: Path, *options: str, domain: int | None = None) -> subprocess.Popen:
    """``launch.sh SCENARIO --out OUT --domain-id <fresh> OPTIONS`` in the background."""
    return subprocess.Popen(
        [
            "bash",
            str(LAUNCH),
            str(scenario),
            "--out",
            str(out),
            "--domain-id",
            str(fresh_domain_id() if domain is None else domain),
            *options,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=dict(os.environ),
        # As from a terminal: a shell started in the background by a non-interactive shell
        # (as CI may start the suite) inherits SIGINT ignored, and bash cannot trap a signal
        # ignored on entry, so launch.sh's Ctrl-C handling would never run.
        preexec_fn=_default_sigint,
    )


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def launch(scenario: Path, out: Path, *options: str, timeout: float = 240) -> tuple[int, str]:
    """Run to the end; returns (exit status, stdout + stderr)."""
    proc = start(scenario, out, *options)
    stdout, stderr = proc.communicate(timeout=timeout)
    return proc.returncode, stdout + stderr


def pids(out: Path) -> list[int]:
    """The supervisor's pid, then each agent process's, as launch.sh wrote them."""
    path = out / "pids"
    wait_until(path.exists, 60)
    return [int(p) for p in path.read_text().split()]


def scheduling_policies(pid: int) -> set[int]:
    """The scheduling policies of ``pid``'s threads (0 normal, 3 ``SCHED_BATCH``)."""
    policies = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:  # the thread ended meanwhile
            continue
        policies.add(int(stat[stat.rindex(")") + 2 :].split()[38]))  # field 41, policy
    return policies


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped) counts as gone.
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"


def wait_running(out: Path, timeout: float = 60) -> None:
    """Until the supervisor logs that every agent is ready and ticks have started."""
    log = out / "logs" / "supervisor.log"
    wait_until(lambda: log.exists() and "agents ready" in log.read_text(), timeout)


def recorded_clock_ticks(out: Path) -> int:
    """How many /clock messages the (still growing) bag holds so far."""
    from etoc_agent.records.reader import read_bag
    from etoc_plant_sim.errors import EtocError

    try:
        return len(read_bag(out / "bag").messages.get("/clock", []))
    except (EtocError, OSError):
        return 0


def wait_on(proc: subprocess.Popen, interval: float = 0.1) -> bool:
    """Block up to ``interval`` on the run's end; whether it has ended. As ``wait_until``'s
    poll it waits on the process itself, so a condition the run's end settles is looked
    at again at once."""
    try:
        proc.wait(timeout=interval)
    except subprocess.TimeoutExpired:
        return False
    return True


def still_running(proc: subprocess.Popen, interval: float = 0.1) -> None:
    """Block up to ``interval`` on the run itself; a run that ended early fails the test.

    Used as ``wait_until``'s poll: re-reading a growing bag in a busy loop would take the
    CPU from the processes under test.
    """
    if wait_on(proc, interval):
        raise AssertionError(f"launch.sh ended early with status {proc.returncode}")


def wait_mid_run(
    out: Path, ticks: int = 20, timeout: float = 60, proc: subprocess.Popen | None = None
) -> None:
    """Until the run is under way: every agent ready and ``ticks`` clock steps recorded."""
    poll = None if proc is None else lambda: still_running(proc)
    log = out / "logs" / "supervisor.log"
    wait_until(lambda: log.exists() and "agents ready" in log.read_text(), timeout, poll)
    wait_until(lambda: recorded_clock_ticks(out) > ticks, timeout, poll)
