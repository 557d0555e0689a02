"""The supervisor: owns ``/clock``, runs the clock protocol, watches agents, records the bag.

Lockstep (default): once every agent has broadcast at t = 0 and reported ready, tick k
(advance from t_k to t_k+1) carries each agent's latest broadcast sequence number;
``/clock`` moves to t_k+1 and tick k+1 goes out only when every agent has acknowledged
tick k. Realtime: ``/clock`` advances one tick every ``h / real_time_factor`` wall
seconds whatever the agents do; each agent's lag behind it is measured and reported.

Either way an agent silent for ``agent_timeout`` seconds ends the run with an error
that names it, and the bag is finished on every exit path.

    etoc-supervisor --ros-args -p scenario_file:=S.yaml -p bag_dir:=runs/x/bag
"""

from __future__ import annotations

import os
import signal
import statistics
import struct
import sys
import time
from array import array
from collections.abc import Sequence
from pathlib import Path

import rclpy
from etoc_msgs.msg import (
    Ack,
    ControlUpdate,
    Plan,
    RunStatus,
    StateBroadcast,
    Telemetry,
    Tick,
    Trajectory,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from etoc_msgs_schema import (
    CLOCK_TOPIC,
    PLAN_TOPIC,
    STATUS_TOPIC,
    TICK_TOPIC,
    TOPIC_PREFIX,
    ack_topic,
    cdr,
    control_topic,
    state_topic,
    telemetry_topic,
    trajectory_topic,
)
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.plan import FORMAT, RunPlan

from .contracts import (
    EXIT_BAD_INPUT,
    EXIT_FAULT,
    EXIT_INTERRUPTED,
    LOCKSTEP_LEAD_TICKS,
    RUN_DEFAULTS,
    SUPERVISOR_DEFAULTS,
    SUPERVISOR_NODE,
    agent_node_name,
)
from .convert import time_msg
from .faults import parse_fault
from .inbox import Inbox
from .params import declare
from .qos import ACK_QOS, CLOCK_QOS, EVENT_QOS, PLAN_QOS, TICK_QOS, qos_dict
from .records.model import RESULT_METADATA, RUN_METADATA, link_report
from .records.writer import BagWriter
from .run_config import cpu_seconds, make_executor, peak_rss_mib, rss_mib
from .watch import AgentWatch, clock_fault, diagnose_stall

__all__ = ["SupervisorNode", "main"]

# Realtime: wall seconds between t = 0 being announced and t = 0 itself.
START_MARGIN_S = 0.2


def resolve_plan(scenario_file: str, duration: float, h: float) -> RunPlan:
    """The scenario with the run's overrides, resolved into the numeric plan (heavy imports:
    sympy, python-control, scipy, networkx, in this process only)."""
    from etoc_plant_sim.plan import plan_from_scenario
    from etoc_plant_sim.scenario import load_scenario

    scenario = load_scenario(scenario_file)
    changes = {k: v for k, v in (("duration", duration), ("h", h)) if v > 0}
    return plan_from_scenario(scenario.with_params(**changes) if changes else scenario)


class SupervisorNode(Node):
    """The run's clock and recorder; ``exit_code`` is set once the run has ended."""

    def __init__(self) -> None:
        super().__init__(SUPERVISOR_NODE)
        self._started_wall = time.monotonic()
        run = declare(self, {**RUN_DEFAULTS, **SUPERVISOR_DEFAULTS})
        for name in ("scenario_file", "bag_dir"):
            if not run[name]:
                raise EtocError(f"{SUPERVISOR_NODE}: parameter {name}: required, got nothing")
        bag_dir = str(run["bag_dir"])
        if Path(bag_dir).exists():
            raise EtocError(f"{SUPERVISOR_NODE}: parameter bag_dir: {bag_dir} exists already")
        self.run = run
        self.clock_mode = str(run["clock_mode"])
        self.agent_timeout = float(run["agent_timeout"])
        self.rtf = float(run["real_time_factor"])
        self.startup_timeout = float(run["startup_timeout"])
        self.progress_file = str(run["progress_file"])
        scenario_file = str(Path(str(run["scenario_file"])).resolve())
        self.plan = resolve_plan(scenario_file, float(run["duration"]), float(run["h"]))
        self.ids = self.plan.ids
        self.h = self.plan.params.h
        self.n_ticks = self.plan.params.n_ticks
        self.tolerance = float(run["clock_tolerance"]) * self.rtf  # simulated seconds
        self.agents = {i: AgentWatch() for i in self.ids}
        self.tick = -1  # the tick in progress; -1 while starting
        self.exit_code: int | None = None
        self.detail = ""
        self._running_since: float | None = None
        self._rss_at_start: float | None = None
        self._cpu_at_start: float | None = None
        self._ready_unix: float | None = None
        self._start_unix: float | None = None
        self._sim_now = 0.0
        self._tick_started = time.monotonic()
        self._horizon = -1  # lockstep: the last tick granted to the agents
        self._stopping_since: float | None = None
        self._last_graph_check = 0.0
        self._last_progress = 0.0
        self.fault = parse_fault(str(run["fault"]), set(self.ids))
        # The supervisor validates what it records with the same checks as the agents.
        self.checks = Inbox(tuple(self.ids), keep_values=False)
        self.invalid: dict[str, int] = {}
        self.intruders: dict[str, list[str]] = {}

        p = self.plan.params
        self.bag = BagWriter(Path(bag_dir))
        self.bag.add_metadata(
            RUN_METADATA,
            {
                "scenario": self.plan.scenario,
                "scenario_file": scenario_file,
                "clock_mode": self.clock_mode,
                "h": self.h,
                "duration": p.duration,
                "n_ticks": self.n_ticks,
                "agent_ids": self.ids,
                "y_star": self.plan.y_star,
                "agent_timeout": self.agent_timeout,
                "real_time_factor": self.rtf,
                "fault": self.fault.describe() if self.fault else None,
                "modes": {"communication": p.comm_mode, "control": p.control_mode},
            },
        )
        self._clock_pub = self._publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        self._tick_pub = self._publisher(Tick, TICK_TOPIC, TICK_QOS)
        self._status_pub = self._publisher(RunStatus, STATUS_TOPIC, EVENT_QOS)
        self._plan_pub = self._publisher(Plan, PLAN_TOPIC, PLAN_QOS)
        self._ack_subs = []
        for i in self.ids:
            self._ack_subs.append(self._record_raw(Ack, ack_topic(i), self._on_ack(i), ACK_QOS))
            self._record_raw(StateBroadcast, state_topic(i), self._on_state(i))
            self._record_raw(ControlUpdate, control_topic(i), None)
            self._record_raw(Telemetry, telemetry_topic(i), self._on_telemetry(i))
            self._record_raw(Trajectory, trajectory_topic(i), self._on_trajectory(i))
        if self.fault is not None:
            self.get_logger().warning(f"FAULT INJECTION for this run: {self.fault.describe()}")
            self._status(RunStatus.STARTING, f"fault injection: {self.fault.describe()}")
        self._publish(self._plan_pub, PLAN_TOPIC, Plan(format=FORMAT, plan=self.plan.to_json()))
        self._status(RunStatus.STARTING, "waiting for every agent's t = 0 broadcast")
        self._publish_clock(0.0)
        self.create_timer(0.1, self._watchdog)
        self._realtime_timer = None

    # -- publishing and recording --------------------------------------------------------
    def _publisher(self, cls: type, topic: str, qos) -> object:
        self.bag.add_channel(topic, _type_name(cls), [qos_dict(qos)])
        return self.create_publisher(cls, topic, qos)

    def _publish(self, pub, topic: str, msg: object) -> None:
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        pub.publish(data)
        self.bag.write(topic, data)

    def _publish_clock(self, t: float) -> None:
        """``/clock`` = t, encoded here (plain CDR: sec, nanosec): in lockstep it goes out
        every tick, and rclpy's message object and serialisation were a tenth of the
        supervisor's time per tick (py-spy)."""
        ns = round(t * 1e9)
        self._publish(
            self._clock_pub, CLOCK_TOPIC, _CDR_HEADER + _CLOCK.pack(ns // 10**9, ns % 10**9)
        )

    def _record_raw(self, cls: type, topic: str, handler, qos=EVENT_QOS):
        self.bag.add_channel(topic, _type_name(cls), [qos_dict(qos)])
        # The raw bytes go to the bag as they are; the handler gets them decoded by the
        # schema-generated CDR decoder, several times cheaper than rclpy's (bench/).
        decode = cdr.decoder(_type_name(cls))

        def receive(data: bytes) -> None:
            self.bag.write(topic, data)
            if handler is not None and self.exit_code is None:
                handler(decode(data))

        return self.create_subscription(cls, topic, receive, qos, raw=True)

    def _status(self, phase: int, detail: str) -> None:
        msg = RunStatus(
            phase=phase,
            stamp=time_msg(self._sim_now),
            clock_mode=self.clock_mode,
            detail=detail,
        )
        self._publish(self._status_pub, STATUS_TOPIC, msg)

    # -- agents' messages ----------------------------------------------------------------
    def _on_state(self, agent_id: int):
        def handle(msg: StateBroadcast) -> None:
            why = self.checks.offer(agent_id, msg.agent_id, msg.seq, msg.tick, msg.z, msg.v)
            if why is not None:
                self._invalid(state_topic(agent_id), why)
                return
            watch = self.agents[agent_id]
            watch.state_seen = max(watch.state_seen, msg.seq)
            if self.tick < 0:
                self._maybe_start()

        return handle

    def _on_telemetry(self, agent_id: int):
        def handle(msg: Telemetry) -> None:
            if msg.agent_id != agent_id:
                self._invalid(telemetry_topic(agent_id), f"agent id {msg.agent_id}")
                return
            watch = self.agents[agent_id]
            watch.last_heard = time.monotonic()
            if msg.tick == Telemetry.WAITING:
                watch.waiting_for = list(msg.waiting_for)
            elif msg.tick == Telemetry.FINAL:
                watch.final = {
                    j: {"received": r, "gaps": g, "invalid": b, "injected": x}
                    for j, r, g, b, x in zip(
                        msg.link_from,
                        msg.link_received,
                        msg.link_gaps,
                        msg.link_invalid,
                        msg.link_injected,
                        strict=True,
                    )
                }
                if self._stopping_since is not None and all(
                    a.final is not None for a in self.agents.values()
                ):
                    self._finish(0, "run completed")
            elif msg.tick == Telemetry.READY:
                watch.waiting_for = []
                watch.ready = True
                watch.latest_seq = msg.latest_seq
                self._maybe_start()

        return handle

    def _on_ack(self, agent_id: int):
        """Lockstep: the agents pace each other; the supervisor checks the order of each
        agent's acknowledgements and moves /clock to the slowest agent's completed tick."""

        def handle(msg: Ack) -> None:
            if msg.agent_id != agent_id:
                self._invalid(ack_topic(agent_id), f"agent id {msg.agent_id}")
                return
            watch = self.agents[agent_id]
            watch.last_heard = time.monotonic()
            watch.waiting_for = []
            if self.clock_mode != "lockstep" or self.tick < 0:
                return
            if msg.tick != watch.acked_tick + 1:
                self._fault(
                    f"agent {agent_id} acknowledged tick {msg.tick} after tick {watch.acked_tick}"
                )
                return
            watch.acked_tick = msg.tick
            watch.latest_seq = msg.seq
            if msg.tick + 1 > self.tick:  # possibly the slowest agent
                done = min(a.acked_tick for a in self.agents.values())
                while self.tick <= done and self._stopping_since is None:
                    self._next_tick()

        return handle

    def _on_trajectory(self, agent_id: int):
        def handle(msg: Trajectory) -> None:
            if msg.agent_id != agent_id:
                self._invalid(trajectory_topic(agent_id), f"agent id {msg.agent_id}")
                return
            watch = self.agents[agent_id]
            watch.last_heard = time.monotonic()
            if self.clock_mode != "realtime" or not len(msg.tick):
                return
            watch.acked_tick = msg.tick[-1]
            watch.latest_seq = msg.latest_seq[-1]
            skew = self._realtime_now() - msg.clock_now
            watch.skews.append(skew)
            for k, seen in zip(msg.tick, msg.clock_seen, strict=True):
                watch.lags.append(seen + skew - (k + 1) * self.h)
            problem = clock_fault(agent_id, watch, self.tolerance)
            if problem is not None:
                self._fault(f"{problem} (t = {self._sim_now:.3f} s)")
            elif self.tick >= self.n_ticks and all(
                a.acked_tick == self.n_ticks - 1 for a in self.agents.values()
            ):
                self._begin_stop()

        return handle

    # -- the clock -----------------------------------------------------------------------
    def _maybe_start(self) -> None:
        if self.tick >= 0 or self.exit_code is not None:
            return
        if not all(a.ready and a.state_seen >= 1 for a in self.agents.values()):
            return
        if self._tick_pub.get_subscription_count() < len(self.ids):
            return  # retried by the watchdog until every agent listens for ticks
        if any(sub.get_publisher_count() < 1 for sub in self._ack_subs):
            return  # and until every agent's acknowledgements can reach the supervisor
        self._status(RunStatus.RUNNING, f"{len(self.ids)} agents ready")
        self._running_since = time.monotonic()
        self._ready_unix = time.time()
        self._rss_at_start = rss_mib()
        self._cpu_at_start = cpu_seconds()
        self.get_logger().info(
            f"all {len(self.ids)} agents ready after "
            f"{self._running_since - self._started_wall:.2f} s; {self.n_ticks} ticks of "
            f"{self.h} s, clock {self.clock_mode}"
        )
        for watch in self.agents.values():
            watch.last_heard = time.monotonic()
        self.tick = 0
        if self.clock_mode == "lockstep":
            self._send_tick()
        else:
            # Announce t = 0 on the wall clock; agents then keep time on their own clocks.
            self._start_unix = time.time() + START_MARGIN_S
            self._publish(self._tick_pub, TICK_TOPIC, self._tick_msg(False))
            # /clock for tools only: once per simulated second.
            self._realtime_timer = self.create_timer(1.0 / self.rtf, self._realtime_step)

    def _tick_msg(self, stop: bool) -> Tick:
        return Tick(
            tick=self._horizon if self.clock_mode == "lockstep" and not stop else max(self.tick, 0),
            stamp=time_msg(self._sim_now if stop else self.tick * self.h),
            # array.array: rclpy takes it without checking every element in Python.
            agent_ids=array("I", self.ids),
            latest_seq=array("Q", [self.agents[i].latest_seq for i in self.ids]),
            stop=stop,
            start_unix=self._start_unix or 0.0,
            real_time_factor=self.rtf if self._start_unix else 0.0,
        )

    def _send_tick(self) -> None:
        """Lockstep: grant the agents ticks up to ``LOCKSTEP_LEAD_TICKS`` past the slowest."""
        self._tick_started = time.monotonic()
        self._horizon = self.tick + LOCKSTEP_LEAD_TICKS - 1
        self._publish(self._tick_pub, TICK_TOPIC, self._tick_msg(False))

    def _next_tick(self) -> None:
        """Every agent has completed tick ``self.tick``: /clock to t_{tick+1}."""
        self.tick += 1
        self._tick_started = time.monotonic()
        self._sim_now = self.tick * self.h
        self._publish_clock(self._sim_now)
        if self.tick >= self.n_ticks:
            self._begin_stop()
        elif self.tick > self._horizon - LOCKSTEP_LEAD_TICKS // 2 and self._horizon < self.n_ticks:
            self._send_tick()

    def _realtime_now(self) -> float:
        """The supervisor's own simulated clock (realtime)."""
        return (time.time() - self._start_unix) * self.rtf if self._start_unix else 0.0

    def _realtime_step(self) -> None:
        if self.exit_code is not None or self.tick >= self.n_ticks:
            return
        now = self._realtime_now()
        self.tick = min(self.n_ticks, max(0, int(now / self.h + 1e-9)))
        self._sim_now = self.tick * self.h
        self._publish_clock(self._sim_now)
        if self.tick >= self.n_ticks and all(
            a.acked_tick == self.n_ticks - 1 for a in self.agents.values()
        ):
            self._begin_stop()

    def _progress(self, now: float, final: bool = False) -> None:
        """One line for launch.sh to show on a terminal: tick, simulated time, speed."""
        if not self.progress_file or self.tick < 0:
            return
        if now - self._last_progress < 0.25 and not final:
            return
        self._last_progress = now
        wall = now - (self._running_since or now)
        t = self.tick * self.h if self.clock_mode == "lockstep" else self._realtime_now()
        rtf = t / wall if wall > 0 else 0.0
        line = f"tick {self.tick}/{self.n_ticks}  t = {t:.2f} s  real-time factor {rtf:.2f}"
        tmp = f"{self.progress_file}.tmp"
        with open(tmp, "w") as f:
            f.write(line + "\n")
        os.replace(tmp, self.progress_file)

    # -- watching and ending -------------------------------------------------------------
    def _watchdog(self) -> None:
        self.bag.maybe_sync()  # on disk within SYNC_S even when no message arrives
        if self.exit_code is not None:
            return
        now = time.monotonic()
        if self.tick < 0:
            self._maybe_start()
            if self.tick < 0 and now - self._started_wall > self.startup_timeout:
                missing = [i for i, a in self.agents.items() if not (a.ready and a.state_seen)]
                self._fault(
                    f"agents {missing} not ready within the start-up timeout of "
                    f"{self.startup_timeout:.0f} s"
                    if missing
                    else "agents do not all subscribe to the tick topic"
                )
            return
        self._progress(now)
        if now - self._last_graph_check > 1.0:
            self._last_graph_check = now
            self._check_publishers()
        if self._stopping_since is not None:
            if now - self._stopping_since > self.agent_timeout:
                late = [i for i, a in self.agents.items() if a.final is None]
                self._fault(f"agents {late} sent no final report after the stop tick")
            return
        lockstep = self.clock_mode == "lockstep"
        stall = diagnose_stall(
            self.agents, self.tick, now, self.agent_timeout, lockstep, self._tick_started
        )
        if stall is not None:
            self._fault(f"{stall} (tick {self.tick}, t = {self.tick * self.h:.3f} s)")
        elif not lockstep and self.tick >= self.n_ticks:
            stale = [i for i, a in self.agents.items() if a.acked_tick != self.n_ticks - 1]
            if stale and now - max(a.last_heard for a in self.agents.values()) > 1.0:
                self._fault(f"agents {stale} did not report the last tick")

    def _check_publishers(self) -> None:
        """Report any publisher on an /etoc topic that the scenario does not account for."""
        mine = {SUPERVISOR_NODE}
        expected = {TICK_TOPIC: mine, STATUS_TOPIC: mine, PLAN_TOPIC: mine}
        for i in self.ids:
            for topic in (state_topic(i), control_topic(i), telemetry_topic(i)):
                expected[topic] = {agent_node_name(i)}
            for topic in (trajectory_topic(i), ack_topic(i)):
                expected[topic] = {agent_node_name(i)}
        for topic, _ in self.get_topic_names_and_types():
            if not topic.startswith(TOPIC_PREFIX + "/"):
                continue
            owners = {p.node_name for p in self.get_publishers_info_by_topic(topic)}
            strangers = sorted(owners - expected.get(topic, set())) if owners else []
            new = [n for n in strangers if n not in self.intruders.get(topic, [])]
            if new:
                self.intruders.setdefault(topic, []).extend(new)
                note = f"unexpected publisher(s) {new} on {topic}" + (
                    "" if topic in expected else " (a topic not in the scenario)"
                )
                self.get_logger().warning(note)
                self._status(RunStatus.RUNNING, note)

    def _invalid(self, topic: str, why: str) -> None:
        self.invalid[topic] = self.invalid.get(topic, 0) + 1
        self.get_logger().warning(f"dropped an invalid message on {topic}: {why}")

    def _begin_stop(self) -> None:
        """The last tick is done: stop the agents and wait for their final link reports."""
        if self._stopping_since is None and self.exit_code is None:
            self._stopping_since = time.monotonic()
            self._publish_stop()

    def _publish_stop(self) -> None:
        self._publish(self._tick_pub, TICK_TOPIC, self._tick_msg(True))

    def _fault(self, detail: str) -> None:
        self.get_logger().error(detail)
        self._finish(EXIT_FAULT, detail)

    def _finish(self, code: int, detail: str) -> None:
        """End the run: stop the agents, write the result, finish the bag."""
        if self.exit_code is not None:
            return
        self.exit_code, self.detail = code, detail
        if self._stopping_since is None:
            self._publish_stop()
        phase = RunStatus.FINISHED if code == 0 else RunStatus.FAULT
        self._status(phase, detail)
        wall = time.monotonic() - (self._running_since or self._started_wall)
        result = {
            "ended": {0: "normal", EXIT_INTERRUPTED: "interrupted"}.get(code, "fault"),
            "exit_code": code,
            "detail": detail,
            "ticks_completed": max(self.tick, 0),
            "t_final": self._sim_now,
            "wall_seconds": wall,
            "startup_seconds": (self._running_since or time.monotonic()) - self._started_wall,
            "ready_unix_time": self._ready_unix,
            # CPU seconds the supervisor spent from the first tick to the end.
            "supervisor_cpu_s_ticking": cpu_seconds() - (self._cpu_at_start or cpu_seconds()),
            "supervisor_rss_mib": {
                "running": self._rss_at_start,
                "end": rss_mib(),
            },
        }
        result["links"] = link_report(
            {i: tuple(self.plan.agent(i).in_weights) for i in self.ids},
            {i: a.latest_seq for i, a in self.agents.items()},
            {i: a.final for i, a in self.agents.items()},
        )
        result["invalid_messages"] = dict(self.invalid)
        result["gaps_seen_by_recorder"] = {
            state_topic(j): c.gaps for j, c in self.checks.links.items() if c.gaps
        }
        result["unexpected_publishers"] = self.intruders
        result["fault"] = self.fault.describe() if self.fault else None
        if self.clock_mode == "realtime":
            result["lag_seconds"] = {
                str(i): _spread(a.lags) for i, a in self.agents.items() if a.lags
            }
            result["clock_skew_seconds"] = {
                str(i): _spread(a.skews) for i, a in self.agents.items() if a.skews
            }
        self._progress(time.monotonic(), final=True)
        self.bag.add_metadata(RESULT_METADATA, result)
        self.result = result

    def close(self, code: int | None = None, detail: str = "") -> None:
        if code is not None:
            self._finish(code, detail)
        self.bag.finish()


_CLOCK = struct.Struct("<iI")  # builtin_interfaces/Time after the CDR header
_CDR_HEADER = cdr.ENCAPSULATION_CDR_LE + b"\x00\x00"


def _spread(values: list[float]) -> dict[str, float]:
    return {
        "mean": statistics.fmean(values),
        "max": max(values),
        "min": min(values),
        "count": len(values),
    }


def _type_name(cls: type) -> str:
    module = cls.__module__.split(".")
    return f"{module[0]}/msg/{cls.__name__}"


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else ["etoc-supervisor", *args])
    rclpy.init(args=argv, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    interrupted = []
    signal.signal(signal.SIGINT, lambda *_: interrupted.append("SIGINT"))
    signal.signal(signal.SIGTERM, lambda *_: interrupted.append("SIGTERM"))
    node = None
    try:
        node = SupervisorNode()
        executor = make_executor()
        executor.add_node(node)
        while node.exit_code is None and not interrupted:
            executor.spin_once(timeout_sec=0.2)
        if interrupted and node.exit_code is None:
            node.close(EXIT_INTERRUPTED, f"interrupted by {interrupted[0]}")
        # Let the stop tick and the last messages reach everyone before leaving.
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        node.close()
        counts = node.bag.counts()
        node.get_logger().info(
            f"run ended ({node.result['ended']}): {node.detail}; bag {node.bag.directory} "
            f"with {sum(counts.values())} messages; peak RSS {peak_rss_mib():.1f} MiB; "
            f"CPU {cpu_seconds():.2f} s"
        )
        print(f"etoc-supervisor: bag: {node.bag.directory}", flush=True)
        if node.exit_code:
            print(f"etoc-supervisor: error: {node.detail}", file=sys.stderr, flush=True)
        return node.exit_code
    except EtocError as exc:
        print(f"etoc-supervisor: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ExternalShutdownException:
        if node is not None:
            node.close(EXIT_INTERRUPTED, "shut down from outside")
        return EXIT_INTERRUPTED
    finally:
        if node is not None:
            node.bag.finish()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
