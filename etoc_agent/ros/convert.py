"""Between the core's and the protocol's records and etoc messages; only field mapping."""

from __future__ import annotations

import math
import os
from array import array

import numpy as np
from builtin_interfaces.msg import Time
from etoc_msgs.msg import RunStatus, StateBroadcast, Telemetry, Tick, Trajectory

from etoc_agent.ros.executor import cpu_seconds
from etoc_agent.runtime.protocol import Batch, Report, Row
from etoc_agent.runtime.supervision import RunClock
from etoc_msgs_schema import encode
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
    "trajectory_msg",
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


def trajectory_msg(agent_id: int, batch: Batch, sensed: bool = False) -> Trajectory:
    """Many tick reports in one message, column by column (``sensed``: an external plant's
    columns too). Numeric columns as ``array.array``, which rclpy stores as they are, and
    x joined in numpy, not iterated float by float: 100 rows, 190 -> 130 us to make
    (timeit; the arrays alone moved it 235 -> 220, x the rest)."""
    rows = batch.rows
    outs = [r.out for r in rows]
    return Trajectory(
        agent_id=agent_id,
        n_x=len(outs[0].x) if outs else 0,
        clock_now=batch.clock_now if math.isfinite(batch.clock_now) else 0.0,
        tick=array("q", [r.tick for r in rows]),
        clock_seen=_f64([r.clock_seen for r in rows]),
        latest_seq=array("Q", [o.seq for o in outs]),
        x=_f64_bytes(np.concatenate([o.x for o in outs]) if outs else np.zeros(0)),
        y=_f64([o.y for o in outs]),
        z=_f64([o.z for o in outs]),
        v=_f64([o.v for o in outs]),
        u=_f64([o.u for o in outs]),
        comm_fired=[o.broadcast for o in outs],
        control_fired=[o.control for o in outs],
        comm_error=_f64([o.comm_error for o in outs]),
        comm_threshold=_f64([o.comm_threshold for o in outs]),
        control_error=_f64([o.control_error for o in outs]),
        control_threshold=_f64([o.control_threshold for o in outs]),
        comm_events=array("Q", [r.comm_events for r in rows]),
        control_events=array("Q", [r.control_events for r in rows]),
        compute_seconds=_f64([r.compute_seconds for r in rows]),
        process_id=os.getpid(),
        process_cpu_s=cpu_seconds(),
        **(_sensed(rows) if sensed else {}),
    )


def _f64(values: list) -> array:
    return array("d", values)


def _f64_bytes(values: np.ndarray) -> array:
    out = array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def _sensed(rows: tuple[Row, ...]) -> dict[str, list]:
    """An external plant's per-tick columns (Trajectory.msg)."""
    return {
        "sample_age": [r.sample_age for r in rows],
        "residual": [r.residual for r in rows],
        "samples": [r.samples for r in rows],
        "residual_over": [r.residual_over for r in rows],
    }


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
