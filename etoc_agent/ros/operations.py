"""What the supervisor adds for the people who operate a run: health on ``/diagnostics``
(``runtime/health.py``'s rules, at 1 Hz and at once when a level changes, recorded in
the bag), the watch on the discovery server, and what a start-up fault adds about
agents DDS never discovered (``discovery.py``).

Apart from the supervisor node because it is its own concern, paced by wall time in
both clock modes; it only reads what the node, its clock and its recorder know.
"""

from __future__ import annotations

import math
import re
import time
from typing import TYPE_CHECKING, Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import Header

from etoc_agent.ros.discovery import ServerWatch, server_address, unfound
from etoc_agent.runtime.health import (
    AgentFacts,
    HealthLog,
    HealthRules,
    agent_level,
    run_level,
)
from etoc_msgs_schema import DIAGNOSTICS_TOPIC, agent_topic_id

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
EVALUATE_S = 0.25  # the levels are looked at this often; a change is published at once
RUN_STATUS = "etoc/run"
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
        self._rejected: dict[int, tuple[int, float]] = {}  # agent -> (count, when it grew)
        self._levels: dict[str, int] = {}
        self._evaluated = -math.inf
        self._next_publish = 0.0  # monotonic: the first array at once
        lacks = clock.lacks  # the start-up fault: also the agents nobody ever discovered
        clock.lacks = lambda missing: (
            lacks(missing) + unfound(missing, set(node.get_node_names()), self.server.server)
        )

    def _lost_server(self, words: str) -> None:
        self.node.get_logger().warning(words)
        self.node.note(words)

    def tick(self, now: float) -> None:
        """From the watchdog (10 Hz): an array every PUBLISH_S on the dot (no drift), and
        one at once when a level changed (looked at every EVALUATE_S)."""
        self.server.check(now, self.node.clock.sim_now)
        due = now >= self._next_publish
        if not due and now - self._evaluated < EVALUATE_S:
            return
        self._evaluated = now
        statuses = self._statuses(now, None)
        if due or {s.name: s.level[0] for s in statuses} != self._levels:
            if due:  # on the dot, unless it fell a whole period behind
                late = now - self._next_publish >= PUBLISH_S
                self._next_publish = (now if late else self._next_publish) + PUBLISH_S
            self._publish(statuses)

    def finish(self, code: int, detail: str) -> dict[str, Any]:
        """The last array (the run's ending in it), and the result record's fields."""
        self._publish(self._statuses(time.monotonic(), (code, detail)))
        return {"health": self.log.record(), **self.server.record()}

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

    def _statuses(self, now: float, ending: tuple[int, str] | None) -> list[DiagnosticStatus]:
        node, clock, rules = self.node, self.node.clock, self.rules
        counts, plants = node.rec.bag.counts(), node.rec.plants.plants
        rejected = self._rejections(now)
        named = _named(ending[1]) if ending and ending[0] == 1 else set()
        restarts: dict[int, int] = {}
        for r in clock.restarts:
            restarts[r["agent"]] = restarts.get(r["agent"], 0) + 1
        out, levels = [], {}
        for i, a in clock.agents.items():
            plant = plants.get(i)
            sample_age = now - plant.heard_at if plant and plant.samples else None
            facts = AgentFacts(
                silent_s=now - a.last_heard,
                rejected_age_s=now - rejected[i][1] if i in rejected else None,
                lag_s=a.lag.last if not clock.lockstep and a.lag.count else None,
                sample_age_s=sample_age,
                sensor_timeout=plant.link.sensor_timeout if plant else None,
                named_in_fault=i in named,
                heard=a.last_heard > clock.started,
            )
            level, words = agent_level(facts, rules)
            levels[i] = level
            if a.state_tick < 0:
                age = None
            elif clock.lockstep:
                age = clock.sim_now - a.state_tick * clock.h  # simulated seconds
            else:
                age = now - a.state_heard  # wall seconds
            values = {
                "tick": max(a.acked_tick, -1),
                "broadcasts": counts.get(f"/etoc/agent_{i}/state", 0),
                "control_updates": counts.get(f"/etoc/agent_{i}/control", 0),
                "last_broadcast_age_s": age,
                "silent_s": facts.silent_s,
                "rejected": rejected.get(i, (0, 0.0))[0],
                "restarts": restarts.get(i, 0),
                "incarnation": a.incarnation,
            }
            if not clock.lockstep:
                values["lag_s"] = facts.lag_s
                values["lag_p99_s"] = a.lag.quantile(0.99) if a.lag.count else None
                values["skew_s"] = a.skew_estimator.estimate
            if plant is not None:
                values["sample_age_s"] = sample_age
            out.append(self._status(agent_status_name(i), level, words, values, clock.sim_now))
        out.append(self._run_status(levels, ending, now))
        return out

    def _run_status(
        self, levels: dict[int, int], ending: tuple[int, str] | None, now: float
    ) -> DiagnosticStatus:
        node, clock = self.node, self.node.clock
        concerns = []
        if node.graph.intruders:
            concerns.append(f"unexpected publishers on {sorted(node.graph.intruders)}")
        if not clock.lockstep and (overloaded := clock.overload.sentence()):
            concerns.append(overloaded)
        if self.server.lost_at is not None:
            concerns.append(f"discovery server {self.server.server} lost")
        starting = now - clock.started if clock.tick < 0 else None
        level, words = run_level(levels, ending, concerns, starting, self.rules)
        phase = "starting" if clock.tick < 0 else "stopping" if clock.stopping_since else "running"
        values = {
            "phase": "ended" if ending else phase,
            "tick": max(clock.tick, -1),
            "t": clock.sim_now,
            "clock_mode": node.clock_mode,
            "agents": len(levels),
            "agents_not_ok": sum(1 for lvl in levels.values() if lvl),
            "rejected": sum(s["count"] for s in node.rec.rejected.values()),
            "unexpected_publishers": sum(len(v) for v in node.graph.intruders.values()),
            "discovery_server": self.server.server or "none (multicast)",
        }
        if ending:
            values["exit_code"], values["detail"] = ending
        return self._status(RUN_STATUS, level, words, values, clock.sim_now)

    def _status(
        self, name: str, level: int, words: str, values: dict[str, Any], t: float
    ) -> DiagnosticStatus:
        self.log.note(name, level, t, words)
        status = DiagnosticStatus(name=name, message=words, hardware_id="etoc")
        status.level = bytes([level])
        status.values = [KeyValue(key=k, value=_text(v)) for k, v in values.items()]
        return status

    def _publish(self, statuses: list[DiagnosticStatus]) -> None:
        self._levels = {s.name: s.level[0] for s in statuses}
        wall = time.time()
        stamp = Time(sec=int(wall), nanosec=int((wall % 1) * 1e9))
        msg = DiagnosticArray(header=Header(stamp=stamp), status=statuses)
        self.node.rec.publish(self._pub, DIAGNOSTICS_TOPIC, msg)


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
