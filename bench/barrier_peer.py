"""One peer of the DDS-only lockstep barrier: the floor under the deployment's tick.

It does what an agent process does on the wire each lockstep tick and nothing else: it
publishes a raw ``Ack`` (id, tick, seq) on its own topic with the agents' QoS, executor
and scheduling policy (``SCHED_BATCH``), and goes on to the next tick once every
in-neighbour's acknowledgement of this tick is in. No plan, no step, no batches, no
supervisor. ``bench/deployment.py`` runs one per agent of its N = 4 scenario; the time per
tick is what DDS and rclpy alone cost.

    python bench/barrier_peer.py --id 2 --in 1,3 --ticks 3000 --warmup 200
                                 [--work-us 35 | --scenario FILE]

``--work-us W`` spins W microseconds of CPU before each acknowledgement, where an agent
would take its step: how the tick grows with the agent's own work per tick.
``--scenario FILE`` takes the agent's real step there instead (``AgentStep.advance``, with
the in-neighbours' t = 0 broadcasts held): the tick with the step and no protocol.

Prints one JSON line: the wall and CPU seconds per tick over the ticks after the warm-up.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

import rclpy
from etoc_msgs.msg import Ack

sys.path.insert(0, __file__.rsplit("/", 2)[0])
from etoc_agent.ros.executor import batch_scheduling, cpu_seconds, make_executor
from etoc_agent.ros.qos import ACK_QOS
from etoc_msgs_schema.encode import ack_bytes, ack_tick
from etoc_plant_sim.scenario import load_scenario
from etoc_plant_sim.step import AgentStep

TOPIC = "/etoc_bench/barrier_{}/ack"
STALL_S = 60.0  # a peer that waits this long for a tick's acks gives up (a peer died)


def agent_tick(path: str, agent_id: int) -> Callable[[], object]:
    """Agent ``agent_id``'s next tick, with its in-neighbours' first broadcasts held."""
    scenario = load_scenario(path)
    steps = {
        a.id: AgentStep(a, scenario.params, scenario.in_weights(a.id)) for a in scenario.agents
    }
    for s in steps.values():
        s.start()
    mine = steps[agent_id]
    held = {j: steps[j].broadcast_value for j in mine.in_neighbours}
    return lambda: mine.advance(mine.tick, held)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--id", type=int, required=True)
    parser.add_argument("--in", dest="senders", required=True, help="in-neighbour ids, a,b,c")
    parser.add_argument("--ticks", type=int, required=True)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--work-us", type=float, default=0.0)
    parser.add_argument("--scenario", help="take this scenario's step of agent --id per tick")
    options = parser.parse_args()
    senders = [int(s) for s in options.senders.split(",")]
    step = None if options.scenario is None else agent_tick(options.scenario, options.id)
    rclpy.init()
    executor = make_executor()
    node = rclpy.create_node(f"etoc_bench_barrier_{options.id}")
    executor.add_node(node)
    batch_scheduling()  # as a lockstep agent process runs (agent_loop.py)
    publisher = node.create_publisher(Ack, TOPIC.format(options.id), ACK_QOS)
    acked = dict.fromkeys(senders, -1)

    def on_ack(data: bytes, sender: int) -> None:
        acked[sender] = max(acked[sender], ack_tick(data))

    for j in senders:
        node.create_subscription(
            Ack, TOPIC.format(j), lambda data, j=j: on_ack(data, j), ACK_QOS, raw=True
        )
    began = cpu_began = 0.0
    work_s = options.work_us * 1e-6
    for tick in range(options.ticks):
        if tick == options.warmup:
            began, cpu_began = time.perf_counter(), cpu_seconds()
        if work_s:
            until = time.perf_counter() + work_s
            while time.perf_counter() < until:
                pass
        if step is not None:
            step()
        publisher.publish(ack_bytes(options.id, tick, 0))
        stalled = time.monotonic() + STALL_S
        while min(acked.values()) < tick:
            executor.spin_once(timeout_sec=1.0)
            if time.monotonic() > stalled:
                missing = [j for j, k in acked.items() if k < tick]
                print(
                    f"barrier_peer {options.id}: no ack of tick {tick} from {missing}",
                    file=sys.stderr,
                )
                return 1
    measured = options.ticks - options.warmup
    print(
        json.dumps(
            {
                "id": options.id,
                "tick_s": (time.perf_counter() - began) / measured,
                "cpu_s_per_tick": (cpu_seconds() - cpu_began) / measured,
            }
        ),
        flush=True,
    )
    # Stay until every out-neighbour has taken the last acknowledgement (it is latched,
    # but a peer leaving the graph early can still cut the last delivery short).
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and not publisher.wait_for_all_acked(
        rclpy.duration.Duration(seconds=0.1)
    ):
        executor.spin_once(timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
