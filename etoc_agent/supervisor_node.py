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

import signal
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import rclpy
from etoc_msgs.msg import ControlUpdate, RunStatus, StateBroadcast, Telemetry, Tick
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from etoc_msgs_schema import (
    CLOCK_TOPIC,
    STATUS_TOPIC,
    TICK_TOPIC,
    TOPIC_PREFIX,
    cdr,
    control_topic,
    state_topic,
    telemetry_topic,
)
from etoc_plant_sim.errors import EtocError

from .bag import RESULT_METADATA, RUN_METADATA, BagWriter
from .convert import seconds, time_msg
from .faults import parse_fault
from .inbox import Inbox
from .qos import CLOCK_QOS, EVENT_QOS, TICK_QOS, qos_dict
from .run_config import (
    declare_run_parameters,
    make_executor,
    peak_rss_mib,
    rss_mib,
    scenario_for_run,
)
from .watch import AgentWatch, diagnose_stall, link_report

__all__ = ["EXIT_FAULT", "EXIT_INTERRUPTED", "SupervisorNode", "main"]

EXIT_FAULT = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class SupervisorNode(Node):
    """The run's clock and recorder; ``exit_code`` is set once the run has ended."""

    def __init__(self) -> None:
        super().__init__("etoc_supervisor")
        run = declare_run_parameters(self)
        bag_dir = self.declare_parameter("bag_dir", "").value
        self.startup_timeout = float(
            self.declare_parameter(
                "startup_timeout", 120.0, ParameterDescriptor(dynamic_typing=True)
            ).value
        )
        if not bag_dir:
            raise EtocError("etoc_supervisor: parameter bag_dir: required, got nothing")
        self.run = run
        self.scenario = scenario_for_run(run)
        self.ids = [a.id for a in self.scenario.agents]
        self.h = self.scenario.params.h
        self.n_ticks = self.scenario.params.n_ticks
        self.agents = {i: AgentWatch() for i in self.ids}
        self.tick = -1  # the tick in progress; -1 while starting
        self.exit_code: int | None = None
        self.detail = ""
        self._started_wall = time.monotonic()
        self._running_since: float | None = None
        self._rss_at_start: float | None = None
        self._ready_unix: float | None = None
        self._sim_now = 0.0
        self._tick_started = time.monotonic()
        self._stopping_since: float | None = None
        self._last_graph_check = 0.0
        self.fault = parse_fault(run.fault, set(self.ids))
        # The supervisor validates what it records with the same checks as the agents.
        self.checks = Inbox(tuple(self.ids), keep_values=False)
        self.invalid: dict[str, int] = {}
        self.intruders: dict[str, list[str]] = {}

        if Path(bag_dir).exists():
            raise EtocError(f"etoc_supervisor: parameter bag_dir: {bag_dir} exists already")
        self.bag = BagWriter(
            Path(bag_dir),
            custom_data={
                "etoc.scenario": str(Path(run.scenario_file).resolve()),
                "etoc.clock_mode": run.clock_mode,
            },
        )
        self.bag.add_metadata(
            RUN_METADATA,
            {
                "scenario": self.scenario.name,
                "scenario_file": str(Path(run.scenario_file).resolve()),
                "clock_mode": run.clock_mode,
                "h": self.h,
                "duration": self.scenario.params.duration,
                "n_ticks": self.n_ticks,
                "agent_ids": self.ids,
                "y_star": self.scenario.y_star,
                "agent_timeout": run.agent_timeout,
                "real_time_factor": run.real_time_factor,
                "fault": self.fault.describe() if self.fault else None,
                "modes": {
                    "communication": self.scenario.params.comm_mode,
                    "control": self.scenario.params.control_mode,
                },
            },
        )
        self._clock_pub = self._publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        self._tick_pub = self._publisher(Tick, TICK_TOPIC, TICK_QOS)
        self._status_pub = self._publisher(RunStatus, STATUS_TOPIC, EVENT_QOS)
        for i in self.ids:
            self._record_raw(StateBroadcast, state_topic(i), self._on_state(i))
            self._record_raw(ControlUpdate, control_topic(i), None)
            self._record_raw(Telemetry, telemetry_topic(i), self._on_telemetry(i))
        if self.fault is not None:
            self.get_logger().warning(f"FAULT INJECTION for this run: {self.fault.describe()}")
            self._status(RunStatus.STARTING, f"fault injection: {self.fault.describe()}")
        self._status(RunStatus.STARTING, "waiting for every agent's t = 0 broadcast")
        self._publish(self._clock_pub, CLOCK_TOPIC, Clock(clock=time_msg(0.0)))
        self.create_timer(0.1, self._watchdog)
        self._realtime_timer = None

    # -- publishing and recording --------------------------------------------------------
    def _publisher(self, cls: type, topic: str, qos) -> object:
        self.bag.add_channel(topic, _type_name(cls), [qos_dict(qos)])
        return self.create_publisher(cls, topic, qos)

    def _publish(self, pub, topic: str, msg: object) -> None:
        data = serialize_message(msg)
        pub.publish(data)
        self.bag.write(topic, data)

    def _record_raw(self, cls: type, topic: str, handler) -> None:
        self.bag.add_channel(topic, _type_name(cls), [qos_dict(EVENT_QOS)])
        # The raw bytes go to the bag as they are; the handler gets them decoded by the
        # schema-generated CDR decoder, several times cheaper than rclpy's (bench/).
        decode = cdr.decoder(_type_name(cls))

        def receive(data: bytes) -> None:
            self.bag.write(topic, data)
            if handler is not None and self.exit_code is None:
                handler(decode(data))

        self.create_subscription(cls, topic, receive, EVENT_QOS, raw=True)

    def _status(self, phase: int, detail: str) -> None:
        msg = RunStatus(
            phase=phase,
            stamp=time_msg(self._sim_now),
            clock_mode=self.run.clock_mode,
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
                return
            if msg.tick == Telemetry.FINAL:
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
                return
            watch.waiting_for = []
            if msg.tick == Telemetry.READY:
                watch.ready = True
                watch.latest_seq = msg.latest_seq
                self._maybe_start()
                return
            if self.run.clock_mode == "lockstep":
                if msg.tick != self.tick:
                    self._fault(
                        f"agent {agent_id} acknowledged tick {msg.tick} while the clock is at "
                        f"tick {self.tick}"
                    )
                    return
                watch.acked_tick = msg.tick
                watch.latest_seq = msg.latest_seq
                if all(a.acked_tick == self.tick for a in self.agents.values()):
                    self._next_tick()
            else:
                watch.acked_tick = msg.tick
                watch.latest_seq = msg.latest_seq
                watch.lags.append(self._sim_now - seconds(msg.stamp))
                watch.skews.append(self._sim_now - seconds(msg.clock_seen))
                if self.tick >= self.n_ticks and all(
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
        self._status(RunStatus.RUNNING, f"{len(self.ids)} agents ready")
        self._running_since = time.monotonic()
        self._ready_unix = time.time()
        self._rss_at_start = rss_mib()
        self.get_logger().info(
            f"all {len(self.ids)} agents ready after "
            f"{self._running_since - self._started_wall:.2f} s; {self.n_ticks} ticks of "
            f"{self.h} s, clock {self.run.clock_mode}"
        )
        for watch in self.agents.values():
            watch.last_heard = time.monotonic()
        self.tick = 0
        if self.run.clock_mode == "lockstep":
            self._send_tick()
        else:
            self._realtime_timer = self.create_timer(
                self.h / self.run.real_time_factor, self._realtime_step
            )

    def _send_tick(self) -> None:
        self._tick_started = time.monotonic()
        msg = Tick(
            tick=self.tick,
            stamp=time_msg(self.tick * self.h),
            agent_ids=self.ids,
            latest_seq=[self.agents[i].latest_seq for i in self.ids],
            stop=False,
        )
        self._publish(self._tick_pub, TICK_TOPIC, msg)

    def _next_tick(self) -> None:
        self.tick += 1
        self._sim_now = self.tick * self.h
        self._publish(self._clock_pub, CLOCK_TOPIC, Clock(clock=time_msg(self._sim_now)))
        if self.tick >= self.n_ticks:
            self._begin_stop()
        else:
            self._send_tick()

    def _realtime_step(self) -> None:
        if self.exit_code is not None or self.tick >= self.n_ticks:
            return
        self.tick += 1
        self._sim_now = self.tick * self.h
        self._publish(self._clock_pub, CLOCK_TOPIC, Clock(clock=time_msg(self._sim_now)))

    # -- watching and ending -------------------------------------------------------------
    def _watchdog(self) -> None:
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
        if now - self._last_graph_check > 1.0:
            self._last_graph_check = now
            self._check_publishers()
        if self._stopping_since is not None:
            if now - self._stopping_since > self.run.agent_timeout:
                late = [i for i, a in self.agents.items() if a.final is None]
                self._fault(f"agents {late} sent no final report after the stop tick")
            return
        lockstep = self.run.clock_mode == "lockstep"
        stall = diagnose_stall(
            self.agents, self.tick, now, self.run.agent_timeout, lockstep, self._tick_started
        )
        if stall is not None:
            self._fault(f"{stall} (tick {self.tick}, t = {self.tick * self.h:.3f} s)")
        elif not lockstep and self.tick >= self.n_ticks:
            stale = [i for i, a in self.agents.items() if a.acked_tick != self.n_ticks - 1]
            if stale and now - max(a.last_heard for a in self.agents.values()) > 1.0:
                self._fault(f"agents {stale} did not report the last tick")

    def _check_publishers(self) -> None:
        """Report any publisher on an /etoc topic that the scenario does not account for."""
        expected = {TICK_TOPIC: "etoc_supervisor", STATUS_TOPIC: "etoc_supervisor"}
        for i in self.ids:
            for topic in (state_topic(i), control_topic(i), telemetry_topic(i)):
                expected[topic] = f"etoc_agent_{i}"
        for topic, _ in self.get_topic_names_and_types():
            if not topic.startswith(TOPIC_PREFIX + "/"):
                continue
            owners = {p.node_name for p in self.get_publishers_info_by_topic(topic)}
            strangers = sorted(owners - {expected.get(topic)}) if owners else []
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
        self._publish(
            self._tick_pub,
            TICK_TOPIC,
            Tick(
                tick=max(self.tick, 0),
                stamp=time_msg(self._sim_now),
                agent_ids=self.ids,
                latest_seq=[self.agents[i].latest_seq for i in self.ids],
                stop=True,
            ),
        )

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
            "supervisor_rss_mib": {
                "running": self._rss_at_start,
                "end": rss_mib(),
            },
        }
        result["links"] = link_report(
            {i: tuple(self.scenario.in_weights(i)) for i in self.ids},
            {i: a.latest_seq for i, a in self.agents.items()},
            self.agents,
        )
        result["invalid_messages"] = dict(self.invalid)
        result["gaps_seen_by_recorder"] = {
            state_topic(j): c.gaps for j, c in self.checks.links.items() if c.gaps
        }
        result["unexpected_publishers"] = self.intruders
        result["fault"] = self.fault.describe() if self.fault else None
        if self.run.clock_mode == "realtime":
            result["lag_seconds"] = {
                str(i): _spread(a.lags) for i, a in self.agents.items() if a.lags
            }
            result["clock_skew_seconds"] = {
                str(i): _spread(a.skews) for i, a in self.agents.items() if a.skews
            }
        self.bag.custom_data["etoc.ended"] = result["ended"]
        self.bag.add_metadata(RESULT_METADATA, result)
        self.result = result

    def close(self, code: int | None = None, detail: str = "") -> None:
        if code is not None:
            self._finish(code, detail)
        self.bag.finish()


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
            f"with {sum(counts.values())} messages; peak RSS {peak_rss_mib():.1f} MiB"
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
