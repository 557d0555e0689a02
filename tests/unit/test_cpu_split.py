"""The agent loop's CPU books (runtime/cpu_split.py): what they log is what the bench reads,
and a phase's CPU lands in that phase."""

from __future__ import annotations

import threading
import time

from etoc_agent.runtime.cpu_split import PHASES, CpuSplit, NoBooks, parse, thread_seconds


def _burn(seconds: float) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def test_a_phases_cpu_lands_in_that_phase_and_the_stack_comes_out_of_its_tick():
    split = CpuSplit()
    _burn(0.02)
    split.mark("receive")
    threading.Event().wait(0.05)  # idle (as in DDS's wait): it must not show up
    split.mark("bus")
    _burn(0.03)
    split.mark("protocol")
    split.add("stack", 0.01, within="protocol")
    s = split.seconds
    assert 0.02 <= s["receive"] < 0.03 and s["bus"] < 0.005
    assert 0.019 <= s["protocol"] < 0.03 and s["stack"] == 0.01
    assert set(s) == set(PHASES)


def test_the_logged_split_reads_back_and_the_threads_are_taken_from_the_start():
    split = CpuSplit()
    _burn(0.05)
    split.mark("send")
    line = f"[INFO] [123.4] [etoc_agent_1]: {split.render()}"
    got = parse(f"earlier line\n{line}\nagents [1] done: ...\n")
    assert got is not None
    assert set(got) == set(PHASES) | {"main_threads", "dds_threads", "other_threads"}
    assert abs(got["send"] - split.seconds["send"]) <= 5e-4
    # /proc counts in clock ticks (10 ms): the main thread's 50 ms, since the split began
    assert 0.03 <= got["main_threads"] <= 0.2 and got["dds_threads"] >= 0.0
    assert parse("no split here") is None


def test_thread_seconds_names_this_thread_main():
    before = thread_seconds()["main"]
    _burn(0.05)
    assert thread_seconds()["main"] - before >= 0.03


def test_lockstep_keeps_no_books():
    books = NoBooks()
    _burn(0.01)
    books.mark("receive")
    books.add("stack", 1.0, within="protocol")
    assert set(books.seconds) == set(PHASES) and not any(books.seconds.values())
