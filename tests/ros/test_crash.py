"""A supervisor killed with SIGKILL at each point of a run, and what the bag is afterwards.

Kill points: before ticking, early, mid-run, while stopping, after the finish. Each run
is started with ``scripts/launch.sh`` on its own domain; each kill waits on a condition
of the run (the live ``metadata.yaml``'s counts, a stop tick in the bag, the MCAP's end
magic), never on a sleep. After each, launch.sh must have named the death and recovered
the bag, and the bag must open with rosbags ``AnyReader``, ``mcap``'s indexed reader and
``mcap-ros2-support`` decoding, with the count ``metadata.yaml`` states, hold at least
what was on disk at the kill (the complete chunks), and ``etoc inspect`` must say how the
run ended.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from etoc_agent.records.reader import read_bag
from etoc_agent.records.writer import SYNC_S
from etoc_agent.runtime.contracts import LOCKSTEP_BATCH_TICKS, LOCKSTEP_LEAD_TICKS
from etoc_plant_sim.scenario import load_scenario
from tests.support.deploy import FAST, ROOT, alive, pids, start, still_running
from tests.support.rosenv import wait_until

pytestmark = pytest.mark.ros

THEOREM = ROOT / "scenarios" / "paper_example_theorem.yaml"
MAGIC = b"\x89MCAP0\r\n"
LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # a light poll: the run has the CPU


def live_counts(bag: Path) -> dict[str, int]:
    """Per topic, the messages metadata.yaml says are on disk (empty before the first)."""
    try:
        text = (bag / "metadata.yaml").read_text()
        info = yaml.load(text, Loader=LOADER)["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, TypeError, KeyError):
        return {}
    return {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }


def mcap_finished(bag: Path) -> bool:
    try:
        with open(next(bag.glob("*.mcap")), "rb") as f:
            f.seek(-len(MAGIC), os.SEEK_END)
            return f.tell() > len(MAGIC) and f.read() == MAGIC
    except (OSError, StopIteration):
        return False


def stop_tick_recorded(bag: Path) -> bool:
    from etoc_plant_sim.errors import EtocError

    try:
        return any(m.stop for m in read_bag(bag).messages.get("/etoc/tick", []))
    except (EtocError, OSError):
        return False


def read_with_every_reader(bag: Path) -> dict[str, int]:
    """Counts per topic; rosbags, mcap (indexed) and mcap-ros2 must agree with metadata.yaml."""
    from rosbags.highlevel import AnyReader

    stated = live_counts(bag)
    with AnyReader([bag]) as reader:
        by_rosbags: dict[str, int] = {}
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            by_rosbags[conn.topic] = by_rosbags.get(conn.topic, 0) + 1
    with open(next(bag.glob("*.mcap")), "rb") as f:
        indexed = sum(1 for _ in make_reader(f).iter_messages())
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = sum(1 for _ in reader.iter_decoded_messages())
    total = sum(stated.values())
    assert sum(by_rosbags.values()) == indexed == decoded == total
    assert {t: c for t, c in stated.items() if c} == by_rosbags
    return stated


def kill_supervisor(
    out: Path, proc: subprocess.Popen, held: tuple[int, ...] = ()
) -> tuple[str, dict[str, int]]:
    """SIGKILL the supervisor; returns launch.sh's output and what was on disk just before.
    ``held``: agents stopped with SIGSTOP, let go so that they see launch.sh's TERM."""
    supervisor, *agents = pids(out)
    on_disk = live_counts(out / "bag")
    os.kill(supervisor, signal.SIGKILL)
    for pid in held:
        os.kill(pid, signal.SIGCONT)
    stdout, stderr = proc.communicate(timeout=120)
    wait_until(lambda: not any(alive(p) for p in agents), 15)
    assert proc.returncode == 128 + signal.SIGKILL, stdout + stderr
    assert "the supervisor died (SIGKILL, status 137)" in stderr, stderr
    assert "recovering the bag" in stderr, stderr
    return stdout + stderr, on_disk


def check(out: Path, on_disk: dict[str, int], ended: str) -> dict[str, int]:
    bag = out / "bag"
    counts = read_with_every_reader(bag)
    for topic, count in on_disk.items():  # the complete chunks at the kill, at least
        assert counts.get(topic, 0) >= count, topic
    done = subprocess.run(["etoc", "inspect", str(bag)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert f"ended {ended}" in done.stdout.splitlines()[0], done.stdout
    rec = read_bag(bag)
    assert rec.complete and rec.result["ended"] == ended
    print(  # the numbers README's fault table states (pytest -s)
        f"\n{out.name}: on disk at the kill {sum(on_disk.values())} messages, after recovery "
        f"{sum(counts.values())}; {rec.result.get('recovered')}; {rec.result['detail']}"
    )
    for i, reports in rec.tick_reports().items():  # gapless up to the cut
        ticks = [m.tick for m in reports]
        assert ticks == list(range(-1, len(ticks) - 1)), f"agent {i}"
    return counts


def test_killed_before_ticking(tmp_path):
    out = tmp_path / "before"
    proc = start(FAST, out)
    _, *agents = pids(out)
    for pid in agents:  # held before they can get ready: no tick can start
        os.kill(pid, signal.SIGSTOP)
    wait_until(lambda: live_counts(out / "bag").get("/etoc/plan"), 60, lambda: still_running(proc))
    assert "agents ready" not in (out / "logs" / "supervisor.log").read_text()
    _, on_disk = kill_supervisor(out, proc, tuple(agents))
    counts = check(out, on_disk, "cut short")
    assert counts["/etoc/plan"] == 1 and counts.get("/etoc/tick", 0) == 0
    assert "cut short at tick 0, t = 0 s" in read_bag(out / "bag").result["detail"]


def test_killed_early(tmp_path):
    out = tmp_path / "early"
    proc = start(FAST, out, "--duration", "30")
    wait_until(
        lambda: live_counts(out / "bag").get("/clock", 0) >= 3, 60, lambda: still_running(proc)
    )
    _, on_disk = kill_supervisor(out, proc)
    check(out, on_disk, "cut short")


def test_killed_mid_run_and_metadata_was_live(tmp_path):
    """The issue's case: paper_example_theorem.yaml, killed 4 s into ticking."""
    out = tmp_path / "mid"
    h = load_scenario(THEOREM).params.h
    proc = start(THEOREM, out, "--duration", "20")
    rewrites: set[int] = set()  # the mtime (ns) of each version of metadata.yaml seen
    polls: list[int] = []  # when we looked (ns, the same clock as mtime)

    def four_seconds_in() -> bool:
        meta = out / "bag" / "metadata.yaml"
        polls.append(time.time_ns())
        with contextlib.suppress(OSError):
            rewrites.add(meta.stat().st_mtime_ns)
        batches = live_counts(out / "bag").get("/etoc/agent_1/trajectory", 0)
        return batches * LOCKSTEP_BATCH_TICKS * h >= 4.0

    wait_until(four_seconds_in, 120, lambda: still_running(proc, 0.02))
    _, on_disk = kill_supervisor(out, proc)
    check(out, on_disk, "cut short")
    rec = read_bag(out / "bag")
    last = rec.messages["/clock"][-1].clock  # the slowest agent's completed tick, t_k
    tick = round((last.sec + last.nanosec * 1e-9) / h)
    assert tick * h >= 4.0 - LOCKSTEP_LEAD_TICKS * h  # at most the lead behind agent 1
    # Rewritten at most 1 s apart while it ran. Rewrites are at least SYNC_S apart, so
    # between two we saw, none was missed if we looked at least every SYNC_S in between;
    # an interval in which this poll was starved for longer says nothing and is left out.
    gaps = []
    for a, b in itertools.pairwise(sorted(rewrites)):
        looks = [p for p in polls if p >= a]
        looks = looks[: next((n for n, p in enumerate(looks) if p >= b), len(looks)) + 1]
        if all(q - p < SYNC_S * 1e9 for p, q in itertools.pairwise(looks)):
            gaps.append((b - a) / 1e9)
    assert len(gaps) >= 3 and max(gaps) <= 1.0, gaps
    print(f"metadata.yaml: {len(gaps)} intervals seen whole, at most {max(gaps):.3f} s")
    assert rec.result["ticks_completed"] == tick  # the cut is where the last /clock says


def test_killed_while_stopping(tmp_path):
    """An agent frozen at the very end sends no final report: the supervisor waits for it
    (agent timeout 60 s) after the stop tick, and is killed in that wait."""
    out = tmp_path / "stopping"
    proc = start(FAST, out, "--duration", "2", "--fault", "freeze:1:2", "--agent-timeout", "60")
    wait_until(lambda: stop_tick_recorded(out / "bag"), 120, lambda: still_running(proc, 0.5))
    _, on_disk = kill_supervisor(out, proc)
    check(out, on_disk, "cut short")
    rec = read_bag(out / "bag")
    n_ticks = int(rec.run["n_ticks"])
    assert rec.result["ticks_completed"] == n_ticks
    assert all(len(r) == n_ticks + 1 for r in rec.tick_reports().values())  # every tick in


def test_killed_after_the_finish(tmp_path):
    out = tmp_path / "after"
    proc = start(FAST, out, "--duration", "1")
    wait_until(lambda: mcap_finished(out / "bag"), 120, lambda: still_running(proc, 0.001))
    output, on_disk = kill_supervisor(out, proc)
    assert "intact" in output and "metadata.yaml regenerated" in output
    # The metadata.yaml in place at the kill was already the final one.
    counts = check(out, on_disk, "normal")
    assert on_disk == counts
