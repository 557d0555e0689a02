"""What decoding the messages a node decodes costs, per message and per lockstep tick.

For every message type a node decodes (``etoc_msgs_schema.cdr`` in the agents and the
supervisor), the bytes Fast DDS writes for a message of the deployed size are decoded by:
``cdr`` (the project's decoder: rosbags' generated codec with every numeric sequence a
list, as the nodes read them), rosbags' typestore as is (``deserialize_cdr``;
``rosbags_direct``: its generated function called without the per-call lookup and
checks), mcap-ros2's decoder (what ``etoc inspect`` uses on a bag) and rclpy's
``deserialize_message`` (the C type support). Each figure is the least of 41 short
``timeit`` repeats, in microseconds per message.

The per-tick cost is what a node decodes per lockstep tick on the deployment bench's
N = 4 scenario (``bench/deployment.py``: the same seed), counted from the twin: an agent
decodes one Ack per in-neighbour, its in-neighbours' broadcasts and a Tick every half
lead; the supervisor every broadcast and one Trajectory per agent and batch; against the
measured lockstep tick and CPU per tick per process in ``bench/results/deployment.json``.

``results/codec_handwritten.json`` is this bench run while ``cdr`` was a hand-written
decoder (commit "bench: codec.py"): the figures that decided for the library (its 500
lines saved 4 to 7 us per agent tick over three runs, under 1 % of the 761 us tick).

    python bench/codec.py [--out bench/results/codec.json] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import sys
import timeit
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_io import machine, write_json

from etoc_msgs_schema import PACKAGE, cdr, definition
from etoc_msgs_schema.encode import read_ack, read_state
from etoc_msgs_schema.trajectory import TRAJECTORY_COLUMNS, read_batch, trajectory_bytes
from etoc_plant_sim.generate import random_scenario_dict
from etoc_plant_sim.plan import plan_from_scenario
from etoc_plant_sim.scenario import scenario_from_dict
from etoc_plant_sim.twin import run_twin

__all__ = ["main"]

ROOT = Path(__file__).resolve().parent.parent
N = 4  # the deployment bench's lockstep row
H = 0.01
TICKS = 500
MAC = 16  # bytes of one authentication tag
CODECS = ("cdr", "rosbags", "rosbags_direct", "mcap_ros2", "rclpy")
# The agents' per-tick messages, read with the structs that pack them (encode.py).
# What the nodes read these with instead (the supervisor: a batch's clock columns only).
FAST_READERS = {"Ack": read_ack, "StateBroadcast": read_state, "Trajectory": read_batch}
# The fields each fast reader must agree on with the full decoder.
FAST_FIELDS = {"Trajectory": ("agent_id", "n_x", "clock_now", "tick", "latest_seq")}


def _scenario(n: int, ticks: int):
    data = random_scenario_dict(n, seed=n, h=H, duration=ticks * H)
    return scenario_from_dict(data, f"bench_n{n}")


def _messages(sc, with_macs: bool) -> dict[str, Any]:
    """One rclpy message per decoded type, of the size the N-agent deployment sends."""
    from builtin_interfaces.msg import Time
    from etoc_msgs.msg import Ack, Plan, StateBroadcast, Telemetry, Tick, Trajectory

    from etoc_plant_sim.plan import FORMAT

    n = len(sc.agents)
    degree = max(len(sc.in_weights(a.id)) for a in sc.agents)
    n_x = max(len(a.x0) for a in sc.agents)
    rows = 16  # LOCKSTEP_BATCH_TICKS
    # With keys: a tag per receiver (out-neighbours and the supervisor).
    tags = dict(mac_to=list(range(degree + 1)), mac=bytes(MAC * (degree + 1))) if with_macs else {}
    stamp = Time(sec=3, nanosec=140000000)
    return {
        "StateBroadcast": StateBroadcast(
            agent_id=1, seq=12, tick=314, stamp=stamp, z=0.5, v=-0.25, **tags
        ),
        "Ack": Ack(agent_id=1, tick=314, seq=12, **tags),
        "Tick": Tick(tick=345, stamp=stamp, agent_ids=list(range(1, n + 1)),
                     latest_seq=[12] * n, **tags),
        "Trajectory": Trajectory(
            agent_id=1, n_x=n_x, clock_now=3.14, tick=list(range(rows)),
            clock_seen=[0.01 * k for k in range(rows)], latest_seq=[12] * rows,
            x=[0.1] * (rows * n_x), y=[0.2] * rows, z=[0.3] * rows, v=[0.4] * rows,
            u=[0.5] * rows, comm_fired=[False] * rows, control_fired=[True] * rows,
            comm_error=[0.01] * rows, comm_threshold=[0.02] * rows, control_error=[0.01] * rows,
            control_threshold=[0.02] * rows, comm_events=[3] * rows, control_events=[4] * rows,
            compute_seconds=[1e-5] * rows, **tags,
        ),
        "Telemetry": Telemetry(
            agent_id=1, tick=-2, stamp=stamp, clock_seen=stamp, latest_seq=12, x=[0.1] * n_x,
            link_from=list(range(2, degree + 2)), link_received=[40] * degree,
            link_gaps=[0] * degree, link_invalid=[0] * degree, link_injected=[0] * degree, **tags,
        ),
        "Plan": Plan(format=FORMAT, plan=plan_from_scenario(sc).to_json(), **tags),
    }  # fmt: skip


def _decoders(type_name: str, cls: type) -> dict[str, Callable[[bytes], Any]]:
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(
        get_types_from_msg(
            (ROOT / "etoc_msgs_schema" / "msg" / f"{cls.__name__}.msg").read_text(), type_name
        )
    )
    msgdef = store.get_msgdef(type_name)
    direct, msg_cls = msgdef.deserialize_cdr_le, msgdef.cls
    schema = Schema(id=1, name=type_name, encoding="ros2msg", data=definition(type_name).encode())
    return {
        "cdr": cdr.decoder(type_name),
        "rosbags": lambda data: store.deserialize_cdr(data, type_name),
        # Its generated function, called as a node would once per type (no per-call checks).
        "rosbags_direct": lambda data: direct(data[4:], 0, msg_cls, store)[0],
        "mcap_ros2": DecoderFactory().decoder_for("cdr", schema),
        "rclpy": lambda data: deserialize_message(data, cls),
    }  # fmt: skip


def _best_us(fn: Callable[[], Any], smoke: bool) -> float:
    """The least time per call over many short repeats (about 5 ms each): on a shared
    machine the shortest repeat is the one nobody else interrupted."""
    number = 1
    while timeit.timeit(fn, number=number) < 0.005 and number < 10**6:
        number *= 2
    best = min(timeit.repeat(fn, number=number, repeat=3 if smoke else 41))
    return best / number * 1e6


def _same(a: Any, b: Any) -> bool:
    """Every decoder reads the same values (a check that the timings compare like with like)."""
    for name in cdr.fields(f"{PACKAGE}/msg/{type(b).__name__}"):
        x, y = getattr(a, name[0]), getattr(b, name[0])
        if hasattr(y, "sec"):
            x, y = (x.sec, x.nanosec), (y.sec, y.nanosec)
        elif not isinstance(y, (int, float, str, bool)):
            x, y = list(x), list(y)
        if x != y:
            return False
    return True


def _plain(value: Any) -> Any:
    """A fast reader's numpy column as the full decoder's list."""
    return value.tolist() if hasattr(value, "tolist") else value


def decode_times(sc, with_macs: bool, smoke: bool) -> dict[str, dict[str, Any]]:
    from etoc_agent.ros.auth import serialized

    out = {}
    for name, msg in _messages(sc, with_macs).items():
        type_name = f"{PACKAGE}/msg/{name}"
        data = serialized(msg)  # what goes on the wire (serialize_message can add junk)
        decoders = _decoders(type_name, type(msg))
        if not all(_same(decode(data), msg) for decode in decoders.values()):
            raise SystemExit(f"codec: {name}: the decoders disagree on the values")
        row: dict[str, Any] = {"bytes": len(data)}
        for codec, decode in decoders.items():
            row[f"{codec}_us"] = _best_us(partial(decode, data), smoke)
        fast = FAST_READERS.get(name)
        if fast is not None:  # what the nodes read these with
            got, want = fast(data), decoders["cdr"](data)
            agree = FAST_FIELDS.get(name, ("agent_id", "seq", "mac_to"))
            if any(_plain(getattr(got, f)) != getattr(want, f) for f in agree):
                raise SystemExit(f"codec: {name}: the struct reader disagrees on the values")
            row["struct_us"] = _best_us(partial(fast, data), smoke)
        out[name] = row
    return out


def pack_times(rows: int, n_x: int, smoke: bool) -> dict[str, Any]:
    """A realtime batch (``rows`` ticks) from its columns to bytes: an rclpy message
    serialized by the C type support, against ``trajectory.trajectory_bytes``."""
    from array import array

    from etoc_msgs.msg import Trajectory
    from rclpy.serialization import deserialize_message, serialize_message

    codes = dict(TRAJECTORY_COLUMNS)
    cols = {name: array("d", [0.25 * k for k in range(rows)]) for name in codes}
    cols |= {n: array(codes[n], range(rows)) for n in ("tick", "latest_seq", "comm_events")}
    cols |= {"control_events": array("Q", range(rows)), "x": array("d", [0.1] * (rows * n_x))}
    cols |= {n: bytes(k % 2 for k in range(rows)) for n in ("comm_fired", "control_fired")}
    cols |= {n: array(codes[n]) for n in ("sample_age", "residual", "samples", "residual_over")}

    def via_rclpy() -> bytes:
        fields = {n: list(map(bool, v)) if codes[n] == "?" else v for n, v in cols.items()}
        return serialize_message(Trajectory(agent_id=1, n_x=n_x, clock_now=3.14, **fields))

    def by_hand() -> bytes:
        return trajectory_bytes(1, n_x, 3.14, [cols[n] for n in codes], 0, 0.0, 0)

    if deserialize_message(by_hand(), Trajectory) != deserialize_message(via_rclpy(), Trajectory):
        raise SystemExit("codec: Trajectory: the hand-packed bytes read back differently")
    return {
        "rows": rows,
        "rclpy_us": _best_us(via_rclpy, smoke),
        "hand_us": _best_us(by_hand, smoke),
    }


def decodes_per_tick(sc, ticks: int) -> dict[str, dict[str, float]]:
    """Per lockstep tick: what one agent (the busiest) and the supervisor decode."""
    res = run_twin(sc, duration=ticks * H, sample_every=0, record_events=False).summary()
    broadcasts = {a["id"]: a["comm_events"] / ticks for a in res["agents"]}
    senders = {a.id: list(sc.in_weights(a.id)) for a in sc.agents}
    busiest = max(senders, key=lambda i: len(senders[i]) + sum(broadcasts[j] for j in senders[i]))
    lead = 64  # LOCKSTEP_LEAD_TICKS: a grant every half lead
    return {
        "agent": {
            "Ack": float(len(senders[busiest])),
            "StateBroadcast": sum(broadcasts[j] for j in senders[busiest]),
            "Tick": 2 / lead,
        },
        "supervisor": {
            "StateBroadcast": sum(broadcasts.values()),
            "Trajectory": len(sc.agents) / 16,  # LOCKSTEP_BATCH_TICKS
        },
    }


def per_tick_cost(times: dict, counts: dict, deployment: dict | None) -> dict[str, Any]:
    """What each codec costs a node per tick, and against the measured tick."""
    out: dict[str, Any] = {}
    for node, per in counts.items():
        row = {codec: sum(k * times[t][f"{codec}_us"] for t, k in per.items()) for codec in CODECS}
        out[node] = {"decodes_per_tick": per, "us_per_tick": row}
        if deployment:
            tick_us = deployment["tick_cost_s"] * 1e6
            cpu_us = deployment["cpu_s_per_tick"] / deployment["processes"] * 1e6
            out[node]["extra_over_cdr_share_of_tick"] = {
                c: (row[c] - row["cdr"]) / tick_us for c in CODECS if c != "cdr"
            }
            out[node]["extra_over_cdr_share_of_cpu_per_process"] = {
                c: (row[c] - row["cdr"]) / cpu_us for c in CODECS if c != "cdr"
            }
    if deployment:
        out["tick_cost_us"] = deployment["tick_cost_s"] * 1e6
        out["cpu_us_per_tick_per_process"] = (
            deployment["cpu_s_per_tick"] / deployment["processes"] * 1e6
        )
    return out


def _deployment_row(n: int) -> dict | None:
    path = ROOT / "bench" / "results" / "deployment.json"
    if not path.exists():
        return None
    rows = json.loads(path.read_text()).get("lockstep", [])
    mine = [r for r in rows if r["agents"] == n and r["agents_per_process"] == 1]
    return mine[0] if mine else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "codec.json")
    ap.add_argument("--smoke", action="store_true", help="short timings, for CI")
    args = ap.parse_args(argv)
    ticks = 50 if args.smoke else TICKS
    sc = _scenario(N, ticks)
    times = decode_times(sc, False, args.smoke)
    with_macs = decode_times(sc, True, args.smoke)
    counts = decodes_per_tick(sc, ticks)
    deployment = _deployment_row(N)
    doc = {
        "benchmark": "codec",
        "smoke": args.smoke,
        **machine(),
        "agents": N,
        "decode_us": times,
        "decode_us_with_macs": with_macs,
        "per_tick": per_tick_cost(times, counts, deployment),
        "per_tick_with_macs": per_tick_cost(with_macs, counts, deployment),
        # A realtime batch (BATCH_SIM_S / h = 100 ticks) packed by an agent.
        "pack_us": {"Trajectory": pack_times(100, max(len(a.x0) for a in sc.agents), args.smoke)},
    }
    for name, row in times.items():
        cells = "  ".join(f"{c} {row[f'{c}_us']:7.2f}" for c in CODECS)
        print(f"{name:<15} {row['bytes']:>6} B  {cells}  (us)")
    for node in ("agent", "supervisor"):
        cost = doc["per_tick"][node]["us_per_tick"]
        print(f"{node} per tick: " + ", ".join(f"{c} {cost[c]:.2f} us" for c in CODECS))
    write_json(doc, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
