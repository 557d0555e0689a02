"""A probe for the machine's own pauses, run beside a realtime benchmark; writes JSON.

A realtime agent is late by at least as long as the machine stops running it. On this
kind of machine (a Firecracker VM on 2 vCPUs) the whole guest stops now and then: a
SCHED_FIFO thread, which the guest's scheduler runs ahead of every agent, missed its
1 ms wake-up by up to 12.8 ms on an idle machine (25 times by more than 4 ms in 60 s;
another hour, 2 times in 68 s), and by 12.8 ms during an N = 64 run in the very tick
every agent was 13.7 ms late. This probe records those pauses, so a lag figure can be
read beside what the machine did underneath it: ``beyond_pauses`` subtracts, tick by
tick, the pauses that overlap the tick's wait.

    python bench/machine_pauses.py --out FILE [--period 0.002] [--min-gap 0.004]

It runs until SIGTERM or SIGINT, then writes FILE. Without the privilege for SCHED_FIFO it
runs at normal priority and says so (``"sched": "other"``): its gaps then include the
scheduler's queue, not only the machine's pauses.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

PRIORITY = 50  # the kernel's threaded interrupts' default: equal, so it does not preempt them

__all__ = ["beyond_pauses", "probe", "summary", "watching"]


def probe(out: Path, period: float, min_gap: float) -> int:
    """Sleep ``period`` at a time; every wake more than ``min_gap`` late is a pause."""
    sched = "fifo"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY))
    except (PermissionError, AttributeError):
        sched = "other"
    stop = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    began = last = time.time()
    wakes = 0
    pauses: list[tuple[float, float]] = []  # (unix time the pause began, its length)
    while not stop:
        time.sleep(period)
        now = time.time()
        wakes += 1
        if now - last - period > min_gap:
            pauses.append((last + period, now - last - period))
        last = now
    doc = {"sched": sched, "period_s": period, "min_gap_s": min_gap, "began_unix": began,
           "ended_unix": last, "wakes": wakes, "pauses": pauses}  # fmt: skip
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc))
    tmp.replace(out)
    return 0


@contextlib.contextmanager
def watching(workdir: Path, name: str) -> Iterator[dict]:
    """Run the probe in its own process for the ``with`` body; the dict it yields is
    filled with the probe's record (or ``{"error": ...}``) when the body ends."""
    out = workdir / f"{name}.pauses.json"
    proc = subprocess.Popen([sys.executable, __file__, "--out", str(out)])
    record: dict = {}
    try:
        yield record
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        try:
            record.update(json.loads(out.read_text()))
        except (OSError, ValueError) as exc:
            record["error"] = f"the pause probe left no record: {exc}"


def summary(record: dict, begin: float | None = None, end: float | None = None) -> dict:
    """The probe's pauses within [begin, end) Unix time: count, largest, total, and how
    many were longer than 10 and 20 ms (the lag targets' scale)."""
    if "pauses" not in record:
        return {"error": record.get("error", "no probe")}
    lengths = [
        g for t, g in record["pauses"] if (begin is None or t >= begin) and (end is None or t < end)
    ]
    return {
        "sched": record["sched"],
        "count": len(lengths),
        "max_s": max(lengths, default=0.0),
        "total_s": sum(lengths),
        "over_10ms": sum(g > 0.010 for g in lengths),
        "over_20ms": sum(g > 0.020 for g in lengths),
    }


def beyond_pauses(record: dict, late_ticks: Iterable[tuple[float, float]]) -> float | None:
    """The largest lag left once the probe's pauses are taken out: for each (due, lag)
    in Unix time, the lag less the pause time inside [due, due + lag]. A pause is the
    machine's; what is left is the runtime's own (its queue, its work)."""
    if record.get("sched") != "fifo":
        return None  # a probe at normal priority waits in the same queue as the agents
    pauses = sorted((t, t + g) for t, g in record["pauses"])
    worst = 0.0
    for due, lag in late_ticks:
        inside = sum(max(0.0, min(b, due + lag) - max(a, due)) for a, b in pauses)
        worst = max(worst, lag - inside)
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--period", type=float, default=0.002)
    parser.add_argument("--min-gap", type=float, default=0.004)
    args = parser.parse_args(argv)
    return probe(args.out, args.period, args.min_gap)


if __name__ == "__main__":
    sys.exit(main())
