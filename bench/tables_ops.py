"""The operating tables of bench/README.md (issue 26): discovery (``discovery.json``) and
the live view (``live_view.json``); ``tables.py`` renders them with the rest."""

from __future__ import annotations

import statistics

__all__ = ["discovery_table", "live_view_table"]


def _span(values: list[float], scale: float = 1.0, digits: int = 2) -> str:
    lo, hi = min(values) * scale, max(values) * scale
    return (
        f"{lo:.{digits}f}"
        if round(lo, digits) == round(hi, digits)
        else (f"{lo:.{digits}f}-{hi:.{digits}f}")
    )


def discovery_table(doc: dict) -> list[str]:
    out = [
        "### Discovery: multicast against a discovery server (`discovery.json`)",
        "",
        f"Lockstep, {doc['ticks']} ticks, on one host (4 and 8 agents per process) and across "
        "network namespaces (one agent per process, four hosts of four agents and the "
        "supervisor's; `bench/discovery.py`). Runs of the two kinds alternate; ranges over "
        "the repeats. Ready: from the launch to every agent ready. CPU: every process's, "
        "the server's included, from their last log lines.",
        "",
        "| where | N | discovery | ready (s) | CPU, all processes (s) "
        "| bytes on the veths to ready | bytes on the veths, whole run |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for where, rows in (("one host", doc["one_host"]), ("namespaces", doc["across_namespaces"])):
        for n, mode in sorted({(r["agents"], r["mode"]) for r in rows}):
            some = [r for r in rows if (r["agents"], r["mode"]) == (n, mode)]
            label = "multicast" if mode == "simple" else "server (`auto`)"
            if where == "namespaces":
                label += ", multicast passes" if mode == "simple" else ", multicast blocked"
            cpu = [r["cpu_s_all_processes"] for r in some if r.get("cpu_s_all_processes")]
            to_ready = [
                r["bytes_on_veths_to_ready"] for r in some if r.get("bytes_on_veths_to_ready")
            ]
            whole = [
                r["bytes_on_veths_whole_run"] for r in some if r.get("bytes_on_veths_whole_run")
            ]
            out.append(
                f"| {where} | {n} | {label} | {_span([r['ready_after_launch_s'] for r in some])} | "
                f"{_span(cpu) if cpu else '-'} | "
                f"{_span(to_ready, 1e-6, 1) + ' MB' if to_ready else '-'} | "
                f"{_span(whole, 1e-6, 1) + ' MB' if whole else '-'} |"
            )
    return [*out, ""]


def live_view_table(doc: dict, name: str = "live_view.json") -> list[str]:
    runs = doc["runs"]
    n, seconds = runs[0]["agents"], runs[0]["simulated_s"]
    k = runs[0].get("agents_per_process", 4)
    out = [
        f"### The live view (`{name}`)",
        "",
        f"Realtime N = {n}, {k} agents per process, {seconds:g} s, rate limit 20 per channel "
        f"(`bench/live_view.py`); the stuck viewer subscribes to every channel, then reads "
        f"nothing for {doc['stuck_s']:g} s behind a 4 KiB socket buffer. The kinds alternate; "
        "ranges over the repeats.",
        "",
        "| live view | ended | lag p99 (ms) | lag max (ms) | supervisor CPU per agent-tick (us) "
        "| sent | held back by the rate limit |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for kind in dict.fromkeys(r["kind"] for r in runs):
        some = [r for r in runs if r["kind"] == kind]
        live = [r["live_view"] for r in some if r.get("live_view")]
        sent = [v["sent"] for v in live]
        held = [v["dropped_by_rate"] for v in live]
        out.append(
            f"| {kind.replace('_', ' ')} | {', '.join(r['ended'] for r in some)} | "
            f"{_span([r['lag_s']['p99'] for r in some], 1e3)} | "
            f"{_span([r['lag_s']['max'] for r in some], 1e3)} | "
            f"{_span([r['supervisor_cpu_s_per_agent_tick'] for r in some], 1e6, 1)} | "
            f"{_span(sent, 1, 0) if sent else '-'} | {_span(held, 1, 0) if held else '-'} |"
        )
    median = statistics.median
    base = [r["supervisor_cpu_s_per_agent_tick"] for r in runs if r["kind"] == "off"]
    if base:
        for kind in ("reading", "stuck_30s"):
            cpu = [r["supervisor_cpu_s_per_agent_tick"] for r in runs if r["kind"] == kind]
            if cpu:
                out.append("")
                out.append(
                    f"Supervisor CPU, {kind.replace('_', ' ')} against off (medians): "
                    f"x{median(cpu) / median(base):.2f}."
                )
    return [*out, ""]
