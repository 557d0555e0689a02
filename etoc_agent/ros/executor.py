"""Process helpers that the supervisor and the agent processes share: executor and memory."""

from __future__ import annotations

import faulthandler
import os
import resource
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation

__all__ = [
    "STOPPED",
    "RunCosts",
    "batch_scheduling",
    "cpu_seconds",
    "interrupted",
    "make_executor",
    "name_crashes",
    "peak_rss_mib",
    "rss_mib",
    "serve_ready",
    "tight_timer_slack",
]

_PR_SET_TIMERSLACK = 29  # linux/prctl.h

# What a signal's shutdown raises in a process's loop (``interrupted`` tells which it was).
STOPPED = (KeyboardInterrupt, ExternalShutdownException, rclpy_implementation.RCLError)


def interrupted(exc: BaseException) -> bool:
    """Ctrl-C, a shutdown from outside, or an rcl call (a publish) that found the context
    already shut down by the signal: "publisher's context is invalid" was a traceback in
    an overloaded agent's log, stopped mid-catch-up."""
    if isinstance(exc, rclpy_implementation.RCLError):
        return not rclpy.ok()
    return True


def name_crashes() -> None:
    """A crash in C (a segfault in the RMW or the executor) prints every thread's Python
    stack to the process's log instead of ending it without a word: a CI run lost two
    agent processes at start-up and nothing in its logs said how (2026-12-25)."""
    faulthandler.enable(all_threads=True)


def tight_timer_slack(ns: int = 1) -> bool:
    """Let the kernel wake this process's timed waits within ``ns`` of their deadline
    instead of its default 50 us slack (the threads started afterwards inherit it). A
    realtime agent waits for its absolute due times; False where prctl is not there."""
    if ns <= 0:
        return False
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, ns, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def batch_scheduling() -> bool:
    """Put every thread of this process under ``SCHED_BATCH`` (threads made later inherit
    it): a woken thread then waits for the running one to block instead of preempting it.
    Lockstep agents are a ping-pong of acks on few cores, and an agent woken by another's
    ack took the core from it inside its publish, before the publish reached its other
    readers: N = 4, one process per agent, 3000 ticks, six interleaved pairs (2026-12-25),
    1.60-2.06 ms a tick (median 1.71) against 1.85-2.02 (median 1.92). Not for realtime,
    whose waits must end on time. False where the kernel or a thread refused."""
    policy = getattr(os, "SCHED_BATCH", None)
    if policy is None:  # not Linux
        return False
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return False
    done = True
    for tid in tids:
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(0))
        except OSError:  # the thread has ended meanwhile, or a policy we may not change
            done = False
    return done


def make_executor(context: rclpy.Context | None = None) -> Executor:
    """rclpy's C++ events executor: several times less overhead per callback than the
    Python ``SingleThreadedExecutor``, which dominates the lockstep tick cost."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # an rclpy without it
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def serve_ready(executor: Executor, taken: Callable[[], int], budget_s: float) -> int:
    """Serve what DDS has already queued, after a ``spin_once``: the events executor's
    ``spin_once`` serves one subscription's messages, so a loop with work between its
    spins (an agent process's ticks) served one subscription per round. Overloaded at
    N = 256, the tick topic then waited behind every state topic, and no tick, not even
    the stop, reached the agents for 30 s. Spins until one takes nothing (``taken``, a
    count of messages taken, does not move) or ``budget_s`` has passed (a flood).
    Returns the extra spins."""
    spins, until = 0, time.perf_counter() + budget_s
    while time.perf_counter() < until:
        before = taken()
        executor.spin_once(timeout_sec=0.0)
        spins += 1
        if taken() == before:
            break
    return spins


def rss_mib() -> float:
    """This process's resident memory now (Linux ``/proc``), for the soak figures."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize() / 2**20


def peak_rss_mib() -> float:
    """This process's peak resident memory, logged at exit for the benchmarks."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def cpu_seconds() -> float:
    """CPU time (user + system) this process has used, logged at exit: under load the
    benchmark's wall-clock figures move, its CPU per tick much less."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class RunCosts:
    """The supervisor's own costs over a run (start-up, wall time, CPU while ticking,
    memory), taken here so the node only marks the start and reads the figures."""

    def __init__(self) -> None:
        self.started = time.monotonic()
        self.ready_unix: float | None = None
        self.rss_at_start: float | None = None
        self.cpu_at_start: float | None = None

    def running(self) -> None:
        """Every agent is ready: the ticking starts now."""
        self.ready_unix = time.time()
        self.rss_at_start = rss_mib()
        self.cpu_at_start = cpu_seconds()

    def figures(self, running_since: float | None) -> dict[str, Any]:
        """The :class:`~etoc_agent.records.model.RunEnding` fields about costs."""
        return {
            "wall_seconds": time.monotonic() - (running_since or self.started),
            "startup_seconds": (running_since or time.monotonic()) - self.started,
            "ready_unix_time": self.ready_unix,
            "cpu_s_ticking": cpu_seconds() - (self.cpu_at_start or cpu_seconds()),
            "rss_mib_running": self.rss_at_start,
            "rss_mib_end": rss_mib(),
        }
