"""Between the core's and the protocol's records and etoc messages; only field mapping."""

from __future__ import annotations

import math
import os
from array import array

import numpy as np
from builtin_interfaces.msg import Time
from etoc_msgs.msg import RunStatus, StateBroadcast, Telemetry, Tick

from etoc_agent.ros.executor import cpu_seconds
from etoc_agent.runtime.protocol import Batch, Report, Row
from etoc_agent.runtime.supervision import RunClock
from etoc_msgs_schema import encode, trajectory
from etoc_msgs_schema.encode import ack_bytes  # packed by the byte: one per agent and tick
from etoc_plant_sim.step import StepOutput

__all__ = [
    "ack_bytes",
    "control_bytes",
    "report_msg",
    "seconds",
    "state_bytes",
    "state_msg",
    "status_msg",
    "tick_msg",
    "time_msg",
    "trajectory_bytes",
]


def time_msg(t: float) -> Time:
    """``builtin_interfaces/Time`` of a simulated time ``t >= 0`` in seconds."""
    ns = round(t * 1e9)
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def state_msg(agent_id: int, out: StepOutput) -> StateBroadcast:
    return StateBroadcast(
        agent_id=agent_id, seq=out.seq, tick=out.tick, stamp=time_msg(out.t), z=out.z, v=out.v
    )


def control_bytes(agent_id: int, seq: int, out: StepOutput, incarnation: int = 0) -> bytes:
    """The serialized ControlUpdate of a control event (to be tagged, then sent)."""
    x = out.x.tolist() if hasattr(out.x, "tolist") else [float(v) for v in out.x]
    return encode.control_bytes(agent_id, seq, out.tick, out.t, out.u, x, out.z, incarnation)


def state_bytes(agent_id: int, out: StepOutput, incarnation: int = 0) -> bytes:
    """The serialized StateBroadcast of a communication event (to be tagged, then sent)."""
    return encode.state_bytes(agent_id, out.seq, out.tick, out.t, out.z, out.v, incarnation)


def report_msg(agent_id: int, report: Report) -> Telemetry:
    """READY (the state at t = 0), WAITING or FINAL, with the per-link counters."""
    out = report.out
    links = report.links
    senders = list(links)
    return Telemetry(
        agent_id=agent_id,
        tick=report.code,
        stamp=time_msg(out.t),
        clock_seen=time_msg(out.t),
        latest_seq=out.seq,
        x=[float(v) for v in out.x],
        y=out.y,
        z=out.z,
        v=out.v,
        u=out.u,
        comm_fired=out.broadcast,
        control_fired=out.control,
        comm_error=out.comm_error,
        comm_threshold=out.comm_threshold,
        control_error=out.control_error,
        control_threshold=out.control_threshold,
        comm_events=report.counts[0],
        control_events=report.counts[1],
        link_from=senders,
        link_received=[links[j].received for j in senders],
        link_gaps=[links[j].gaps for j in senders],
        link_invalid=[links[j].invalid for j in senders],
        link_injected=[links[j].injected for j in senders],
        link_last_seq=[links[j].last_seq for j in senders],
        link_missing_from=[j for j in senders for _ in links[j].missing],
        link_missing_first=[r[0] for j in senders for r in links[j].missing],
        link_missing_last=[r[1] for j in senders for r in links[j].missing],
        waiting_for=list(report.waiting_for),
    )


def trajectory_bytes(agent_id: int, batch: Batch, sensed: bool, incarnation: int) -> bytes:
    """Many tick reports in one message, column by column (``sensed``: an external plant's
    columns too), packed by hand (``etoc_msgs_schema.trajectory``): numeric columns as
    ``array.array`` and x joined in numpy, each column's buffer copied as it is."""
    rows = batch.rows
    outs = [r.out for r in rows]
    d = "d"  # float64; "q" / "Q" int64 / uint64, as in TRAJECTORY_COLUMNS
    columns = [
        array("q", [r.tick for r in rows]),
        array(d, [r.clock_seen for r in rows]),
        array("Q", [o.seq for o in outs]),
        np.concatenate([o.x for o in outs], dtype=np.float64) if outs else np.zeros(0),
        array(d, [o.y for o in outs]),
        array(d, [o.z for o in outs]),
        array(d, [o.v for o in outs]),
        array(d, [o.u for o in outs]),
        bytes([bool(o.broadcast) for o in outs]),
        bytes([bool(o.control) for o in outs]),
        array(d, [o.comm_error for o in outs]),
        array(d, [o.comm_threshold for o in outs]),
        array(d, [o.control_error for o in outs]),
        array(d, [o.control_threshold for o in outs]),
        array("Q", [r.comm_events for r in rows]),
        array("Q", [r.control_events for r in rows]),
        array(d, [r.compute_seconds for r in rows]),
        *(_sensed(rows) if sensed else _UNSENSED),
    ]
    return trajectory.trajectory_bytes(
        agent_id,
        len(outs[0].x) if outs else 0,
        batch.clock_now if math.isfinite(batch.clock_now) else 0.0,
        columns,
        os.getpid(),
        cpu_seconds(),
        incarnation,
    )


_UNSENSED = (array("f"), array("f"), array("I"), array("I"))


def _sensed(rows: tuple[Row, ...]) -> tuple[array, ...]:
    """An external plant's per-tick columns (Trajectory.msg)."""
    return (
        array("f", [r.sample_age for r in rows]),
        array("f", [r.residual for r in rows]),
        array("I", [r.samples for r in rows]),
        array("I", [r.residual_over for r in rows]),
    )


def tick_msg(clock: RunClock, stop: bool) -> Tick:
    """The supervisor's tick: lockstep, the horizon granted; realtime, the start time;
    ``stop``, the end of the run at the clock's simulated time."""
    c = clock
    start = c.start_unix or 0.0
    return Tick(
        tick=c.horizon if c.clock_mode == "lockstep" and not stop else max(c.tick, 0),
        stamp=time_msg(c.sim_now if stop else max(c.tick, 0) * c.h),
        # array.array: rclpy takes it without checking every element in Python.
        agent_ids=array("I", c.ids),
        latest_seq=array("Q", [c.agents[i].latest_seq for i in c.ids]),
        stop=stop,
        start_unix=start,
        real_time_factor=c.rtf if start else 0.0,
    )


def status_msg(phase: int, t: float, clock_mode: str, detail: str) -> RunStatus:
    """The supervisor's ``RunStatus`` at simulated time ``t``."""
    return RunStatus(phase=phase, stamp=time_msg(t), clock_mode=clock_mode, detail=detail)
