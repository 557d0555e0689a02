"""Realtime runs that hold, started through scripts/launch.sh: real processes, real DDS.

Each test runs on a ROS domain of its own and reads back the bag the run recorded.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys

import pytest

from etoc_agent.records.inspect import inspect_summary
from etoc_agent.records.reader import read_bag
from etoc_agent.runtime.contracts import EXIT_SUSPECT
from etoc_plant_sim.scenario import load_scenario
from tests.support.deploy import (
    FAST,
    PAPER,
    ROOT,
    alive,
    launch,
    pids,
    scheduling_policies,
    start,
    still_running,
    wait_mid_run,
)
from tests.support.rosenv import wait_until

pytestmark = pytest.mark.ros


def test_a_realtime_run_longer_than_the_agents_patience_ends_normally(tmp_path):
    """The agents give up after 6 x agent_timeout without a tick message; the
    supervisor's realtime heartbeat keeps a run of 8 s at agent_timeout 1 s going (before
    it, every such run ended in 'stopped answering' at about 6 s)."""
    out = tmp_path / "long"
    timeout, duration = 1.0, 8.0
    assert duration > 6 * timeout
    status, output = launch(
        FAST, out, "--clock", "realtime", "--agent-timeout", str(timeout),
        "--duration", str(duration),
    )  # fmt: skip
    assert status == 0, output
    rec = read_bag(out / "bag")
    summary = inspect_summary(rec)
    assert summary["ended"] == "normal" and summary["detail"] == "run completed", summary
    assert rec.result["ticks_completed"] == round(duration / 0.01)
    logs = "".join(p.read_text() for p in (out / "logs").glob("agent_*.log"))
    assert "no tick from the supervisor" not in logs
    # The heartbeat: a tick message at least every agent_timeout / 2 of the run (+ start, stop).
    assert summary["topics"]["/etoc/tick"] >= duration / (timeout / 2)
    # Bounded lag / skew summaries, in the record and in etoc inspect (JSON and text).
    figures = rec.result["realtime"]
    assert set(figures) == {"lag_s", "skew_s"}
    for q in figures.values():
        assert set(q) == {"p50", "p99", "max"} and q["p50"] <= q["p99"] <= q["max"]
    assert rec.result["lag_seconds"]["1"]["count"] == round(duration / 0.01)
    shown = subprocess.run(
        [sys.executable, "-m", "etoc_agent.cli.main", "inspect", "--json", str(out / "bag")],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert json.loads(shown.stdout)["realtime"] == figures
    text = subprocess.run(
        [sys.executable, "-m", "etoc_agent.cli.main", "inspect", str(out / "bag")],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert "realtime: lag_s (ms) p50 " in text and "; skew_s (ms) p50 " in text


def _kill_agent_mid_run(out, proc, agent_index: int, drop_checkpoint: bool) -> int:
    """SIGKILL the agent process ``agent_index`` (launch.sh's pid order) once the run is
    KILLED_AT simulated seconds in; with ``drop_checkpoint`` its checkpoint goes first (the
    process is stopped meanwhile, so it cannot write another). Returns the killed pid."""
    wait_mid_run(out, ticks=KILLED_AT, timeout=120, proc=proc)
    pid = pids(out)[agent_index]
    assert scheduling_policies(pid) == {0}  # realtime waits end on time: no SCHED_BATCH
    if drop_checkpoint:
        os.kill(pid, signal.SIGSTOP)
        (out / "checkpoints" / f"agent_{agent_index}.json").unlink()
    os.kill(pid, signal.SIGKILL)
    wait_until(lambda: pids(out)[agent_index] != pid, 30, lambda: still_running(proc))
    assert alive(pids(out)[agent_index])  # the pid file names the restarted process
    return pid


# The tuned example settles in about 20 s (the paper's file takes 90 s to 2e-4): killed
# 10 s in, the team has 35 simulated seconds to reach y* again, 15 s of wall time.
RESPAWNED = ROOT / "scenarios" / "paper_example_tuned.yaml"
# Real-time factor 2: at 3, beside another realtime test on two cores, the supervisor fell
# 1-2 wall seconds behind its messages and ended a run on a clock fault it read into that.
RESPAWN_RUN = ("--clock", "realtime", "--respawn", "--duration", "60", "--real-time-factor", "2")
KILLED_AT = 10  # simulated seconds


def test_a_killed_agent_is_respawned_resumes_from_its_checkpoint_and_the_team_reaches_y_star(
    tmp_path,
):
    out = tmp_path / "respawn"
    proc = start(RESPAWNED, out, *RESPAWN_RUN)
    try:
        _kill_agent_mid_run(out, proc, 2, drop_checkpoint=False)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "agent process [2] died (status 137, SIGKILL); restart 1 of 3" in stderr
    rec = read_bag(out / "bag")
    summary = inspect_summary(rec)
    # Clean, unless the host starved it: then it says so, and _accounted_unless_overloaded
    # below checks what it names.
    overloaded = proc.returncode == EXIT_SUSPECT and summary["overloaded"] is not None
    assert proc.returncode == 0 or overloaded, stdout + stderr
    assert summary["ended"] == ("suspect" if overloaded else "normal"), summary
    _converged_unless_starved(rec.result, summary, 1e-3)
    (restart,) = rec.result["restarts"]
    assert restart["agent"] == 2 and restart["incarnation"] == 1
    assert restart["checkpoint_tick"] is not None and restart["outage_ticks"] > 0
    # Its checkpoint is its last reported batch's, or (the checkpoint goes to disk off
    # the tick loop, after the batch goes out, and the kill can land between) the one
    # before's: seen under load, 101 ticks older than its last report.
    (*_, last) = (b for b in rec.per_agent("trajectory")[2] if b.incarnation == 0)
    assert restart["last_tick_before"] == last.tick[-1]
    assert restart["checkpoint_tick"] in (last.tick[-1] + 1, last.tick[0]), (restart, last.tick)
    # (incarnation, seq): no false gap or invalid message. The links from and to agent 2
    # are accounted: its broadcasts in both incarnations, and its in-links' counters
    # carried across by the checkpoint (the latched replay of what it had is not counted
    # twice). Realtime does not promise delivery: other links on a loaded host may lose.
    twos = [link for link in rec.result["links"] if 2 in (link["from"], link["to"])]
    _accounted_unless_overloaded(rec.result, twos)
    assert summary["invalid_messages"] == 0
    text = subprocess.run(
        [sys.executable, "-m", "etoc_agent.cli.main", "inspect", str(out / "bag")],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert "agent 2 restarted (incarnation 1)" in text and "from its checkpoint at tick" in text


def test_an_agent_respawned_without_a_checkpoint_rejoins_from_its_initial_state(tmp_path):
    """No checkpoint: the agent starts again from its initial plant and generator state at
    the current tick. The optimum does not depend on sum v, so the team still converges
    to y*, later than with a checkpoint (measured: see docs/realtime.md). Its state was
    reset, so the run is not clean: it ends "suspect" (exit 3) and says so. The counters
    of the links into it died with it: a link is accounted again only when the latched
    history (500 deep) replayed all its sender had sent, and named where it did not."""
    out = tmp_path / "fresh"
    proc = start(RESPAWNED, out, *RESPAWN_RUN)
    try:
        _kill_agent_mid_run(out, proc, 2, drop_checkpoint=True)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_SUSPECT, stdout + stderr
    rec = read_bag(out / "bag")
    summary = inspect_summary(rec)
    (restart,) = rec.result["restarts"]
    assert restart["agent"] == 2 and restart["checkpoint_tick"] is None
    assert "agent 2 restarted without a checkpoint (incarnation 1" in summary["detail"]
    for link in (x for x in rec.result["links"] if x["to"] == 2):
        adds_up = link["received"] + link["injected_drops"] == link["sent"]
        assert link["accounted"] == adds_up, link
        named = f"link {link['from']} -> 2: not accounted" in summary["detail"]
        assert named == (not adds_up), (link, summary["detail"])
    logs = (out / "logs" / "agent_2.log").read_text()
    assert "no checkpoint at" in logs and "rejoining from the initial state" in logs
    assert summary["ended"] == "suspect", summary
    # From its initial state the team needs time to settle again: the run must leave it
    # SETTLE_AFTER_REJOIN_S (under load the respawn took up to 16 simulated seconds).
    rejoined = restart["resumed_at_tick"] * load_scenario(RESPAWNED).params.h
    assert summary["t_final"] - rejoined >= SETTLE_AFTER_REJOIN_S, (restart, summary)
    _converged_unless_starved(rec.result, summary, NO_CHECKPOINT_TOL)
    # The counters of the links into agent 2 died with it; its own broadcasts, in both
    # incarnations, are accounted (no false gap or invalid from its new sequence numbers).
    from_two = [link for link in rec.result["links"] if link["from"] == 2]
    _accounted_unless_overloaded(rec.result, from_two)
    assert summary["invalid_messages"] == 0


def _accounted_unless_overloaded(result: dict, links: list[dict]) -> None:
    """Each link is accounted; or the run says it was overloaded and the link names what
    it lost, all shown sent, none dropped as invalid. A starved receiver loses broadcasts
    past its reader (256) and its sender's history (500): a CI run lost 178 on 2 -> 3, and
    four of these runs side by side beside two busy loops lost 228-743 per link, each
    named and each run "overloaded: ..." (the sequence numbers are no false gap)."""
    assert links, result["links"]
    for link in links:
        if link["accounted"]:
            continue
        assert result.get("overloaded"), (link, result["detail"])
        assert link["missing"] and link["missing_sent"] and not link["invalid"], link
        assert f"link {link['from']} -> {link['to']}: not accounted: " in result["detail"]


NO_CHECKPOINT_TOL = 1e-3  # measured 1.2e-4 twice (docs/realtime.md)
SETTLE_AFTER_REJOIN_S = 30.0
# Ticks that lag this much (simulated seconds, the team's p99) delay the feedback enough
# to keep the tuned team from settling: three runs beside four busy loops had p99 34, 39,
# 204 ms and ended at |y - y*| 4e-5, 2e-4, 0.11 (the last one named "overloaded").
STARVED_LAG_P99_S = 0.1


def _converged_unless_starved(result: dict, summary: dict, tol: float) -> None:
    """Within ``tol`` of y*; or the host starved the run (its ticks' lag p99 past
    STARVED_LAG_P99_S) and the run named the overload. Delay-free convergence is what
    the paper proves; a starved realtime loop is a delayed one."""
    lag_p99 = result["realtime"]["lag_s"]["p99"]
    if summary["max_abs_error"] < tol:
        return
    assert lag_p99 > STARVED_LAG_P99_S, (lag_p99, summary)
    assert result.get("overloaded") and "overloaded: " in result["detail"], result["detail"]


def test_respawn_is_refused_in_lockstep_in_one_line(tmp_path):
    status, output = launch(PAPER, tmp_path / "x", "--respawn")
    assert status == 2 and "launch.sh: error: --respawn: needs --clock realtime" in output
    assert not (tmp_path / "x" / "bag").exists()


def test_after_three_restarts_a_dead_agent_ends_the_run_naming_it(tmp_path):
    out = tmp_path / "limit"
    proc = start(FAST, out, "--clock", "realtime", "--respawn", "--agent-timeout", "1",
                 "--duration", "600")  # fmt: skip
    try:
        wait_mid_run(out, ticks=2, timeout=120, proc=proc)
        for _ in range(3):  # each death is followed by a restart with a new pid
            pid = pids(out)[2]
            os.kill(pid, signal.SIGKILL)
            wait_until(lambda pid=pid: pids(out)[2] != pid, 30, lambda: still_running(proc))
        os.kill(pids(out)[2], signal.SIGKILL)  # the fourth: no restart left
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stdout + stderr
    assert "restart 3 of 3" in stderr and "died (status 137, SIGKILL); no restart left" in stderr
    # Under load the detail may lead with an overload (a suite run beside other work:
    # "overloaded: agents ... fell ... behind; that process used 0.04 of a core; agent 2
    # stopped answering").
    assert re.search(r"etoc-supervisor: error: (overloaded: .*; )?agent 2 stopped answering",
                     stderr), stderr  # fmt: skip
    # No restart left (launch.sh's SIGUSR1): named after agent_timeout, not the 30-s grace.
    assert "no telemetry for 1.0 s" in stderr, stderr
    summary = inspect_summary(read_bag(out / "bag"))
    assert summary["ended"] == "fault" and "agent 2" in summary["detail"]
