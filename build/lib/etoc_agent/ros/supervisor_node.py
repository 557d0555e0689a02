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

from etoc_agent.records.model import RESULT_METADATA, RUN_METADATA, link_report
from etoc_agent.records.writer import BagWriter
from etoc_agent.ros.convert import time_msg
from etoc_agent.ros.executor import cpu_seconds, make_executor, peak_rss_mib, rss_mib
from etoc_agent.ros.params import declare
from etoc_agent.ros.qos import ACK_QOS, CLOCK_QOS, EVENT_QOS, PLAN_QOS, TICK_QOS, qos_dict
from etoc_agent.runtime.contracts import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    RESPAWN_GRACE_S,
    RUN_DEFAULTS,
    SUPERVISOR_DEFAULTS,
    SUPERVISOR_NODE,
    agent_node_name,
)
from etoc_agent.runtime.faults import parse_fault
from etoc_agent.runtime.inbox import Inbox
from etoc_agent.runtime.protocol import Publish
from etoc_agent.runtime.supervision import RunClock
from etoc_agent.runtime.watch import realtime_figures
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
from etoc_plant_sim.scenario_yaml import agent_ids

__all__ = ["SupervisorNode", "main"]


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
        # Endpoints first, from the agent ids alone (a strict YAML read): DDS discovery
        # then matches them with the agents' in its own threads while this thread
        # resolves the plan, the slow part of start-up.
        self.ids = agent_ids(scenario_file)
        self._channels: list[tuple[str, str, object]] = []  # for the bag, once it exists
        self._clock_pub = self._publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        self._tick_pub = self._publisher(Tick, TICK_TOPIC, TICK_QOS)
        self._status_pub = self._publisher(RunStatus, STATUS_TOPIC, EVENT_QOS)
        self._plan_pub = self._publisher(Plan, PLAN_TOPIC, PLAN_QOS)
        # Not the per-tick acknowledgements, unless asked: only each agent's out-neighbours
        # need them, and what they say (tick, sequence number) is in every trajectory row.
        self._batch_subs = []
        for i in self.ids:
            if run["record_acks"]:
                self._record_raw(Ack, ack_topic(i), None, ACK_QOS)
            self._record_raw(StateBroadcast, state_topic(i), self._on_state(i))
            self._record_raw(ControlUpdate, control_topic(i), None)
            self._record_raw(Telemetry, telemetry_topic(i), self._on_telemetry(i))
            batches = self._record_raw(Trajectory, trajectory_topic(i), self._on_trajectory(i))
            self._batch_subs.append(batches)
        self.plan = resolve_plan(scenario_file, float(run["duration"]), float(run["h"]))
        if self.plan.ids != self.ids:  # the same file read twice: only if it changed
            raise EtocError(f"{scenario_file}: agents: changed while the supervisor read it")
        self.h = self.plan.params.h
        self.n_ticks = self.plan.params.n_ticks
        self.clock = RunClock(
            ids=self.ids,
            h=self.h,
            n_ticks=self.n_ticks,
            clock_mode=self.clock_mode,
            agent_timeout=self.agent_timeout,
            startup_timeout=self.startup_timeout,
            tolerance=float(run["clock_tolerance"]) * self.rtf,  # simulated seconds
            rtf=self.rtf,
            started=self._started_wall,
            respawn_grace=RESPAWN_GRACE_S if run["respawn"] else 0.0,
        )
        self.agents = self.clock.agents
        self.exit_code: int | None = None
        self.detail = ""
        self._rss_at_start: float | None = None
        self._cpu_at_start: float | None = None
        self._ready_unix: float | None = None
        self._last_graph_check = 0.0
        self._graph_turn = 0  # where the next graph check starts in the list of topics
        self._last_progress = 0.0
        self.fault = parse_fault(str(run["fault"]), set(self.ids))
        # The supervisor validates what it records with the same checks as the agents.
        self.checks = Inbox(tuple(self.ids), keep_values=False)
        self.invalid: dict[str, int] = {}
        self.intruders: dict[str, list[str]] = {}

        p = self.plan.params
        # The bag last: bad input leaves nothing behind.
        self.bag = BagWriter(Path(bag_dir))
        for topic, type_name, qos in self._channels:
            self.bag.add_channel(topic, type_name, [qos_dict(qos)])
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
        self._channels.append((topic, _type_name(cls), qos))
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
        self._channels.append((topic, _type_name(cls), qos))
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
            stamp=time_msg(self.clock.sim_now),
            clock_mode=self.clock_mode,
            detail=detail,
        )
        self._publish(self._status_pub, STATUS_TOPIC, msg)

    # -- agents' messages: checked here, then handed to the protocol --------------------
    def _matched(self) -> bool:
        """Before the start: every agent listens for ticks and can reach the recorder."""
        if self.clock.tick >= 0:
            return True
        if self._tick_pub.get_subscription_count() < len(self.ids):
            return False
        return all(sub.get_publisher_count() >= 1 for sub in self._batch_subs)

    def _on_state(self, agent_id: int):
        def handle(msg: StateBroadcast) -> None:
            why = self.checks.offer(
                agent_id, msg.agent_id, msg.seq, msg.tick, msg.z, msg.v, msg.incarnation
            )
            if why is not None:
                self._invalid(state_topic(agent_id), why)
                return
            now, wall = time.monotonic(), time.time()
            self._do(self.clock.on_state(agent_id, msg.seq, now, wall, self._matched()))

        return handle

    def _on_telemetry(self, agent_id: int):
        def handle(msg: Telemetry) -> None:
            if msg.agent_id != agent_id:
                self._invalid(telemetry_topic(agent_id), f"agent id {msg.agent_id}")
                return
            now, wall = time.monotonic(), time.time()
            self._do(self.clock.on_report(agent_id, msg, now, wall, self._matched()))

        return handle

    def _on_trajectory(self, agent_id: int):
        def handle(msg: Trajectory) -> None:
            if msg.agent_id != agent_id:
                self._invalid(trajectory_topic(agent_id), f"agent id {msg.agent_id}")
                return
            self._do(self.clock.on_batch(agent_id, msg, time.monotonic(), time.time()))

        return handle

    # -- what the protocol asks for -------------------------------------------------------
    def _do(self, outs: list[Publish]) -> None:
        for out in outs:
            if out.kind == "clock":
                self._publish_clock(out.data)
            elif out.kind == "tick":
                self._publish(self._tick_pub, TICK_TOPIC, self._tick_msg(out.data))
            elif out.kind == "running":
                self._running(out.data)
            elif out.kind == "end":
                code, detail = out.data
                if code:
                    self.get_logger().error(detail)
                self._finish(code, detail)

    def _running(self, detail: str) -> None:
        self._status(RunStatus.RUNNING, detail)
        self._ready_unix = time.time()
        self._rss_at_start = rss_mib()
        self._cpu_at_start = cpu_seconds()
        self.get_logger().info(
            f"all {len(self.ids)} agents ready after "
            f"{self.clock.running_since - self._started_wall:.2f} s; {self.n_ticks} ticks of "
            f"{self.h} s, clock {self.clock_mode}"
        )
        if self.clock_mode == "realtime":  # /clock for tools only: once per simulated second
            self._realtime_timer = self.create_timer(
                1.0 / self.rtf,
                lambda: self._do(self.clock.on_clock_timer(time.monotonic(), time.time())),
            )

    def _tick_msg(self, stop: bool) -> Tick:
        c = self.clock
        start = c.start_unix or 0.0
        return Tick(
            tick=c.horizon if self.clock_mode == "lockstep" and not stop else max(c.tick, 0),
            stamp=time_msg(c.sim_now if stop else max(c.tick, 0) * self.h),
            # array.array: rclpy takes it without checking every element in Python.
            agent_ids=array("I", self.ids),
            latest_seq=array("Q", [self.agents[i].latest_seq for i in self.ids]),
            stop=stop,
            start_unix=start,
            real_time_factor=self.rtf if start else 0.0,
        )

    def _progress(self, now: float, final: bool = False) -> None:
        """One line for launch.sh to show on a terminal: tick, simulated time, speed."""
        c = self.clock
        if not self.progress_file or c.tick < 0:
            return
        if now - self._last_progress < 0.25 and not final:
            return
        self._last_progress = now
        wall = now - (c.running_since or now)
        t = c.tick * self.h if self.clock_mode == "lockstep" else c.realtime_now(time.time())
        rtf = t / wall if wall > 0 else 0.0
        line = f"tick {c.tick}/{self.n_ticks}  t = {t:.2f} s  real-time factor {rtf:.2f}"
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
        if self.clock.tick >= 0:
            self._progress(now)
            if now - self._last_graph_check > 1.0:
                self._last_graph_check = now
                self._check_publishers()
        self._do(self.clock.on_watchdog(now, time.time(), self._matched()))

    def _check_publishers(self, every_topic: bool = False) -> None:
        """Report any publisher on an /etoc topic that the scenario does not account for.

        At most ``GRAPH_CHECK_TOPICS`` topics per call, in turn (all of them when
        ``every_topic``, at the end): py-spy showed asking for every topic's publishers
        each second was half the supervisor's CPU at N = 128 (640 topics)."""
        mine = {SUPERVISOR_NODE}
        expected = {TICK_TOPIC: mine, STATUS_TOPIC: mine, PLAN_TOPIC: mine}
        for i in self.ids:
            for topic in (state_topic(i), control_topic(i), telemetry_topic(i)):
                expected[topic] = {agent_node_name(i)}
            for topic in (trajectory_topic(i), ack_topic(i)):
                expected[topic] = {agent_node_name(i)}
        topics = sorted(t for t, _ in self.get_topic_names_and_types())
        topics = [t for t in topics if t.startswith(TOPIC_PREFIX + "/")]
        if not every_topic and len(topics) > GRAPH_CHECK_TOPICS:
            first = self._graph_turn % len(topics)
            self._graph_turn = first + GRAPH_CHECK_TOPICS
            topics = (topics + topics)[first : first + GRAPH_CHECK_TOPICS]
        for topic in topics:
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

    def _fault(self, detail: str) -> None:
        self._do(self.clock._fault(detail))

    def _finish(self, code: int, detail: str) -> None:
        """End the run: stop the agents, write the result, finish the bag."""
        if self.exit_code is not None:
            return
        if self.context.ok():
            # A last look: a short lockstep run can end between two watchdog checks.
            self._check_publishers(every_topic=True)
        self.exit_code, self.detail = code, detail
        if self.clock.stopping_since is None:
            self._publish(self._tick_pub, TICK_TOPIC, self._tick_msg(True))
        phase = RunStatus.FINISHED if code == 0 else RunStatus.FAULT
        self._status(phase, detail)
        running_since = self.clock.running_since
        wall = time.monotonic() - (running_since or self._started_wall)
        result = {
            "ended": {0: "normal", EXIT_INTERRUPTED: "interrupted"}.get(code, "fault"),
            "exit_code": code,
            "detail": detail,
            "ticks_completed": max(self.clock.tick, 0),
            "t_final": self.clock.sim_now,
            "wall_seconds": wall,
            "startup_seconds": (running_since or time.monotonic()) - self._started_wall,
            "ready_unix_time": self._ready_unix,
            # CPU seconds the supervisor spent from the first tick to the end.
            "supervisor_cpu_s_ticking": cpu_seconds() - (self._cpu_at_start or cpu_seconds()),
            "supervisor_rss_mib": {
                "running": self._rss_at_start,
                "end": rss_mib(),
            },
        }
        sent = {i: a.latest_seq for i, a in self.agents.items()}
        # A respawned agent's sequence numbers count on from its checkpoint's: what it
        # sent is what the recorder took in from it (every incarnation).
        for i in {r["agent"] for r in self.clock.restarts}:
            link = self.checks.links[i]
            sent[i] = link.received + link.gaps
        result["links"] = link_report(
            {i: tuple(self.plan.agent(i).in_weights) for i in self.ids},
            sent,
            {i: a.final for i, a in self.agents.items()},
        )
        result["invalid_messages"] = dict(self.invalid)
        result["gaps_seen_by_recorder"] = {
            state_topic(j): c.gaps for j, c in self.checks.links.items() if c.gaps
        }
        result["unexpected_publishers"] = self.intruders
        result["fault"] = self.fault.describe() if self.fault else None
        if self.clock_mode == "realtime":
            result.update(realtime_figures(self.agents))
            result["restarts"] = self.clock.restarts
        self._progress(time.monotonic(), final=True)
        self.bag.add_metadata(RESULT_METADATA, result)
        self.result = result

    def close(self, code: int | None = None, detail: str = "") -> None:
        if code is not None:
            self._finish(code, detail)
        self.bag.finish()


# Topics whose publishers one graph check (once a second) looks at: all of them up to
# N = 12 (5 per agent and 3 of the supervisor's), each within 10 s at N = 128.
GRAPH_CHECK_TOPICS = 64
_CLOCK = struct.Struct("<iI")  # builtin_interfaces/Time after the CDR header
_CDR_HEADER = cdr.ENCAPSULATION_CDR_LE + b"\x00\x00"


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
