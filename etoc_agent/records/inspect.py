"""What ``etoc inspect`` says of a bag: the simulate summary, how the run ended, traffic."""

from __future__ import annotations

from typing import Any

from etoc_agent.records.model import link_totals, suspicions
from etoc_agent.records.plants import plant_summary
from etoc_agent.records.reader import Recording
from etoc_msgs_schema import agent_topic_id
from etoc_plant_sim.summary import agent_summary, event_rate, min_interval, run_summary

__all__ = ["inspect_summary", "realtime_line", "restart_lines", "traffic"]


def inspect_summary(rec: Recording) -> dict[str, Any]:
    """The ``etoc simulate --json`` shape for a recorded run, plus what only a bag knows."""
    h = float(rec.run["h"])
    states, controls, telemetry = (rec.per_agent(k) for k in ("state", "control", "telemetry"))
    agents = []
    last_tick = 0
    comm_ticks: dict[int, list[int]] = {}
    ctrl_ticks: dict[int, list[int]] = {}
    for i in rec.run["agent_ids"]:
        reports = [m for m in telemetry.get(i, []) if m.tick >= 0]
        final = max(reports, key=lambda m: m.tick) if reports else None
        if final is not None:
            last_tick = max(last_tick, final.tick + 1)
        comm = [m.tick for m in states.get(i, [])]
        ctrl = [m.tick for m in controls.get(i, [])]
        comm_ticks[i], ctrl_ticks[i] = comm, ctrl
        agents.append(
            agent_summary(
                i,
                len(comm),
                len(ctrl),
                final.y if final else None,
                final.z if final else None,
                min_interval(comm, h),
                min_interval(ctrl, h),
            )
        )
    result = rec.result or {}
    totals = link_totals(result)
    ticks = rec.tick_reports()  # one READY per agent: a slow start repeats it (a CI flake)
    sums = [
        sum(m.v for reports in ticks.values() for m in reports if m.tick == tick)
        for tick in (-1, last_tick - 1)
    ]
    summary = run_summary(rec.run["scenario"], float(rec.run["y_star"]), last_tick * h, agents)
    plants = plant_summary(rec)
    for agent in summary["agents"]:
        agent["plant"] = plants[agent["id"]]
    return {
        **summary,
        "topics": {topic: len(msgs) for topic, msgs in sorted(rec.messages.items())},
        "clock_mode": rec.run["clock_mode"],
        "ended_normally": rec.ended_normally,
        "ended": result.get("ended", "cut short"),
        "detail": result.get("detail", "the recording stops without a result record"),
        "file_complete": rec.complete,
        "recovered": result.get("recovered"),
        "fault": rec.run.get("fault"),
        "links": result.get("links", []),
        "gaps": totals.gaps,
        "invalid_messages": totals.invalid_messages,
        "unexpected_publishers": result.get("unexpected_publishers", {}),
        # None: recorded before messages were authenticated.
        "authenticated": result.get("authenticated"),
        "rejected_messages": result.get("rejected_messages", {}),
        "suspicions": suspicions(result) if result else [],
        "sum_v": {"initial": sums[0], "final": sums[1]},
        # Realtime runs since the bounded lag/skew summaries; None for lockstep and older bags.
        "realtime": result.get("realtime"),
        # launch.sh --respawn: one record per agent restart (older bags: none).
        "restarts": result.get("restarts", []),
        # Realtime: the processes that fell behind (runtime/overload.py); None: none did.
        "overloaded": result.get("overloaded"),
        "overload": result.get("overload", []),
        "event_rate": event_rate(comm_ticks, ctrl_ticks, h, last_tick),
        # /diagnostics (runtime/health.py): per status, its worst level and when it began;
        # the discovery server, if there was one (older bags: neither).
        "health": result.get("health", {}),
        "discovery": result.get("discovery"),
    }


def health_lines(health: dict[str, dict[str, Any]], discovery: dict[str, Any] | None) -> list[str]:
    """``etoc inspect``: each status's worst level on /diagnostics and when it began (the
    OK ones on one line), then the discovery server and whether it was lost."""
    lines = []
    if health:
        fine = [name.removeprefix("etoc/") for name, w in health.items() if w["worst"] == "OK"]
        lines.append(f"health (worst level on /diagnostics): OK: {', '.join(fine) or 'none'}")
        for name, w in health.items():
            if w["worst"] != "OK":
                lines.append(
                    f"  {name.removeprefix('etoc/')}: {w['worst']} from t = "
                    f"{w['since_s']:.2f} s: {w['message']}"
                )
    if discovery:
        lost = discovery.get("lost_at_s")
        also = f", lost at t = {lost:.2f} s" if lost is not None else ", up to the end"
        lines.append(f"discovery: through the server {discovery['server']}{also}")
    return lines


def restart_lines(restarts: list[dict[str, Any]]) -> list[str]:
    """``etoc inspect`` / ``etoc report``: one line per agent restart."""
    lines = []
    for r in restarts:
        ckpt = r.get("checkpoint_tick")
        source = f"its checkpoint at tick {ckpt}" if ckpt is not None else "no checkpoint"
        lines.append(
            f"agent {r['agent']} restarted (incarnation {r['incarnation']}) at t = "
            f"{r.get('t', 0):.2f} s: out {r.get('outage_ticks', '?')} ticks, resumed from "
            f"{source} (rejoined at tick {r.get('resumed_at_tick', '?')})"
        )
    return lines


def realtime_line(figures: dict[str, Any] | None) -> str | None:
    """``etoc inspect``'s line for ``summary["realtime"]``: lag and skew in milliseconds."""
    if not figures:
        return None

    def three(q: dict[str, float] | None) -> str:
        if not q:
            return "-"
        return " ".join(f"{k} {q[k] * 1e3:.2f}" for k in ("p50", "p99", "max"))

    lag, skew = three(figures.get("lag_s")), three(figures.get("skew_s"))
    return f"realtime: lag_s (ms) {lag}; skew_s (ms) {skew}"


def traffic(rec: Recording) -> dict[str, Any]:
    """Messages per simulated second in the bag: events (state, control) and the rest
    (acknowledgements, batches, reports, /clock, ticks, status, plan), against the
    budget of issue 11 for realtime runs: 3 per agent + 10."""
    t = float((rec.result or {}).get("t_final") or 0.0) or float(rec.run["n_ticks"]) * float(
        rec.run["h"]
    )
    by_kind: dict[str, int] = {}
    for topic, msgs in rec.messages.items():
        parsed = agent_topic_id(topic)
        kind = parsed[1] if parsed else topic
        by_kind[kind] = by_kind.get(kind, 0) + len(msgs)
    events = by_kind.get("state", 0) + by_kind.get("control", 0)
    other = sum(by_kind.values()) - events
    n = len(rec.run["agent_ids"])
    return {
        "simulated_s": t,
        "agents": n,
        "events_per_s": events / t if t else None,
        "non_events_per_s": other / t if t else None,
        "budget_per_s": 3 * n + 10,
        "by_kind": by_kind,
    }
