"""The supervisor: owns ``/clock``, runs the clock protocol, watches agents, records the bag.

Lockstep (default): once every agent has broadcast at t = 0 and reported ready, the tick
message grants a horizon (the last tick the agents may take, with each agent's latest
broadcast sequence number); the agents pace each other with their acknowledgements (a
barrier the supervisor is not on), and ``/clock`` and the horizon follow the slowest
agent's trajectory batches. Realtime: a tick-0 message announces the wall time of t = 0,
the agents step on their own clocks, and each agent's lag and skew (and any overload) are
read from its batches (docs/design.md#the-clock-protocol).

An agent silent for ``agent_timeout`` seconds ends the run, named; the bag is finished on
every exit path. The recording is ``recorder.py``, the intruder check ``graph_watch.py``,
``/diagnostics`` ``operations.py``, the process ``supervisor_loop.py``; this node holds
the run's course.

    etoc-supervisor --ros-args -p scenario_file:=S.yaml -p bag_dir:=runs/x/bag
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from functools import partial
from typing import assert_never

from etoc_msgs.msg import Plan, RunStatus, StateBroadcast, Telemetry, Tick, Trajectory
from rclpy.node import Node
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock

from etoc_agent.records.model import RESULT_METADATA, RunEnding, run_record
from etoc_agent.ros.auth import load_auth
from etoc_agent.ros.convert import status_msg, tick_msg
from etoc_agent.ros.executor import RunCosts
from etoc_agent.ros.graph_watch import GraphWatch, plant_publishers
from etoc_agent.ros.operations import Operations
from etoc_agent.ros.params import declare
from etoc_agent.ros.qos import CLOCK_QOS, EVENT_QOS, PLAN_QOS, TICK_QOS
from etoc_agent.ros.recorder import Recorder
from etoc_agent.ros.supervisor_loop import run_supervisor
from etoc_agent.runtime.contracts import (
    EXIT_INTERRUPTED,
    EXIT_SUSPECT,
    RUN_DEFAULTS,
    SUPERVISOR_DEFAULTS,
    SUPERVISOR_NODE,
)
from etoc_agent.runtime.faults import parse_fault
from etoc_agent.runtime.progress import Progress
from etoc_agent.runtime.run_setup import run_clock, run_plan, supervisor_paths
from etoc_agent.runtime.supervision import ClockTo, Order, RunEnd, Running, SendTick
from etoc_agent.runtime.tags import SUPERVISOR_ID
from etoc_agent.runtime.watch import realtime_figures
from etoc_msgs_schema import CLOCK_TOPIC, PLAN_TOPIC, STATUS_TOPIC, TICK_TOPIC
from etoc_msgs_schema.encode import clock_bytes
from etoc_plant_sim.plan import FORMAT
from etoc_plant_sim.scenario_yaml import agent_ids

__all__ = ["SupervisorNode", "main"]


class SupervisorNode(Node):
    """The run's clock and recorder; ``exit_code`` is set once the run has ended."""

    def __init__(self) -> None:
        super().__init__(SUPERVISOR_NODE)
        self.costs = RunCosts()
        run = self.run = declare(self, {**RUN_DEFAULTS, **SUPERVISOR_DEFAULTS})
        scenario_file, bag_dir = supervisor_paths(run)
        self.clock_mode = str(run["clock_mode"])
        self.rtf = float(run["real_time_factor"])
        # Endpoints first, from the agent ids alone (a strict YAML read): DDS discovery matches
        # them with the agents' in its own threads while this one resolves the plan (slow).
        self.ids = agent_ids(scenario_file)
        self.auth = load_auth(run, [SUPERVISOR_ID], [SUPERVISOR_ID, *self.ids])
        self.exit_code: int | None = None
        self.detail = ""
        self.rec = Recorder(
            self, self.auth, self.ids, str(run["run_id"]), lambda: self.exit_code is None
        )
        self._endpoints()
        self.plan = run_plan(scenario_file, run, self.ids, self.get_logger().info)
        self.h, self.n_ticks = self.plan.params.h, self.plan.params.n_ticks
        plants = self.rec.record_plants(self.plan)
        self.clock = run_clock(self.plan, run, self.costs.started, plants)
        self.agents = self.clock.agents
        self.progress = Progress(str(run["progress_file"]), self.clock, self.h, self.n_ticks)
        self.note = partial(self._status, RunStatus.RUNNING)  # a RUNNING status with words
        self.graph = GraphWatch(self, self.ids, self.note, plant_publishers(self.plan))
        self.ops = Operations(self)  # /diagnostics, the discovery server
        self.fault = parse_fault(str(run["fault"]), set(self.ids))
        self._start(scenario_file, bag_dir)

    def _endpoints(self) -> None:
        """Publishers and the recorded subscriptions, each a channel of the bag to come."""
        rec = self.rec
        self._clock_pub = rec.publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        self._tick_pub = rec.publisher(Tick, TICK_TOPIC, TICK_QOS)
        self._status_pub = rec.publisher(RunStatus, STATUS_TOPIC, EVENT_QOS)
        self._plan_pub = rec.publisher(Plan, PLAN_TOPIC, PLAN_QOS)
        self._batch_subs = rec.record_agents(
            self._on_state, self._on_telemetry, self._on_trajectory, bool(self.run["record_acks"])
        )

    def _start(self, scenario_file: str, bag_dir: str) -> None:
        """The bag last (bad input leaves nothing behind), then the plan and the watchdog."""
        fault = self.fault.describe() if self.fault else None
        meta = run_record(
            self.plan, scenario_file, self.clock_mode, self.clock.agent_timeout, self.rtf, fault
        )
        self.rec.open(bag_dir, dict(meta), self.ops.live)
        self.bag = self.rec.bag
        if self.fault is not None:
            self.get_logger().warning(f"FAULT INJECTION for this run: {self.fault.describe()}")
            self._status(RunStatus.STARTING, f"fault injection: {self.fault.describe()}")
        plan = Plan(format=FORMAT, plan=self.plan.to_json(), run_id=str(self.run["run_id"]))
        self.rec.publish(self._plan_pub, PLAN_TOPIC, plan)
        self._status(RunStatus.STARTING, "waiting for every agent's t = 0 broadcast")
        self._publish_clock(0.0)
        self.create_timer(0.1, self._watchdog)
        self._realtime_timer: Timer | None = None

    def _publish_clock(self, t: float) -> None:
        """``/clock`` = t, packed by hand: an rclpy message was a tenth of the supervisor's time."""
        self.rec.publish(self._clock_pub, CLOCK_TOPIC, clock_bytes(t))

    def _status(self, phase: int, detail: str) -> None:
        msg = status_msg(phase, self.clock.sim_now, self.clock_mode, detail)
        self.rec.publish(self._status_pub, STATUS_TOPIC, msg)

    # -- agents' messages: checked by the recorder (rec), then handed to the protocol -----
    def _matched(self) -> bool:
        """Before the start: every agent listens for ticks and can reach the recorder."""
        if self.clock.tick >= 0:
            return True
        if self._tick_pub.get_subscription_count() < len(self.ids):
            return False
        return all(sub.get_publisher_count() >= 1 for sub in self._batch_subs)

    def _on_state(self, agent_id: int, msg: StateBroadcast) -> None:
        now, wall, matched = time.monotonic(), time.time(), self._matched()
        self._do(self.clock.on_state(agent_id, msg.seq, now, wall, matched, msg.tick))

    def _on_telemetry(self, agent_id: int, msg: Telemetry) -> None:
        now, wall, matched = time.monotonic(), time.time(), self._matched()
        self._do(self.clock.on_report(agent_id, msg, now, wall, matched))

    def _on_trajectory(self, agent_id: int, msg: Trajectory) -> None:
        self._do(self.clock.on_batch(agent_id, msg, time.monotonic(), time.time()))

    # -- what the protocol asks for -------------------------------------------------------
    def _do(self, outs: list[Order]) -> None:
        for out in outs:
            match out:
                case ClockTo(t):
                    self._publish_clock(t)
                case SendTick(stop):
                    self.rec.publish(self._tick_pub, TICK_TOPIC, tick_msg(self.clock, stop))
                case Running(detail):
                    self._running(detail)
                case RunEnd(code, detail):
                    if code:
                        self.get_logger().error(detail)
                    self._finish(code, detail)
                case _:
                    assert_never(out)

    def _running(self, detail: str) -> None:
        self._status(RunStatus.RUNNING, detail)
        self.costs.running()
        ready_after = (self.clock.running_since or self.costs.started) - self.costs.started
        self.get_logger().info(
            f"all {len(self.ids)} agents ready after {ready_after:.2f} s; {self.n_ticks} ticks "
            f"of {self.h} s, clock {self.clock_mode}"
        )
        if self.clock_mode == "realtime":  # /clock for tools only: once per simulated second
            self._realtime_timer = self.create_timer(
                1.0 / self.rtf,
                lambda: self._do(self.clock.on_clock_timer(time.monotonic(), time.time())),
            )

    # -- watching and ending -------------------------------------------------------------
    def _watchdog(self) -> None:
        self.bag.maybe_sync()  # on disk within SYNC_S even when no message arrives
        if self.exit_code is not None:
            return
        now = time.monotonic()
        self.ops.tick(now)
        if self.clock.tick >= 0:
            self.progress.update(now, time.time())
            self.graph.maybe_check(now)
        self._do(self.clock.on_watchdog(now, time.time(), self._matched()))

    def _finish(self, code: int, detail: str) -> None:
        """End the run: stop the agents, write the result, finish the bag."""
        if self.exit_code is not None:
            return
        if self.context.ok():
            # A last look: a short lockstep run can end between two watchdog checks.
            self.graph.check(every_topic=True)
        self.exit_code, self.detail = code, detail
        if self.clock.stopping_since is None:
            self.rec.publish(self._tick_pub, TICK_TOPIC, tick_msg(self.clock, True))
        self._status(RunStatus.FINISHED if code == 0 else RunStatus.FAULT, detail)
        c = self.clock
        result = RunEnding(
            code=code,
            detail=detail,
            interrupted=code == EXIT_INTERRUPTED,
            ticks_completed=max(c.tick, 0),
            t_final=c.sim_now,
            **self.costs.figures(c.running_since),
            in_neighbours={i: tuple(self.plan.agent(i).in_weights) for i in self.ids},
            sent=self.rec.sent(c),
            finals={i: a.final for i, a in self.agents.items()},
            unexpected_publishers=self.graph.intruders,
            fault=self.fault.describe() if self.fault else None,
            realtime=None if c.lockstep else realtime_figures(self.agents, c.overload),
            restarts=c.restarts,
            suspect_code=EXIT_SUSPECT,
            operations=self.ops.finish(code, detail),
            **self.rec.ending(),
        ).record()
        self.detail = result["detail"]  # it may lead with an overload (model.RunEnding)
        if result["ended"] == "suspect":
            self.exit_code = EXIT_SUSPECT
            self.get_logger().warning(self.detail)
        self.progress.update(time.monotonic(), time.time(), final=True)
        self.bag.add_metadata(RESULT_METADATA, result)
        self.result = result

    def close(self, code: int | None = None, detail: str = "") -> None:
        if code is not None:
            self._finish(code, detail)
        self.bag.finish()
        self.ops.close()


def main(args: Sequence[str] | None = None) -> int:
    return run_supervisor(SupervisorNode, args)


if __name__ == "__main__":
    sys.exit(main())
