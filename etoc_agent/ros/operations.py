"""What the supervisor adds for the people who operate a run: health on ``/diagnostics``
(``runtime/health.py``'s rules, at 1 Hz and at once when a level changes, recorded in
the bag), the watch on the discovery server, what a start-up fault adds about agents
DDS never discovered (``discovery.py``), and the live view (``live_view.py``).

Apart from the supervisor node because it is its own concern, paced by wall time in
both clock modes; it only reads what the node, its clock and its recorder know.
"""

from __future__ import annotations

import math
import re
import time
from typing import TYPE_CHECKING, Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

from etoc_agent.ros.discovery import ServerWatch, server_address, unfound
from etoc_agent.ros.graph_watch import plant_publishers
from etoc_agent.ros.live_view import LiveView
from etoc_agent.runtime.contracts import EXIT_FAULT
from etoc_agent.runtime.health import (
    AgentFacts,
    HealthLog,
    HealthRules,
    agent_level,
    run_level,
)
from etoc_msgs_schema import (
    CLOCK_TOPIC,
    DIAGNOSTICS_TOPIC,
    STATUS_TOPIC,
    TICK_TOPIC,
    agent_topic_id,
    control_topic,
    state_topic,
    trajectory_topic,
)
from etoc_msgs_schema.diagnostics import Status, diagnostics_bytes

if TYPE_CHECKING:
    from etoc_agent.ros.supervisor_node import SupervisorNode

__all__ = ["DIAGNOSTICS_QOS", "Operations", "agent_status_name"]

# As diagnostic_updater publishes: reliable, volatile, a short history.
DIAGNOSTICS_QOS = QoSProfile(
    depth=10,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)
PUBLISH_S = 1.0  # a DiagnosticArray at least this often (wall time)
EVALUATE_S = 0.5  # the levels are looked at this often; a change is published at once
SEEN_EVERY_S = 1.0  # during the start-up, the graph's node names are noted this often
RUN_STATUS = "etoc/run"
HARDWARE_ID = "etoc"
# A status as assessed: its level, its words, and (agent id, facts) for an agent's.
Assessed = tuple[int, str, tuple[int, AgentFacts] | None]
_NAMED = re.compile(r"agents? \[?([\d, ]+)\]?")


def agent_status_name(agent_id: int) -> str:
    return f"etoc/agent_{agent_id}"


def _named(detail: str) -> set[int]:
    """The agents a fault's words name ("agent 4 stopped answering", "agents [1, 2] ...")."""
    return {int(n) for m in _NAMED.finditer(detail) for n in re.findall(r"\d+", m.group(1))}


class Operations:
    """Made by the supervisor node once its clock exists, before the bag opens (the
    ``/diagnostics`` channel must be in it); ``tick`` from its watchdog, ``finish`` at
    the end, whose return goes into the result record."""

    def __init__(self, node: SupervisorNode) -> None:
        self.node = node
        clock = node.clock
        self.rules = HealthRules.for_run(clock.lockstep, clock.agent_timeout, node.rtf)
        self.log = HealthLog()
        self.server = ServerWatch(
            server_address(), int(node.run["discovery_server_pid"]), self._lost_server
        )
        self._pub = node.rec.publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self.live = _live_view(node)
        self._rejected: dict[int, tuple[int, float]] = {}  # agent -> (count, when it grew)
        self._levels: dict[str, int] = {}
        self._evaluated = -math.inf
        self.cpu_s = 0.0  # what /diagnostics cost this thread (the result's diagnostics_cpu_s)
        self._next_publish = 0.0  # monotonic: the first array at once
        # The start-up fault: also the agents nobody discovered, or that left since.
        self.seen: set[str] = set()  # node names listed during the start-up
        self._looked = -math.inf
        lacks = clock.lacks
        clock.lacks = lambda missing: (
            lacks(missing)
            + unfound(missing, set(node.get_node_names()), self.server.server, self.seen)
            + (f"; {self.server.words}" if self.server.words else "")
        )

    def _lost_server(self, words: str) -> None:
        self.node.get_logger().warning(words)
        self.node.note(words)

    def tick(self, now: float) -> None:
        """From the watchdog (10 Hz): the levels every EVALUATE_S; an array every PUBLISH_S
        on the dot (no drift), and at once when a level changed."""
        began = time.thread_time()
        try:
            self._tick(now)
        finally:
            self.cpu_s += time.thread_time() - began

    def _tick(self, now: float) -> None:
        self.server.check(now, self.node.clock.sim_now)
        if self.node.clock.tick < 0 and now - self._looked >= SEEN_EVERY_S:
            self._looked = now
            self.seen.update(self.node.get_node_names())
        due = now >= self._next_publish
        if not due and now - self._evaluated < EVALUATE_S:
            return
        self._evaluated = now
        assessed = self._assess(now, None)
        levels = {name: a[0] for name, a in assessed.items()}
        if due or levels != self._levels:
            if due:  # on the dot, unless it fell a whole period behind
                late = now - self._next_publish >= PUBLISH_S
                self._next_publish = (now if late else self._next_publish) + PUBLISH_S
            self._publish(now, assessed)
        self._levels = levels

    def finish(self, code: int, detail: str) -> dict[str, Any]:
        """The last array (the run's ending in it), and the result record's fields."""
        now = time.monotonic()
        self._publish(now, self._assess(now, (code, detail)), (code, detail))
        live = {"live_view": self.live.figures()} if self.live is not None else {}
        costs = {"diagnostics_cpu_s": round(self.cpu_s, 6)}
        return {"health": self.log.record(), **costs, **self.server.record(), **live}

    def close(self) -> None:
        """After the bag: the live view's last messages have gone out to its clients."""
        if self.live is not None:
            self.live.close()
            self.live = None

    # -- the statuses ----------------------------------------------------------------------
    def _rejections(self, now: float) -> dict[int, tuple[int, float]]:
        counts: dict[int, int] = {}
        for topic, seen in self.node.rec.rejected.items():
            parsed = agent_topic_id(topic)
            if parsed is not None:
                counts[parsed[0]] = counts.get(parsed[0], 0) + seen["count"]
        for i, n in counts.items():
            if n > self._rejected.get(i, (0, 0.0))[0]:
                self._rejected[i] = (n, now)
        return self._rejected

    def _assess(self, now: float, ending: tuple[int, str] | None) -> dict[str, Assessed]:
        """Each status's level, words and facts (logged in ``log``), cheaply: the array is
        built from them only when it goes out."""
        clock, rules, plants = self.node.clock, self.rules, self.node.rec.plants.plants
        rejected = self._rejections(now)
        named = _named(ending[1]) if ending and ending[0] == EXIT_FAULT else set()
        out: dict[str, Assessed] = {}
        agents: dict[int, int] = {}
        for i, a in clock.agents.items():
            plant = plants.get(i)
            newest = max((r["incarnation"] for r in clock.restarts if r["agent"] == i), default=0)
            facts = AgentFacts(
                silent_s=now - a.last_heard,
                rejected_age_s=now - rejected[i][1] if i in rejected else None,
                lag_s=a.lag.last if not clock.lockstep and a.lag.count else None,
                sample_age_s=now - plant.heard_at if plant and plant.samples else None,
                sensor_timeout=plant.link.sensor_timeout if plant else None,
                named_in_fault=i in named,
                heard=a.last_heard > clock.started,
                rejoining=newest if newest > a.incarnation else None,
            )
            level, words = agent_level(facts, rules)
            agents[i] = level
            out[agent_status_name(i)] = (level, words, (i, facts))
        level, words = self._run_level(agents, ending, now)
        out[RUN_STATUS] = (level, words, None)
        for name, (level, words, _) in out.items():
            self.log.note(name, level, clock.sim_now, words)
        return out

    def _run_level(
        self, levels: dict[int, int], ending: tuple[int, str] | None, now: float
    ) -> tuple[int, str]:
        node, clock = self.node, self.node.clock
        concerns = []
        if node.graph.intruders:
            concerns.append(f"unexpected publishers on {sorted(node.graph.intruders)}")
        if not clock.lockstep and (overloaded := clock.overload.sentence()):
            concerns.append(overloaded)
        if self.server.lost_at is not None:
            concerns.append(f"discovery server {self.server.server} lost")
        starting = now - clock.started if clock.tick < 0 else None
        return run_level(levels, ending, concerns, starting, self.rules)

    def _agent_values(
        self, i: int, f: AgentFacts, now: float, counts: dict[str, int]
    ) -> dict[str, Any]:
        clock, a = self.node.clock, self.node.clock.agents[i]
        if a.state_tick < 0:
            age = None
        elif clock.lockstep:
            age = clock.sim_now - a.state_tick * clock.h  # simulated seconds
        else:
            age = now - a.state_heard  # wall seconds
        values: dict[str, Any] = {
            "tick": max(a.acked_tick, -1),
            "broadcasts": counts.get(state_topic(i), 0),
            "control_updates": counts.get(control_topic(i), 0),
            "last_broadcast_age_s": age,
            "silent_s": f.silent_s,
            "rejected": self._rejected.get(i, (0, 0.0))[0],
            "restarts": sum(1 for r in clock.restarts if r["agent"] == i),
            "incarnation": a.incarnation,
        }
        if not clock.lockstep:
            values["lag_s"] = f.lag_s
            values["lag_p99_s"] = a.lag.quantile(0.99) if a.lag.count else None
            values["skew_s"] = a.skew_estimator.estimate
        if f.sensor_timeout is not None:  # an external plant
            values["sample_age_s"] = f.sample_age_s
        return values

    def _run_values(self, ending: tuple[int, str] | None, agents_not_ok: int) -> dict[str, Any]:
        node, clock = self.node, self.node.clock
        phase = "starting" if clock.tick < 0 else "stopping" if clock.stopping_since else "running"
        values: dict[str, Any] = {
            "phase": "ended" if ending else phase,
            "tick": max(clock.tick, -1),
            "t": clock.sim_now,
            "clock_mode": node.clock_mode,
            "agents": len(clock.agents),
            "agents_not_ok": agents_not_ok,
            "rejected": sum(s["count"] for s in node.rec.rejected.values()),
            "unexpected_publishers": sum(len(v) for v in node.graph.intruders.values()),
            "discovery_server": self.server.server or "none (multicast)",
        }
        if ending:
            values["exit_code"], values["detail"] = ending
        return values

    def _publish(
        self, now: float, assessed: dict[str, Assessed], ending: tuple[int, str] | None = None
    ) -> None:
        """The array, packed by the byte (``etoc_msgs_schema.diagnostics``), published and
        recorded."""
        statuses: list[Status] = []
        not_ok = sum(1 for name, a in assessed.items() if a[0] and name != RUN_STATUS)
        counts = self.node.rec.bag.counts()
        for name, (level, words, about) in assessed.items():
            if about is None:
                values = self._run_values(ending, not_ok)
            else:
                values = self._agent_values(*about, now, counts)
            pairs = [(k, _text(v)) for k, v in values.items()]
            statuses.append((level, name, words, HARDWARE_ID, pairs))
        data = diagnostics_bytes(time.time_ns(), statuses)
        self.node.rec.publish(self._pub, DIAGNOSTICS_TOPIC, data)


def _live_view(node: SupervisorNode) -> LiveView | None:
    """launch.sh --live PORT: the run's topics served to Foxglove (``live_view.py``)."""
    port = int(node.run["live_port"])
    if not port:
        return None
    served = {CLOCK_TOPIC, TICK_TOPIC, STATUS_TOPIC, DIAGNOSTICS_TOPIC}
    for i in node.ids:
        served |= {state_topic(i), control_topic(i), trajectory_topic(i)}
    served |= set(plant_publishers(node.plan))  # external plants' sensor and command topics
    return LiveView(str(node.run["live_host"]), port, float(node.run["live_rate"]), served)


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
