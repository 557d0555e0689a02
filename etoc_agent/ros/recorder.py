"""The supervisor's recorder: what it publishes and subscribes to, each message checked
before it goes into the bag, and those that fail recorded apart on the rejected channel.

Kept out of ``supervisor_node.py`` so that the node holds only the run's course; the bag
and the checks of what goes into it live here, with the channel list the bag is made from.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from etoc_msgs.msg import (
    Ack,
    ControlUpdate,
    Plan,
    Rejected,
    StateBroadcast,
    Telemetry,
    Tick,
    Trajectory,
)
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from etoc_agent.records.model import RUN_METADATA
from etoc_agent.records.writer import BagWriter, LiveSink
from etoc_agent.ros.auth import Auth, serialized, type_name
from etoc_agent.ros.convert import time_msg
from etoc_agent.ros.qos import (
    ACK_QOS,
    COMMAND_QOS,
    EVENT_QOS,
    READER_QOS,
    RECORDER_SENSOR_QOS,
    STATE_QOS,
    qos_dict,
)
from etoc_agent.runtime.inbox import Inbox
from etoc_agent.runtime.plant_watch import PlantWatch
from etoc_agent.runtime.supervision import RunClock
from etoc_agent.runtime.tags import SUPERVISOR_ID
from etoc_msgs_schema import (
    CLOCK_TOPIC,
    DIAGNOSTICS_TOPIC,
    PLAN_TOPIC,
    REJECTED_TOPIC,
    TICK_TOPIC,
    ack_topic,
    agent_topic_id,
    cdr,
    control_topic,
    state_topic,
    telemetry_topic,
    trajectory_topic,
)
from etoc_msgs_schema.trajectory import read_batch
from etoc_plant_sim.external import NOT_MINE, state_from_joints
from etoc_plant_sim.plan import RunPlan

__all__ = ["Recorder", "type_name"]

# Distinct rejection reasons kept per topic; the rest are counted as "other".
MAX_REASONS = 16
REJECTED_STORED = 200  # per topic: what /etoc/rejected holds of a flood (the rest counted)

Handler = Callable[[Any], None]
Check = Callable[[Any], str | None]  # the reason a message is rejected, or None


class Recorder:
    """Channels, publishers and checked subscriptions of ``node``; the bag once opened.

    ``live()`` false (the run has ended): messages are still recorded, not handed on."""

    def __init__(
        self, node: Node, auth: Auth, ids: list[int], run_id: str, live: Callable[[], bool]
    ) -> None:
        self.node, self.auth, self.ids, self.run_id, self.live = node, auth, ids, run_id, live
        self.rejected: dict[str, dict] = {}  # topic -> count, stored, reasons, publishers
        self._asked: dict[str, tuple[float, list[str]]] = {}  # topic -> (when, publishers)
        self.invalid: dict[str, int] = {}
        self.channels: list[tuple[str, str, QoSProfile]] = []  # for the bag, once it exists
        # The supervisor validates what it records with the same checks as the agents.
        self.checks = Inbox(tuple(ids), keep_values=False)
        self.bag: BagWriter  # opened last (:meth:`open`): bad input leaves nothing behind
        self.plants = PlantWatch(())  # the external plants, once the plan names them

    def open(self, bag_dir: str, run_metadata: dict[str, Any], live: LiveSink | None) -> None:
        """The bag, with every channel made so far and the run's record; ``live`` (the
        live view) gets every channel and message too."""
        self.bag = BagWriter(Path(bag_dir), live=live)
        for topic, name, qos in self.channels:
            self.bag.add_channel(topic, name, [qos_dict(qos)])
        self.bag.add_metadata(RUN_METADATA, run_metadata)

    # -- publishing ----------------------------------------------------------------------
    def publisher(self, cls: type, topic: str, qos: QoSProfile) -> Publisher:
        self.channels.append((topic, type_name(cls), qos))
        return self.node.create_publisher(cls, topic, qos)

    def publish(self, pub: Publisher, topic: str, msg: object) -> None:
        if topic in (CLOCK_TOPIC, DIAGNOSTICS_TOPIC):  # ROS's own topics, for tools: untagged
            data = msg if isinstance(msg, bytes) else serialized(msg)
        else:
            data = self.auth.seal(SUPERVISOR_ID, topic, msg, self.ids)
        pub.publish(data)
        self.bag.write(topic, data)

    # -- recording -----------------------------------------------------------------------
    def record_raw(
        self,
        cls: type,
        topic: str,
        handler: Handler | None,
        qos: QoSProfile = EVENT_QOS,
        validate: Check | None = None,
        decode: Callable[[bytes], Any] | None = None,
    ) -> Any:
        """Subscribe to an agent's topic: checked bytes to the bag, then to ``handler``.
        ``qos`` is the writers' (the bag's offered QoS); the reader keeps all (qos.py).
        ``decode``: what the handler gets of the bytes (default: the whole message)."""
        self.channels.append((topic, type_name(cls), qos))
        # The raw bytes go to the bag as they are; the handler gets them decoded by the
        # schema-generated CDR decoder, several times cheaper than rclpy's (bench/).
        decode = decode or cdr.decoder(type_name(cls))

        parsed = agent_topic_id(topic)
        assert parsed is not None, topic  # only agents' topics are recorded raw
        sender = parsed[0]
        # With keys, a good tag says the bytes are the sender's own serialisation: a message
        # that no handler and no check reads is stored undecoded. The control updates of the
        # paper's example (nearly one a tick per agent) took 17 % of the supervisor's
        # samples in their decoding (py-spy, lockstep). Without keys, decoding is the only
        # check that the bytes are a message at all.
        decoded = handler is not None or validate is not None or not self.auth.on

        def receive(data: bytes) -> None:
            # The tag before decoding: a flood's forged messages cost a tag each.
            why = self.auth.check_raw(topic, data, sender)
            if why is not None:
                self.reject(topic, type_name(cls), why, data)
                return
            if not decoded:
                self.bag.write(topic, data)
                return
            try:
                msg = decode(data)
            except ValueError as exc:  # recorded apart, like a bad tag: it stops nothing
                self.reject(topic, type_name(cls), f"malformed: {exc}", data)
                return
            if validate is not None:
                why = validate(msg)
            if why is not None:
                self.reject(topic, type_name(cls), why, data)
                return
            self.bag.write(topic, data)
            if handler is not None and self.live():
                handler(msg)

        return self.node.create_subscription(cls, topic, receive, READER_QOS, raw=True)

    def record_agents(
        self,
        on_state: Callable[[int, Any], None],
        on_telemetry: Callable[[int, Any], None],
        on_trajectory: Callable[[int, Any], None],
        record_acks: bool,
    ) -> list[Any]:
        """Every agent's topics, recorded; the handlers get (agent id, message) for what passes.
        Returns the trajectory subscriptions: the start waits for them to match."""
        batch_subs = []
        # Not the per-tick acknowledgements, unless asked: only each agent's out-neighbours
        # need them, and what they say (tick, sequence number) is in every trajectory row.
        for i in self.ids:
            if record_acks:
                self.record_raw(Ack, ack_topic(i), None, ACK_QOS)
            check = self.state_check(i)
            self.record_raw(StateBroadcast, state_topic(i), partial(on_state, i), STATE_QOS, check)
            self.record_raw(ControlUpdate, control_topic(i), None, STATE_QOS)
            topic = telemetry_topic(i)
            self.record_raw(Telemetry, topic, self._named(i, topic, partial(on_telemetry, i)))
            topic = trajectory_topic(i)
            handler = self._named(i, topic, partial(on_trajectory, i))
            # Only the clock, liveness and plant columns, as numpy views (trajectory.py).
            batch_subs.append(self.record_raw(Trajectory, topic, handler, decode=read_batch))
        if self.auth.on:  # forged plans and ticks are recorded too (ours are checked, skipped)
            self.watch_own(Plan, PLAN_TOPIC)
            self.watch_own(Tick, TICK_TOPIC)
        # Also without keys: malformed bytes on an agent's topic are rejected too.
        self.channels.append((REJECTED_TOPIC, type_name(Rejected), EVENT_QOS))
        return batch_subs

    def record_plants(self, plan: RunPlan) -> PlantWatch:
        """Every external plant's sensor and command topic, checked as its agent checks
        them (the JointState mapping; a command holds one finite input). A sensor topic
        that several agents read (one /joint_states) is one channel, checked for each.
        Returns the watch on them (``plants``) that the recording and the batches feed."""
        watch = self.plants = PlantWatch((a.id, a.link) for a in plan.agents)
        orders = {a.id: len(a.x0) for a in plan.agents}
        readers: dict[str, list[int]] = {}
        for i, p in watch.plants.items():
            readers.setdefault(p.link.state_topic, []).append(i)
        for topic, agents in readers.items():
            self._record_sensor(topic, agents, watch, orders)
        for i, p in watch.plants.items():
            self._record_commands(p.link.command_topic, i, watch)
        return watch

    def _record_checked(
        self, cls: type, topic: str, qos: QoSProfile, accept: Callable[[Any, bytes], None]
    ) -> None:
        """A plant topic (standard messages, no tags): a channel of the bag, and each
        message decoded and handed to ``accept``, or recorded apart when malformed."""
        name = type_name(cls)
        self.channels.append((topic, name, qos))
        decode = cdr.decoder(name)

        def receive(data: bytes) -> None:
            try:
                msg = decode(data)
            except ValueError as exc:
                self.reject(topic, name, f"malformed: {exc}", data)
                return
            accept(msg, data)

        self.node.create_subscription(cls, topic, receive, qos, raw=True)

    def _record_sensor(
        self, topic: str, agents: list[int], watch: PlantWatch, orders: dict[int, int]
    ) -> None:
        name = type_name(JointState)

        def accept(msg: Any, data: bytes) -> None:
            mine = []
            for i in agents:
                link = watch.plants[i].link
                _, why = state_from_joints(
                    msg.name, msg.position, msg.velocity, link.joints, orders[i]
                )
                if why is not None and not why.startswith(NOT_MINE):
                    self.reject(topic, name, f"agent {i}'s plant: {why}", data)
                    return
                if why is None:
                    mine.append(i)
            if not mine:  # none of the readers' joints: nobody's sample
                self.reject(topic, name, f"{NOT_MINE} of agents {agents}", data)
                return
            now = time.monotonic()
            self.bag.write(topic, data)
            for i in mine:
                watch.on_sample(i, now)

        self._record_checked(JointState, topic, RECORDER_SENSOR_QOS, accept)

    def _record_commands(self, topic: str, agent_id: int, watch: PlantWatch) -> None:
        name = type_name(Float64MultiArray)

        def accept(msg: Any, data: bytes) -> None:
            if len(msg.data) != 1 or not all(map(math.isfinite, msg.data)):
                self.reject(topic, name, f"not one finite input: {list(msg.data)[:4]}", data)
                return
            self.bag.write(topic, data)
            watch.on_command(agent_id)

        self._record_checked(Float64MultiArray, topic, COMMAND_QOS, accept)

    def _named(self, agent_id: int, topic: str, handler: Handler) -> Handler:
        """A report or batch that names another agent than its topic's: dropped, named.
        A batch's plant columns go to the plant watch."""

        def handle(msg: Any) -> None:
            if msg.agent_id != agent_id:
                self.invalid_message(topic, f"agent id {msg.agent_id}")
                return
            if topic.endswith("/trajectory"):
                self.plants.on_batch(agent_id, msg)
            handler(msg)

        return handle

    def watch_own(self, cls: type, topic: str) -> None:
        """Plan and tick: ours come back and are skipped; any other is recorded apart."""
        decode = cdr.decoder(type_name(cls))

        def receive(data: bytes) -> None:
            why = self.auth.check_raw(topic, data, SUPERVISOR_ID, receiver=self.ids[0])
            if why is None and cls is Plan:
                try:
                    run_id = decode(data).run_id
                except ValueError as exc:
                    run_id, why = self.run_id, f"malformed: {exc}"
                if run_id != self.run_id:
                    why = f"run id {run_id!r}: not this run's"
            if why is not None:
                self.reject(topic, type_name(cls), why, data)

        self.node.create_subscription(cls, topic, receive, READER_QOS, raw=True)

    def state_check(self, agent_id: int) -> Check:
        """The agents' own checks of a broadcast (id, order, finite): a replayed genuine
        broadcast passes its tag but not these, and is recorded apart too."""

        def check(msg: StateBroadcast) -> str | None:
            return self.checks.offer(
                agent_id, msg.agent_id, msg.seq, msg.tick, msg.z, msg.v, msg.incarnation
            )

        return check

    def reject(self, topic: str, type_name: str, why: str, data: bytes) -> None:
        """Count a message that failed its check, and store the first ``REJECTED_STORED``
        of its topic on their own channel with the topic's publishers (a flood is counted,
        not stored: ``stored`` against ``count``)."""
        seen = self.rejected.setdefault(
            topic, {"count": 0, "stored": 0, "reasons": {}, "publishers": []}
        )
        seen["count"] += 1
        # Bounded: a flood of distinct reasons (malformed bytes each their own) is counted.
        key = why if why in seen["reasons"] or len(seen["reasons"]) < MAX_REASONS else "other"
        seen["reasons"][key] = seen["reasons"].get(key, 0) + 1
        publishers = self._publishers(topic)
        seen["publishers"] = sorted(set(seen["publishers"]) | set(publishers))
        if seen["count"] & (seen["count"] - 1) == 0:  # 1st, 2nd, 4th, ...: named, not a flood
            self.node.get_logger().warning(
                f"rejected message {seen['count']} on {topic}: {why}; publishers: {publishers}"
            )
        if seen["stored"] >= REJECTED_STORED:
            return
        seen["stored"] += 1
        rejected = Rejected(
            stamp=time_msg(time.time()),
            topic=topic,
            type_name=type_name,
            reason=why,
            publishers="; ".join(publishers),
            data=data,
        )
        self.bag.write(REJECTED_TOPIC, serialized(rejected))

    def _publishers(self, topic: str) -> list[str]:
        """The topic's publishers (name and GID), asked of the graph at most once a second:
        the query costs more than the tag check a forged message fails."""
        now = time.monotonic()
        asked = self._asked.get(topic)
        if asked is None or now - asked[0] >= 1.0:
            names = [
                f"{p.node_namespace.rstrip('/')}/{p.node_name} gid={bytes(p.endpoint_gid).hex()}"
                for p in self.node.get_publishers_info_by_topic(topic)
            ]
            asked = self._asked[topic] = (now, names)
        return asked[1]

    def invalid_message(self, topic: str, why: str) -> None:
        """A message that passed its tag but says the wrong sender: counted and named."""
        self.invalid[topic] = self.invalid.get(topic, 0) + 1
        self.node.get_logger().warning(f"dropped an invalid message on {topic}: {why}")

    def sent(self, clock: RunClock) -> dict[int, int]:
        """Broadcasts per agent. A respawned agent's sequence numbers count on from its
        checkpoint's: what it sent is what the recorder took in from it (every incarnation)."""
        sent = {i: a.latest_seq for i, a in clock.agents.items()}
        for i in {r["agent"] for r in clock.restarts}:
            link = self.checks.links[i]
            sent[i] = link.received + link.gaps
        return sent

    def ending(self) -> dict[str, Any]:
        """The :class:`~etoc_agent.records.model.RunEnding` fields about what was recorded."""
        return {
            "invalid_messages": self.invalid,
            "gaps_seen_by_recorder": {
                state_topic(j): c.gaps for j, c in self.checks.links.items() if c.gaps
            },
            "authenticated": self.auth.on,
            "rejected_messages": self.rejected,
            "plants": self.plants.figures(),
        }
