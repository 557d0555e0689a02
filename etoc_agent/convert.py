"""Between the core's step outputs and etoc messages; no behaviour, only field mapping."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from etoc_msgs.msg import ControlUpdate, StateBroadcast, Telemetry

from etoc_plant_sim.step import StepOutput

__all__ = ["control_msg", "seconds", "state_msg", "telemetry_msg", "time_msg"]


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


def control_msg(agent_id: int, seq: int, out: StepOutput) -> ControlUpdate:
    return ControlUpdate(
        agent_id=agent_id,
        seq=seq,
        tick=out.tick,
        stamp=time_msg(out.t),
        u=out.u,
        x=[float(v) for v in out.x],
        z=out.z,
    )


def telemetry_msg(
    agent_id: int,
    tick: int,
    out: StepOutput,
    counts: tuple[int, int],
    compute_seconds: float,
    clock_seen: float = math.nan,
) -> Telemetry:
    """The report of a completed tick ``tick`` (``Telemetry.READY`` for t = 0)."""
    return Telemetry(
        agent_id=agent_id,
        tick=tick,
        stamp=time_msg(out.t),
        clock_seen=time_msg(clock_seen if math.isfinite(clock_seen) else out.t),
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
        comm_events=counts[0],
        control_events=counts[1],
        compute_seconds=compute_seconds,
    )
