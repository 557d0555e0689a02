"""The run records, typed: what a bag says about its run beside the messages.

An etoc bag carries two MCAP metadata records, ``etoc.run`` (what was started:
:class:`RunRecord`) and ``etoc.result`` (how it ended: :class:`ResultRecord`, with one
:class:`Link` per edge of the graph), and a ``metadata.yaml`` (:func:`bag_info`) that
rosbag2 tools read instead of the MCAP. The supervisor, ``etoc recover``, the readers
and the reports all build or read them here, so each field has one spelling.
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict

import yaml

from etoc_agent.atomic import write_atomic
from etoc_plant_sim.external import residual_suspect
from etoc_plant_sim.plan import RunPlan

__all__ = [
    "BAG_VERSION",
    "RESULT_METADATA",
    "RUN_METADATA",
    "Link",
    "LinkTotals",
    "QosDict",
    "ResultRecord",
    "RunEnding",
    "RunRecord",
    "TopicCount",
    "bag_info",
    "custom_data",
    "cut_short_result",
    "link_report",
    "link_totals",
    "render_bag_info",
    "run_record",
    "suspicions",
    "write_bag_info",
]

RUN_METADATA = "etoc.run"
RESULT_METADATA = "etoc.result"
BAG_VERSION = 9  # rosbag2's metadata.yaml version for Jazzy
METADATA_YAML = "metadata.yaml"

QosDict = dict[str, Any]


class RunRecord(TypedDict, total=False):
    """``etoc.run``: written when the bag opens, before any tick."""

    scenario: str
    scenario_file: str
    clock_mode: str
    h: float
    duration: float
    n_ticks: int
    agent_ids: list[int]
    y_star: float
    agent_timeout: float
    real_time_factor: float
    fault: str | None
    modes: dict[str, str]


def run_record(
    plan: RunPlan,
    scenario_file: str,
    clock_mode: str,
    agent_timeout: float,
    rtf: float,
    fault: str | None,
) -> RunRecord:
    """``etoc.run`` of a resolved plan and the run's settings (the supervisor writes it)."""
    p = plan.params
    return {
        "scenario": plan.scenario,
        "scenario_file": scenario_file,
        "clock_mode": clock_mode,
        "h": p.h,
        "duration": p.duration,
        "n_ticks": p.n_ticks,
        "agent_ids": plan.ids,
        "y_star": plan.y_star,
        "agent_timeout": agent_timeout,
        "real_time_factor": rtf,
        "fault": fault,
        "modes": {"communication": p.comm_mode, "control": p.control_mode},
    }


class Link(TypedDict):
    """Broadcasts on the link ``from -> to``: sent by the sender, accounted by the receiver."""

    sent: int
    received: int | None
    gaps: int | None
    invalid: int | None
    injected_drops: int
    accounted: bool
    missing: list[list[int]] | None  # [first, last] runs of sequence numbers never taken in
    missing_sent: bool | None  # the sender's count shows every missing one sent


class ResultRecord(TypedDict, total=False):
    """``etoc.result``: written when the run ends (or by ``etoc recover`` when it did not).

    The supervisor's record (:meth:`RunEnding.record`) has every key but ``recovered``;
    ``lag_seconds``, ``clock_skew_seconds``, ``realtime``, ``restarts``, ``overload`` and
    ``overloaded`` only in realtime. ``etoc recover``'s (:func:`cut_short_result`) has the
    first five, the three tables and ``recovered``.
    """

    ended: str  # "normal" | "suspect" | "fault" | "interrupted" | "cut short"
    exit_code: int | None
    detail: str
    ticks_completed: int
    t_final: float
    wall_seconds: float  # from the start of ticking (or of the supervisor) to the end
    startup_seconds: float  # supervisor start to every agent ready
    ready_unix_time: float | None
    supervisor_cpu_s_ticking: float  # the supervisor's CPU from the first tick to the end
    supervisor_rss_mib: dict[str, float | None]  # "running" (at the start), "end"
    links: list[dict[str, Any]]
    invalid_messages: dict[str, int]
    gaps_seen_by_recorder: dict[str, int]  # per state topic, gaps the recorder saw
    unexpected_publishers: dict[str, list[str]]
    fault: str | None  # the injected fault, described
    authenticated: bool  # every message tagged and checked (absent: recorded before that)
    rejected_messages: dict[str, dict[str, Any]]  # per topic: count, stored, reasons, publishers
    recovered: dict[str, Any]
    # Realtime only (older bags lack them): per agent {p50, p99, max, min, mean, count} of
    # each tick's lag on the agent's own clock and of the skew estimate after each batch,
    # and the run's {p50, p99, max} over every agent (etoc_agent/runtime/lag.py).
    lag_seconds: dict[str, dict[str, float]]
    clock_skew_seconds: dict[str, dict[str, float]]
    realtime: dict[str, dict[str, float] | None]
    restarts: list[dict[str, Any]]  # realtime, launch.sh --respawn: one per agent restart
    # Realtime: the agent processes that fell more than OVERLOAD_LAG_S behind their due
    # times (runtime/overload.py), and the sentence naming them (None: none did).
    overload: list[dict[str, Any]]
    overloaded: str | None
    # Per agent with an external plant (runtime/plant_watch.py; absent: internal only).
    plants: dict[str, dict[str, Any]]
    # Under a discovery server (ros/discovery.py): its address, and the simulated time it
    # was lost at (None: it lasted); absent with multicast discovery.
    discovery: dict[str, Any]
    # /diagnostics (runtime/health.py): per status name, its worst level and when it began.
    health: dict[str, dict[str, Any]]
    diagnostics_cpu_s: float  # the supervisor's thread CPU for /diagnostics, all the run
    # launch.sh --live (ros/live_view.py): where it was served, messages sent and held back.
    live_view: dict[str, Any]


@dataclass(frozen=True)
class RunEnding:
    """What the supervisor knows when a run ends, plain values (the node fills it in);
    :meth:`record` is the ``etoc.result`` it writes."""

    code: int
    detail: str
    interrupted: bool
    ticks_completed: int
    t_final: float
    wall_seconds: float
    startup_seconds: float
    ready_unix_time: float | None
    cpu_s_ticking: float
    rss_mib_running: float | None
    rss_mib_end: float
    in_neighbours: Mapping[int, tuple[int, ...]]
    sent: Mapping[int, int]  # per agent, its latest broadcast sequence number
    finals: Mapping[int, Mapping[int, Mapping[str, int]] | None]  # FINAL link counters
    invalid_messages: Mapping[str, int]
    gaps_seen_by_recorder: Mapping[str, int]
    unexpected_publishers: Mapping[str, list[str]]
    fault: str | None
    # Realtime only: the bounded lag and skew figures (runtime/watch.realtime_figures),
    # and one record per agent restart (launch.sh --respawn).
    realtime: Mapping[str, Any] | None = None
    restarts: list[dict[str, Any]] | None = None
    authenticated: bool = False
    rejected_messages: Mapping[str, dict[str, Any]] = field(default_factory=dict)
    # The exit status of a completed run that is not clean (the runtime's EXIT_SUSPECT).
    suspect_code: int = 3
    plants: Mapping[str, dict[str, Any]] = field(default_factory=dict)
    # Operating the run (ros/operations.py): discovery, health, the live view, as above.
    operations: Mapping[str, Any] = field(default_factory=dict)

    def record(self) -> ResultRecord:
        """The record; a completed run with :func:`suspicions` is "suspect", not "normal"."""
        ended = "normal" if self.code == 0 else "interrupted" if self.interrupted else "fault"
        result: ResultRecord = {
            "ended": ended,
            "exit_code": self.code,
            "detail": self.detail,
            "ticks_completed": self.ticks_completed,
            "t_final": self.t_final,
            "wall_seconds": self.wall_seconds,
            "startup_seconds": self.startup_seconds,
            "ready_unix_time": self.ready_unix_time,
            "supervisor_cpu_s_ticking": self.cpu_s_ticking,
            "supervisor_rss_mib": {"running": self.rss_mib_running, "end": self.rss_mib_end},
            "links": link_report(self.in_neighbours, self.sent, self.finals),
            "invalid_messages": dict(self.invalid_messages),
            "gaps_seen_by_recorder": dict(self.gaps_seen_by_recorder),
            "unexpected_publishers": dict(self.unexpected_publishers),
            "fault": self.fault,
            "authenticated": self.authenticated,
            "rejected_messages": {k: dict(v) for k, v in self.rejected_messages.items()},
        }
        if self.plants:
            result["plants"] = dict(self.plants)
        result.update(self.operations)  # type: ignore[typeddict-item]
        if self.realtime is not None:
            result.update(self.realtime)  # type: ignore[typeddict-item]
            result["restarts"] = list(self.restarts or [])
        doubts = suspicions(result)
        if self.code == 0 and doubts:
            result["ended"], result["exit_code"] = "suspect", self.suspect_code
            result["detail"] = f"{self.detail}, but not clean: " + "; ".join(doubts)
        if result.get("overloaded") and result["ended"] != "normal":
            # What went wrong may be the load, not the data: say so first.
            result["detail"] = f"{result['overloaded']}; {result['detail']}"
        return result


@dataclass(frozen=True)
class LinkTotals:
    """What the link table adds up to; ``accounted`` is None without links."""

    accounted: bool | None
    injected_drops: int
    gaps: int
    invalid_messages: int


def link_report(
    in_neighbours: Mapping[int, tuple[int, ...]],
    sent: Mapping[int, int],
    finals: Mapping[int, Mapping[int, Mapping[str, int]] | None],
) -> list[dict[str, Any]]:
    """Per link ``j -> i``: broadcasts sent by j and what i accounted for in its FINAL
    report (``finals[i][j]``: received, gaps, invalid, injected)."""
    links = []
    for i, senders in sorted(in_neighbours.items()):
        final = finals.get(i) or {}
        for j in senders:
            got = final.get(j, {})
            received = got.get("received")
            injected = got.get("injected", 0)
            missing = [list(r) for r in got.get("missing") or []]
            last_seq, sent_j = got.get("last_seq"), sent.get(j, 0)
            if last_seq is not None and last_seq < sent_j:  # never arrived before FINAL
                missing.append([last_seq + 1, sent_j])
            links.append(
                {
                    "from": j,
                    "to": i,
                    "sent": sent.get(j, 0),
                    "received": received,
                    "gaps": got.get("gaps"),
                    "invalid": got.get("invalid"),
                    "injected_drops": injected,
                    "accounted": received is not None
                    and received + injected == sent.get(j, 0)
                    and got.get("gaps") == 0,
                    # Sequence numbers the receiver never took in, [first, last] runs (gaps
                    # it saw, and the tail after its newest), and whether the sender's count
                    # shows them sent; None from a receiver that sent no FINAL.
                    "missing": missing if final else None,
                    "missing_sent": all(r[1] <= sent_j for r in missing) if final else None,
                }
            )
    return links


def suspicions(result: Mapping[str, Any]) -> list[str]:
    """Why a completed run is not clean, one phrase each; empty for a clean run.

    Rejected (unauthenticated) or invalid messages, an unexpected publisher, a link whose
    broadcasts are not all accounted for (received, or dropped by an injected fault), or an
    agent that restarted without its checkpoint (its generator state was reset, so what
    the team computed since is not what the run would have computed).
    """
    found = []
    for r in result.get("restarts") or []:
        if "checkpoint_tick" in r and r["checkpoint_tick"] is None:  # READY said: none
            found.append(
                f"agent {r['agent']} restarted without a checkpoint "
                f"(incarnation {r['incarnation']}, from its initial state)"
            )
    for topic, seen in sorted((result.get("rejected_messages") or {}).items()):
        reasons = ", ".join(f"{why} x{n}" for why, n in seen.get("reasons", {}).items())
        who = seen.get("publishers") or []
        count = seen.get("count", 0)
        kept = seen.get("stored", count)  # bags before the store was bounded kept all
        stored = "" if kept == count else f"; {kept} stored, {count - kept} not stored"
        found.append(f"{count} rejected on {topic} ({reasons}{stored}; publishers {who})")
    for topic, n in sorted((result.get("invalid_messages") or {}).items()):
        found.append(f"{n} invalid on {topic}")
    for link in result.get("links") or []:
        if link.get("invalid"):
            found.append(
                f"link {link['from']} -> {link['to']}: {link['invalid']} dropped as invalid"
            )
        elif link.get("accounted") is False:
            found.append(f"link {link['from']} -> {link['to']}: not accounted{_missing(link)}")
    for topic, names in sorted((result.get("unexpected_publishers") or {}).items()):
        found.append(f"unexpected publisher(s) {names} on {topic}")
    for agent, plant in sorted((result.get("plants") or {}).items(), key=lambda kv: int(kv[0])):
        r = plant.get("residual") or {}
        if r.get("over_bound") and residual_suspect(r["over_bound"], r.get("samples") or 0):
            found.append(
                f"agent {agent}'s plant: {r['over_bound']} of {r.get('samples')} samples beyond "
                f"the residual bound {r.get('bound'):g} (max {r.get('max'):.3g})"
            )
    return found


def _missing(link: Mapping[str, Any]) -> str:
    """What an unaccounted link lacks: the sequence numbers, and whether they were sent."""
    if link.get("missing") is None:
        return f" (agent {link['to']} sent no FINAL)" if "missing" in link else ""
    runs = link["missing"]
    if not runs:
        return f" ({link.get('received')} received of {link.get('sent')} sent, none skipped)"
    seqs = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:4])
    more = f" and {len(runs) - 4} more runs" if len(runs) > 4 else ""
    n = sum(b - a + 1 for a, b in runs)
    whose = f"agent {link['from']}'s count ({link.get('sent')} sent)"
    sent = "shows them sent" if link.get("missing_sent") else "does not show them all sent"
    return f": {n} broadcast(s) missing, seq {seqs}{more}; {whose} {sent}"


def link_totals(result: Mapping[str, Any] | None) -> LinkTotals:
    """The totals of a result record's links, with the messages the recorder dropped."""
    result = result or {}
    links = result.get("links") or []
    return LinkTotals(
        accounted=all(link.get("accounted") for link in links) if links else None,
        injected_drops=sum(link.get("injected_drops") or 0 for link in links),
        gaps=sum(link.get("gaps") or 0 for link in links),
        invalid_messages=sum((result.get("invalid_messages") or {}).values())
        + sum(link.get("invalid") or 0 for link in links),
    )


def cut_short_result(tick: int, t: float, recovered: dict[str, Any]) -> ResultRecord:
    """The result record ``etoc recover`` writes for a run that left none."""
    return {
        "ended": "cut short",
        "exit_code": None,
        "detail": f"cut short at tick {tick}, t = {t:g} s (no result record; recovered)",
        "ticks_completed": tick,
        "t_final": t,
        "links": [],
        "invalid_messages": {},
        "unexpected_publishers": {},
        "recovered": recovered,
    }


def custom_data(run: Mapping[str, Any] | None, result: Mapping[str, Any] | None) -> dict[str, str]:
    """``metadata.yaml``'s ``custom_data``: the run's scenario, clock and ending."""
    data = {}
    if run:
        data["etoc.scenario"] = str(run.get("scenario_file", ""))
        data["etoc.clock_mode"] = str(run.get("clock_mode", ""))
    if result:
        data["etoc.ended"] = str(result.get("ended", ""))
    return data


@dataclass(frozen=True)
class TopicCount:
    """One topic of ``metadata.yaml`` with the messages the MCAP holds on it."""

    topic: str
    type_name: str
    qos: list[QosDict]
    type_hash: str
    count: int


def bag_info(
    mcap_name: str,
    topics: Iterable[TopicCount],
    start_ns: int,
    end_ns: int,
    custom: Mapping[str, str],
) -> dict[str, Any]:
    """``metadata.yaml`` of a one-file bag, as rosbag2 (Jazzy) writes it."""
    topics = list(topics)
    duration = max(0, end_ns - start_ns) if start_ns else 0
    total = sum(t.count for t in topics)
    info = {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": [mcap_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.topic,
                    "type": t.type_name,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": t.qos,
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": mcap_name,
                "starting_time": {"nanoseconds_since_epoch": start_ns},
                "duration": {"nanoseconds": duration},
                "message_count": total,
            }
        ],
        "custom_data": dict(custom),
        "ros_distro": "jazzy",
    }
    return {"rosbag2_bagfile_information": info}


_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml: 4x faster (27 ms, 25 topics)


def write_bag_info(directory: Path, info: dict[str, Any]) -> None:
    """Replace ``metadata.yaml`` atomically (temp file, rename). Not fsynced: a killed
    process cannot tear a rename, and after a power loss ``etoc recover`` writes it anew."""
    write_atomic(directory / METADATA_YAML, render_bag_info(info))


_SLOT = "ETOCSLOT{}X"  # a plain YAML scalar, dumped unquoted like the integer it stands for
_SLOT_RE = re.compile(r"ETOCSLOT(\d+)X")
_template: list[Any] = [None, None, None]  # key, pieces, what keeps the key's ids alive


def render_bag_info(info: dict[str, Any]) -> str:
    """``metadata.yaml``'s text: what ``yaml.dump`` gives, from a template while only the
    counts and times change. The recorder rewrites it every sync, and dumping 5 topics
    per agent through PyYAML's representer was half the supervisor's CPU at N = 64
    (py-spy); the template is filled by a join instead."""
    body = info["rosbag2_bagfile_information"]
    topics = body["topics_with_message_count"]
    qos = [t["topic_metadata"]["offered_qos_profiles"] for t in topics]
    key = (
        tuple(
            (m["name"], m["type"], m["type_description_hash"], id(q))
            for t, q in zip(topics, qos, strict=True)
            for m in (t["topic_metadata"],)
        ),
        json.dumps({k: v for k, v in body.items() if k not in _NUMERIC}, default=str),
        tuple(f["path"] for f in body["files"]),
    )
    values = _numbers(body)
    if _template[0] != key:
        slotted = copy.deepcopy(info)
        _numbers(slotted["rosbag2_bagfile_information"], slots=True)
        text = yaml.dump(slotted, Dumper=_DUMPER, sort_keys=False)
        pieces = _SLOT_RE.split(text)  # text, slot index, text, ...
        _template[:] = [key, pieces, qos]
    pieces = _template[1]
    out = pieces[:]
    for k in range(1, len(out), 2):
        out[k] = str(values[int(out[k])])
    return "".join(out)


_NUMERIC = ("duration", "starting_time", "message_count", "topics_with_message_count", "files")


def _numbers(body: dict[str, Any], slots: bool = False) -> list[int]:
    """The integers of ``body`` that change between syncs, in a fixed order; with
    ``slots``, each is replaced in place by its slot name."""
    places: list[tuple[dict[str, Any], str]] = [
        (body["duration"], "nanoseconds"),
        (body["starting_time"], "nanoseconds_since_epoch"),
        (body, "message_count"),
    ]
    places += [(t, "message_count") for t in body["topics_with_message_count"]]
    for f in body["files"]:
        places += [(f["starting_time"], "nanoseconds_since_epoch"), (f["duration"], "nanoseconds")]
        places.append((f, "message_count"))
    values = [d[k] for d, k in places]
    if slots:
        for n, (d, k) in enumerate(places):
            d[k] = _SLOT.format(n)
    return values
