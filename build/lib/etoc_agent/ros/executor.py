"""Process helpers that the supervisor and the agent processes share: executor and memory."""

from __future__ import annotations

import resource

from rclpy.executors import Executor, SingleThreadedExecutor

__all__ = ["cpu_seconds", "make_executor", "peak_rss_mib", "rss_mib"]


def make_executor() -> Executor:
    """rclpy's C++ events executor: several times less overhead per callback than the
    Python ``SingleThreadedExecutor``, which dominates the lockstep tick cost."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # an rclpy without it
        return SingleThreadedExecutor()
    return EventsExecutor()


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
