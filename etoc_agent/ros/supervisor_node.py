"""The supervisor: owns ``/clock``, runs the clock protocol, watches agents, records the bag.

Lockstep (default): once every agent has broadcast at t = 0 and reported ready, the tick
message grants a horizon (the last tick the agents may take, with each agent's latest
broadcast sequence number); the agents then pace each other with their acknowledgements
(a decentralised barrier the supervisor is not on). The supervisor follows each agent's
trajectory batches: ``/clock`` moves to the slowest agent's completed tick, one message
per batch, and the horizon moves on with it. Realtime: a tick-0 message announces the
wall time of t = 0, the agents step on their own clocks, ``/clock`` goes out once per
simulated second for tools, and each agent's lag and clock skew, read from its batches,
are measured and reported (docs/design.md#the-clock-protocol).

Either way an agent silent for ``agent_timeout`` seconds ends the run with an error
that names it, and the bag is finished on every exit path.

    etoc-supervisor --ros-args -p scenario_file:=S.yaml -p bag_dir:=runs/x/bag
"""

from __future__ import annotations

import signal
import sys
import time
from array import array
from collections.abc import Sequence
from pathlib import Path
from typing import assert_never

import rclpy
from etoc_msgs.msg import (
    Ack,
    ControlUpdate,
    Plan,
    Rejected,
    RunStatus,
    StateBroadcast,
    Telemetry,
    Tick,
    Trajectory,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock

from etoc_agent.atomic import write_atomic
from etoc_agent.records.model import RESULT_METADATA, RUN_METADATA, RunEnding
from etoc_agent.records.writer import BagWriter
from etoc_agent.ros.auth import load_auth
from etoc_agent.ros.convert import time_msg
from etoc_agent.ros.executor import cpu_seconds, make_executor, peak_rss_mib, rss_mib
from etoc_agent.ros.params import declare
from etoc_agent.ros.qos import (
    ACK_QOS,
    CLOCK_QOS,
    EVENT_QOS,
    PLAN_QOS,
    PLAN_READER_QOS,
    TICK_QOS,
    qos_dict,
)
from etoc_agent.runtime.contracts import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    EXIT_SUSPECT,
    RESPAWN_GRACE_S,
    RUN_DEFAULTS,
    SUPERVISOR_DEFAULTS,
    SUPERVISOR_NODE,
    agent_node_name,
)
from etoc_agent.runtime.faults import parse_fault
from etoc_agent.runtime.inbox import Inbox
from etoc_agent.runtime.keys import SUPERVISOR_ID
from etoc_agent.runtime.supervision import ClockTo, Order, RunClock, RunEnd, Running, SendTick
from etoc_agent.runtime.watch import realtime_figures
from etoc_msgs_schema import (
    CLOCK_TOPIC,
    PLAN_TOPIC,
    REJECTED_TOPIC,
    STATUS_TOPIC,
    TICK_TOPIC,
    TOPIC_PREFIX,
    ack_topic,
    agent_topic_id,
    cdr,
    control_topic,
    state_topic,
    telemetry_topic,
    trajectory_topic,
)
from etoc_msgs_schema.encode import clock_bytes
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.plan import FORMAT, RunPlan
from etoc_plant_sim.scenario_yaml import agent_ids

__all__ = ["SupervisorNode", "main"]


def resolve_plan(scenario_file: str, duration: float | None, h: float | None) -> RunPlan:
    """The scenario with the run's overrides (``None``: not given), resolved into the numeric
    plan (heavy imports: sympy, scipy, networkx, in this process only)."""
    from etoc_plant_sim.plan import plan_from_scenario
    from etoc_plant_sim.scenario import load_scenario

    return plan_from_scenario(load_scenario(scenario_file).with_overrides(duration, h))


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
        self.auth = load_auth(run, [SUPERVISOR_ID], [SUPERVISOR_ID, *self.ids])
        self.rejected: dict[str, dict] = {}  # topic -> count, reasons, publishers seen
        self._channels: list[tuple[str, str, QoSProfile]] = []  # for the bag, once it exists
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
            self._record_raw(
                StateBroadcast, state_topic(i), self._on_state(i), validate=self._state_check(i)
            )
            self._record_raw(ControlUpdate, control_topic(i), None)
            self._record_raw(Telemetry, telemetry_topic(i), self._on_telemetry(i))
            batches = self._record_raw(Trajectory, trajectory_topic(i), self._on_trajectory(i))
            self._batch_subs.append(batches)
        if self.auth.on:  # forged plans and ticks are recorded too (ours are checked, skipped)
            own = ((Plan, PLAN_TOPIC, PLAN_READER_QOS), (Tick, TICK_TOPIC, TICK_QOS))
            for cls, topic, qos in own:
                self.create_subscription(cls, topic, self._on_own_topic(cls, topic), qos, raw=True)
            self._channels.append((REJECTED_TOPIC, _type_name(Rejected), EVENT_QOS))
        # A ROS parameter cannot be None: its 0 default means "not given".
        given = {k: float(run[k]) or None for k in ("duration", "h")}
        self.plan = resolve_plan(scenario_file, given["duration"], given["h"])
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
        plan = Plan(format=FORMAT, plan=self.plan.to_json(), run_id=str(run["run_id"]))
        self._publish(self._plan_pub, PLAN_TOPIC, plan)
        self._status(RunStatus.STARTING, "waiting for every agent's t = 0 broadcast")
        self._publish_clock(0.0)
        self.create_timer(0.1, self._watchdog)
        self._realtime_timer: Timer | None = None

    # -- publishing and recording --------------------------------------------------------
    def _publisher(self, cls: type, topic: str, qos: QoSProfile) -> Publisher:
        self._channels.append((topic, _type_name(cls), qos))
        return self.create_publisher(cls, topic, qos)

    def _publish(self, pub, topic: str, msg: object) -> None:
        if topic == CLOCK_TOPIC:  # ROS's own clock topic, for tools: not an etoc message
            data = msg if isinstance(msg, bytes) else serialize_message(msg)
        else:
            data = self.auth.seal(SUPERVISOR_ID, topic, msg, self.ids)
        pub.publish(data)
        self.bag.write(topic, data)

    def _publish_clock(self, t: float) -> None:
        """``/clock`` = t, packed by :mod:`etoc_msgs_schema.encode` (an rclpy message and its
        serialisation were a tenth of the supervisor's time when it went out every tick)."""
        self._publish(self._clock_pub, CLOCK_TOPIC, clock_bytes(t))

    def _record_raw(self, cls: type, topic: str, handler, qos=EVENT_QOS, validate=None):
        self._channels.append((topic, _type_name(cls), qos))
        # The raw bytes go to the bag as they are; the handler gets them decoded by the
        # schema-generated CDR decoder, several times cheaper than rclpy's (bench/).
        decode = cdr.decoder(_type_name(cls))

        parsed = agent_topic_id(topic)
        assert parsed is not None, topic  # only agents' topics are recorded raw
        sender = parsed[0]

        def receive(data: bytes) -> None:
            msg = decode(data)
            why = self.auth.check(topic, data, sender, msg.mac_to)
            if why is None and validate is not None:
                why = validate(msg)
            if why is not None:
                self._reject(topic, _type_name(cls), why, data)
                return
            self.bag.write(topic, data)
            if handler is not None and self.exit_code is None:
                handler(msg)

        return self.create_subscription(cls, topic, receive, qos, raw=True)

    def _on_own_topic(self, cls: type, topic: str):
        """Plan and tick: ours come back and are skipped; any other is recorded apart."""
        decode = cdr.decoder(_type_name(cls))

        def receive(data: bytes) -> None:
            msg = decode(data)
            why = self.auth.check(topic, data, SUPERVISOR_ID, msg.mac_to, receiver=self.ids[0])
            if why is None and cls is Plan and msg.run_id != self.run["run_id"]:
                why = f"run id {msg.run_id!r}: not this run's"
            if why is not None:
                self._reject(topic, _type_name(cls), why, data)

        return receive

    def _reject(self, topic: str, type_name: str, why: str, data: bytes) -> None:
        """Record a message that failed its check on its own channel, and who publishes."""
        seen = self.rejected.setdefault(topic, {"count": 0, "reasons": {}, "publishers": []})
        seen["count"] += 1
        seen["reasons"][why] = seen["reasons"].get(why, 0) + 1
        publishers = [
            f"{p.node_namespace.rstrip('/')}/{p.node_name} gid={bytes(p.endpoint_gid).hex()}"
            for p in self.get_publishers_info_by_topic(topic)
        ]
        seen["publishers"] = sorted(set(seen["publishers"]) | set(publishers))
        if seen["count"] & (seen["count"] - 1) == 0:  # 1st, 2nd, 4th, ...: named, not a flood
            self.get_logger().warning(
                f"rejected message {seen['count']} on {topic}: {why}; publishers: {publishers}"
            )
        rejected = Rejected(
            stamp=time_msg(time.time()),
            topic=topic,
            type_name=type_name,
            reason=why,
            publishers="; ".join(publishers),
            data=data,
        )
        self.bag.write(REJECTED_TOPIC, serialize_message(rejected))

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

    def _state_check(self, agent_id: int):
        """The agents' own checks of a broadcast (id, order, finite): a replayed genuine
        broadcast passes its tag but not these, and is recorded apart too."""

        def check(msg: StateBroadcast) -> str | None:
            return self.checks.offer(
                agent_id, msg.agent_id, msg.seq, msg.tick, msg.z, msg.v, msg.incarnation
            )

        return check

    def _on_state(self, agent_id: int):
        def handle(msg: StateBroadcast) -> None:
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
    def _do(self, outs: list[Order]) -> None:
        for out in outs:
            match out:
                case ClockTo(t):
                    self._publish_clock(t)
                case SendTick(stop):
                    self._publish(self._tick_pub, TICK_TOPIC, self._tick_msg(stop))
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
        self._ready_unix = time.time()
        self._rss_at_start = rss_mib()
        self._cpu_at_start = cpu_seconds()
        ready_after = (self.clock.running_since or self._started_wall) - self._started_wall
        self.get_logger().info(
            f"all {len(self.ids)} agents ready after {ready_after:.2f} s; {self.n_ticks} ticks "
            f"of {self.h} s, clock {self.clock_mode}"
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
        write_atomic(self.progress_file, line + "\n")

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
        realtime = self.clock_mode == "realtime"
        result = RunEnding(
            code=code,
            detail=detail,
            interrupted=code == EXIT_INTERRUPTED,
            ticks_completed=max(self.clock.tick, 0),
            t_final=self.clock.sim_now,
            wall_seconds=time.monotonic() - (running_since or self._started_wall),
            startup_seconds=(running_since or time.monotonic()) - self._started_wall,
            ready_unix_time=self._ready_unix,
            cpu_s_ticking=cpu_seconds() - (self._cpu_at_start or cpu_seconds()),
            rss_mib_running=self._rss_at_start,
            rss_mib_end=rss_mib(),
            in_neighbours={i: tuple(self.plan.agent(i).in_weights) for i in self.ids},
            sent=self._sent(),
            finals={i: a.final for i, a in self.agents.items()},
            invalid_messages=self.invalid,
            gaps_seen_by_recorder={
                state_topic(j): c.gaps for j, c in self.checks.links.items() if c.gaps
            },
            unexpected_publishers=self.intruders,
            fault=self.fault.describe() if self.fault else None,
            realtime=realtime_figures(self.agents) if realtime else None,
            restarts=self.clock.restarts,
            authenticated=self.auth.on,
            rejected_messages=self.rejected,
            suspect_code=EXIT_SUSPECT,
        ).record()
        if result["ended"] == "suspect":
            self.exit_code, self.detail = EXIT_SUSPECT, result["detail"]
            self.get_logger().warning(self.detail)
        self._progress(time.monotonic(), final=True)
        self.bag.add_metadata(RESULT_METADATA, result)
        self.result = result

    def _sent(self) -> dict[int, int]:
        """Broadcasts per agent. A respawned agent's sequence numbers count on from its
        checkpoint's: what it sent is what the recorder took in from it (every incarnation)."""
        sent = {i: a.latest_seq for i, a in self.agents.items()}
        for i in {r["agent"] for r in self.clock.restarts}:
            link = self.checks.links[i]
            sent[i] = link.received + link.gaps
        return sent

    def close(self, code: int | None = None, detail: str = "") -> None:
        if code is not None:
            self._finish(code, detail)
        self.bag.finish()


# Topics whose publishers one graph check (once a second) looks at: all of them up to
# N = 12 (5 per agent and 3 of the supervisor's), each within 10 s at N = 128.
GRAPH_CHECK_TOPICS = 64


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
            what = "warning" if node.exit_code == EXIT_SUSPECT else "error"
            print(f"etoc-supervisor: {what}: {node.detail}", file=sys.stderr, flush=True)
        return node.exit_code or 0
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
