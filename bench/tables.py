"""Regenerate the tables of ``bench/README.md`` from ``bench/results/*.json``.

The README's tables live between ``<!-- tables:begin -->`` and ``<!-- tables:end -->``
and are never edited by hand; a missing JSON file gives a line saying so.

    python bench/tables.py [--results bench/results] [--readme bench/README.md]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables_ops import discovery_table, live_view_table
from tables_tuning import floor_headline, floor_table, mixed_headline, mixed_table

__all__ = ["main", "render"]

BEGIN, END = "<!-- tables:begin -->", "<!-- tables:end -->"
MODE_LABEL = {
    ("event", "event"): "event / event",
    ("periodic", "event"): "periodic comm. / event control",
    ("periodic", "periodic"): "periodic / periodic",
}


def _load(results: Path, name: str) -> dict | None:
    p = results / f"{name}.json"
    return json.loads(p.read_text()) if p.exists() else None


def _fmt(x, digits: int = 0) -> str:
    if x is None:
        return "n/a"
    return f"{x:.{digits}f}" if digits else f"{x:.0f}" if abs(x) >= 10 else f"{x:.1f}"


def _mr(s: dict, digits: int = 0) -> str:
    """``median [min, max]`` (and how many runs settled, if not all)."""
    if s is None or s.get("median") is None:
        return "not reached"
    txt = f"{_fmt(s['median'], digits)} [{_fmt(s['min'], digits)}, {_fmt(s['max'], digits)}]"
    if "settled_runs" in s and s["settled_runs"] != s["runs"]:
        txt += f" ({s['settled_runs']}/{s['runs']} runs)"
    return txt


def _communication(doc: dict, peer: dict | None) -> list[str]:
    out = ["### Events needed to reach a tolerance (`communication.json`, `peer_disropt.json`)", ""]
    if doc.get("smoke"):
        out += ["*(smoke run: not a measurement)*", ""]
    out += [
        "Per agent, counted up to the first time from which max_i |y_i - y*| stays below the",
        "tolerance; each cell is the median [min, max] over "
        f"{len(doc['cases'][0]['initial_seeds'])} initial conditions of the per-agent mean",
        "(the max-over-agents column shows the busiest agent). Same initial values in every row.",
        "",
    ]
    peers = {c["name"]: c for c in (peer or {}).get("cases", [])}
    for case in doc["cases"]:
        p = case["params"]
        out += [
            f"#### {case['name']} (N = {case['agents']}, h = {case['h']:g} s, "
            f"{case['duration']:g} s simulated, {case['twin']} twin)",
            "",
            f"alpha {p['alpha']:g}, beta {p['beta']:g}, c0 {p['c0']:g}, c1 {p['c1']:g}, "
            f"gamma {p['gamma']:g}, c~0 {p['c0_comm']:g}, c~1 {p['c1_comm']:g}, "
            f"gamma~ {p['gamma_comm']:g}; y* = {case['y_star']:.9g}.",
            "",
            "| mode | tol | time to stay (s) | broadcasts / agent | busiest agent | "
            "control updates / agent | busiest agent |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for m in case["modes"]:
            label = MODE_LABEL[(m["communication"], m["control"])]
            for tol, s in m["summary"].items():
                out.append(
                    f"| {label} | {tol} | {_mr(s['t_settle'], 2)} | "
                    f"{_mr(s['broadcasts_per_agent_mean'])} | "
                    f"{_mr(s['broadcasts_per_agent_max'])} | "
                    f"{_mr(s['control_updates_per_agent_mean'])} | "
                    f"{_mr(s['control_updates_per_agent_max'])} |"
                )
        pc = peers.get(case["name"])
        if pc:
            for tol in ("0.01", "0.001"):
                r = pc[tol]
                out.append(
                    f"| peer: DISROPT GradientTracking* | {tol} | (iterations) | "
                    f"{_mr(r['messages_per_agent'])} | same (synchronous) | no plant | — |"
                )
                if "admm" in pc:
                    out.append(
                        f"| peer: DISROPT ADMM** | {tol} | (iterations) | "
                        f"{_mr(pc['admm'][tol]['messages_per_agent'])} | same (synchronous) | "
                        "no plant | — |"
                    )
        out.append("")
        if pc:
            extra = ""
            if "max_diff_vs_single_process" in pc:
                extra = (
                    "; its iterates equal the single-process implementation's to "
                    f"{pc['max_diff_vs_single_process']:.1e}"
                )
            out += [
                f"\\* {pc['runner']}, stepsize {pc['stepsize']:g} (best of a grid){extra}. "
                "Not like for like: it solves the optimisation only (no plant, no control), "
                "in synchronous rounds; a message is one iteration's broadcast of (x_i, d_i) "
                "to all out-neighbours (DISROPT sends them as two MPI messages per "
                f"out-neighbour: median {_fmt(pc['0.001']['mpi_sends_per_agent_mean']['median'])}"
                " point-to-point sends per agent to 1e-3).",
                "",
            ]
        if pc and "admm" in pc:
            a = pc["admm"]
            same = (
                f"; its iterates equal the single-process version's to "
                f"{a['max_diff_vs_single_process']:.1e}"
                if "max_diff_vs_single_process" in a
                else ""
            )
            out += [
                rf"\*\* {a['runner']}, penalty {a['penalty']:g} (best of a grid){same}. "
                "Consensus ADMM needs an undirected graph: it runs on these edges taken both "
                "ways. A message is one round's send to all neighbours, two dependent rounds "
                "per iteration (x_i with the duals, then z_i) plus one to start "
                f"(median {_fmt(a['0.001']['mpi_sends_per_agent_mean']['median'])} "
                "point-to-point sends per agent to 1e-3).",
                "",
            ]
    return out


def _headline(doc: dict, peer: dict | None) -> list[str]:
    out = [
        "### Headline ratios (to 1e-3, medians over initial conditions)",
        "",
        "| scenario | broadcasts ev/ev vs periodic | control updates ev/ev vs periodic | "
        "broadcasts ev/ev vs DISROPT messages | DISROPT ADMM messages / agent | "
        "broadcasts ev/ev vs ADMM messages |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    peers = {c["name"]: c for c in (peer or {}).get("cases", [])}
    for case in doc["cases"]:
        modes = {(m["communication"], m["control"]): m["summary"]["0.001"] for m in case["modes"]}
        ev, per = modes[("event", "event")], modes[("periodic", "periodic")]

        def ratio(a, b):
            return "n/a" if a is None or b is None or b == 0 else f"{a / b:.3g}"

        bc = ratio(
            ev["broadcasts_per_agent_mean"]["median"], per["broadcasts_per_agent_mean"]["median"]
        )
        ctl = ratio(
            ev["control_updates_per_agent_mean"]["median"],
            per["control_updates_per_agent_mean"]["median"],
        )
        pc = peers.get(case["name"])
        pr = (
            ratio(
                ev["broadcasts_per_agent_mean"]["median"],
                pc["0.001"]["messages_per_agent"]["median"],
            )
            if pc
            else "n/a"
        )
        admm = (pc or {}).get("admm", {}).get("0.001", {}).get("messages_per_agent", {})
        out.append(
            f"| {case['name']} | {bc} | {ctl} | {pr} | {_fmt(admm.get('median'), 0)} | "
            f"{ratio(ev['broadcasts_per_agent_mean']['median'], admm.get('median'))} |"
        )
    out += [
        "",
        "DISROPT: GradientTracking, one message = one iteration's broadcast; ADMM "
        "(`disropt.algorithms.admm`, penalty from a grid, the graph taken undirected), one "
        "message = one round's send to all neighbours, two rounds per iteration "
        "(`bench/peer_admm.py`). Medians over the same initial conditions.",
        "",
    ]
    return out


def _lockstep_rows(doc: dict, label: str) -> list[str]:
    rows = []
    for r in doc["lockstep"]:
        mem = r["peak_rss_mib_per_agent_process"]
        cpu = r.get("cpu_s_per_tick")
        runtime = f"{label}, acks recorded" if r.get("record_acks") else label
        rows.append(
            f"| {runtime} | {r['agents']} | {r['processes']} | {r['ticks']} | "
            f"{r['tick_cost_s'] * 1e3:.2f} | {r['tick_cost_over_round_trip']:.1f} | "
            f"{r['real_time_factor']:.2f} | {_fmt(None if cpu is None else cpu * 1e3, 2)} | "
            f"{_fmt(r.get('cpu_bound_real_time_factor'), 2)} | {r['startup_s']:.1f} | "
            f"{_fmt(mem['median'], 1)} / {_fmt(mem['max'], 1)} | "
            f"{_fmt(r.get('load_average_1min'), 1)} |"
        )
    return rows


def _deployment(doc: dict, before: dict | None = None) -> list[str]:
    rtt = doc["round_trip"]
    out = ["### Lockstep deployment (`deployment.json`)", ""]
    if doc.get("smoke"):
        out += ["*(smoke run: not a measurement)*", ""]
    out += [
        f"rclpy round trip between two processes, same run: median {rtt['median_s'] * 1e6:.0f} us "
        f"(p10 {rtt['p10_s'] * 1e6:.0f}, p90 {rtt['p90_s'] * 1e6:.0f}; {rtt['samples']} samples)"
        + (
            f"; the pinging process spent {rtt['cpu_s_per_round_trip'] * 1e6:.0f} us of CPU per "
            "round trip (one publish, one delivery taken)."
            if "cpu_s_per_round_trip" in rtt
            else "."
        ),
        "",
        "`processes` = 1 at N = 4: all four agent nodes in one process (`--agents-per-process "
        "4`), where they take each other's messages from the local bus instead of DDS. "
        "*acks recorded*: `--record-acks`, the supervisor also takes and records every "
        "agent's per-tick acknowledgement (every message on every topic: "
        "docs/design.md#what-the-bag-holds).",
        "",
    ]
    if before:
        b = before["round_trip"]["median_s"] * 1e6
        out += [
            f"*before* rows: `deployment_before.json`, the runtime before issue 11 (supervisor "
            f"barrier, full Telemetry per tick, every process resolving the scenario), its own "
            f"round trip {b:.0f} us.",
            "",
        ]
    out += [
        "CPU per tick: every process's CPU seconds while ticking, per tick; the CPU-bound "
        "real-time factor is h / (that / cores), what a quiet machine could reach. The last "
        "column is the machine's 1-minute load average when the row was measured (2 cores).",
        "",
        "| runtime | N | processes | ticks | tick cost (ms) | tick cost / round trip | "
        "real-time factor | CPU per tick (ms) | CPU-bound real-time factor | start-up (s) | "
        "peak RSS per agent process (MiB, median / max) | load |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    out += (_lockstep_rows(before, "before") if before else []) + _lockstep_rows(doc, "after")
    out.append("")
    floor = doc.get("barrier_floor")
    if floor:
        out += [
            f"The floor under the N = {floor['agents']} row with one process per agent "
            "(`bench/barrier_peer.py`): the same graph's decentralised barrier with nothing "
            "but the acknowledgements, one process per peer, the agents' QoS and executor, no "
            f"step and no supervisor. It ticks in {floor['tick_cost_s'] * 1e3:.2f} ms = "
            f"{floor['tick_cost_over_round_trip']:.1f} round trips over {floor['ticks']} ticks, "
            f"on {floor['cpu_s_per_tick'] * 1e3:.2f} ms of CPU per tick (all peers)"
            + "".join(
                f"; with {w['work_s_per_tick'] * 1e6:.0f} us of busy work per tick in each peer, "
                f"{w['tick_cost_s'] * 1e3:.2f} ms = "
                f"{w['tick_cost_over_round_trip']:.1f} round trips"
                for w in floor.get("with_work", [])
            )
            + (
                f"; each peer taking its agent's real step per tick (`AgentStep.advance`, no "
                f"protocol), {floor['with_step']['tick_cost_s'] * 1e3:.2f} ms = "
                f"{floor['with_step']['tick_cost_over_round_trip']:.1f} round trips on "
                f"{floor['with_step']['cpu_s_per_tick'] * 1e3:.2f} ms of CPU per tick"
                if "with_step" in floor
                else ""
            )
            + ".",
            "",
        ]
        wake = floor.get("wake_costs")
        if wake:
            out += [
                f"On this machine one sleep of {wake['sleep_s'] * 1e6:.0f} us and the wake-up "
                f"after it cost a thread {wake['cpu_s_per_sleep_wake'] * 1e6:.0f} us of CPU, "
                f"and the agents' step {wake['step_cpu_s_hot'] * 1e6:.0f} us back to back but "
                f"{wake['step_cpu_s_after_wake'] * 1e6:.0f} us right after a wake-up.",
                "",
            ]
        out += _after_sleep(doc.get("stack_step_warm") or {})
    mem = doc.get("memory")
    if mem:
        out += [
            f"Memory: a single-agent process peaks at {mem['single_agent_process_mib']:.1f} MiB; "
            f"a process of {mem['agents_per_process']} agent nodes at "
            f"{mem['process_of_k_agents_mib']:.1f} MiB, "
            f"{mem['per_extra_node_mib']:.1f} MiB per extra node.",
            "",
        ]
    realtime = doc.get("realtime") or []
    if realtime:
        out += [
            "Realtime runs (h = 10 ms, real-time factor 1): messages per simulated second "
            "in the bag, events (state, control) and everything else, against the budget "
            "3 N + 10; the largest clock skew and lag the supervisor recorded.",
            "",
            "| N | processes | simulated s | events / s | other messages / s | budget / s | "
            "max skew (ms) | max lag (ms) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in realtime:
            t = r["traffic"]
            skew, lag = r["max_abs_clock_skew_s"], r["max_abs_lag_s"]
            out.append(
                f"| {r['agents']} | {r['processes']} | {r['simulated_s']:g} | "
                f"{t['events_per_s']:.1f} | {t['non_events_per_s']:.1f} | {t['budget_per_s']} | "
                f"{_fmt(None if skew is None else skew * 1e3, 1)} | "
                f"{_fmt(None if lag is None else lag * 1e3, 1)} |"
            )
        out.append("")
    return out


def _auth_cost(auth: dict | None, load: float | None = None) -> list[str]:
    if not auth:
        return []
    out = [
        "### What authentication costs (`auth_cost`)",
        "",
        "Lockstep runs with and without it (`launch.sh --no-auth`), interleaved; medians "
        "over the repeats"
        + (
            f"; 1-minute load average {load:.1f} after the last run (its own processes included)."
            if load is not None
            else "."
        ),
        "",
        "| N | agents per process | repeats | tick, authenticated (ms) | tick, without (ms) | "
        "ratio | CPU per tick, authenticated (ms) | without (ms) | ratio |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in auth.values():
        tick, cpu = r["tick_cost_s"], r["cpu_s_per_tick"]
        out.append(
            f"| {r['agents']} | {r['agents_per_process']} | {r['repeats']} | "
            f"{tick['authenticated'] * 1e3:.3f} | {tick['unauthenticated'] * 1e3:.3f} | "
            f"{r['tick_cost_ratio']:.3f} | {cpu['authenticated'] * 1e3:.3f} | "
            f"{cpu['unauthenticated'] * 1e3:.3f} | {r['cpu_per_tick_ratio']:.3f} |"
        )
    out.append("")
    return out


def _throughput(doc: dict) -> list[str]:
    out = [
        "### Twin throughput (`twin_throughput.json`)",
        "",
        "| N | reference agent-steps/s | vectorised agent-steps/s |",
        "| --- | --- | --- |",
    ]
    for r in doc["results"]:
        out.append(
            f"| {r['N']} | {r['reference']['agent_steps_per_s']:.0f} | "
            f"{r['vectorised']['agent_steps_per_s']:.0f} |"
        )
    out.append("")
    return out


def _codec(doc: dict, before: dict | None) -> list[str]:
    codecs = ["cdr", "rosbags", "rosbags_direct", "mcap_ros2", "rclpy"]
    out = [
        "### CDR decoding (`codec.json`, `codec_handwritten.json`)",
        "",
        "us per message; `cdr` is the nodes' decoder (rosbags' codec, sequences as lists); "
        "*struct*: how the agents read their per-tick `Ack` and `StateBroadcast` "
        "(`etoc_msgs_schema/encode.py`) and the supervisor a `Trajectory` "
        "(`etoc_msgs_schema/trajectory.py`: its clock columns only); "
        "*hand-written*: the decoder `cdr` replaced, from `codec_handwritten.json`.",
        "",
        "| message | bytes | "
        + " | ".join(codecs)
        + " | struct"
        + (" | hand-written |" if before else " |"),
        "| --- | --- |" + " --- |" * (len(codecs) + 1 + bool(before)),
    ]
    for name, row in doc["decode_us"].items():
        cells = [f"{row[f'{c}_us']:.2f}" for c in codecs]
        cells.append(f"{row['struct_us']:.2f}" if "struct_us" in row else "-")
        if before:
            cells.append(f"{before['decode_us'][name]['cdr_us']:.2f}")
        out.append(f"| {name} | {row['bytes']} | " + " | ".join(cells) + " |")
    tick = doc["per_tick"]
    for node in ("agent", "supervisor"):
        if "tick_cost_us" not in tick:
            break
        us = tick[node]["us_per_tick"]["cdr"]
        line = f"*{node}*: {us:.1f} us of decoding per lockstep tick"
        if before:
            old = before["per_tick"][node]["us_per_tick"]["cdr"]
            line += f" (hand-written {old:.1f} us)"
        out.append("")
        out.append(f"{line}, against a {tick['tick_cost_us']:.0f} us tick.")
    pack = doc.get("pack_us", {}).get("Trajectory")
    if pack:
        out.append("")
        out.append(
            f"*packing* a realtime batch of {pack['rows']} ticks from its columns: "
            f"{pack['hand_us']:.0f} us by hand (`trajectory_bytes`) against "
            f"{pack['rclpy_us']:.0f} us as an rclpy message serialized by the C type support."
        )
    if doc.get("cpu_model"):
        out.append("")
        when = doc.get("measured_at", "date not recorded")
        probe = doc.get("python_probe_us")
        speed = (
            f"; `sum(range(100))` took {probe:.2f} us (results_io.python_probe_us)" if probe else ""
        )
        out.append(f"*host*: {doc['cpu_model']}, measured {when}{speed}.")
    out.append("")
    return out


def _realtime_table(doc: dict) -> list[str]:
    """``realtime.json``: lag and skew over every agent and tick, how each run ended, the
    CPU per agent-tick and the load average (issue 16's targets)."""

    def ms(q: dict | None, key: str) -> str:
        digits = 2 if key == "p50" else 1  # a soak's p50 is a few tenths of a ms
        return "-" if not q else f"{q[key] * 1e3:.{digits}f}"

    out = [
        "### Realtime (`realtime.json`)",
        "",
        "h = 10 ms, real-time factor 1, default agent_timeout; lag of each tick on its agent's "
        "own clock, skew estimate per batch (ms); CPU per agent-tick of the agent processes "
        "and of the supervisor (us); the 1-minute load average of the host before / after "
        "(2 cores, shared). Machine pauses: the longest wake-up a SCHED_FIFO probe "
        "missed during the run, and how many were over 20 ms (`bench/machine_pauses.py`); "
        "beyond: the largest lag less the pauses inside it (ms).",
        "",
        "| N | per process | s | ended | lag p50 | lag p99 | lag max | skew p99 | skew max | "
        "CPU agents | CPU supervisor | load | machine pause max (> 20 ms) | lag max beyond |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in doc.get("realtime", []):
        lag, skew, load = r.get("lag_s"), r.get("skew_s"), r["load_average_1min"]
        cpu, sup = r.get("cpu_s_per_agent_tick"), r.get("supervisor_cpu_s_per_agent_tick")
        beyond = r.get("lag_s_max_beyond_pauses")
        out.append(
            f"| {r['agents']} | {r['agents_per_process']} | {r['simulated_s']:g} | "
            f"{r['ended']} | {ms(lag, 'p50')} | {ms(lag, 'p99')} | {ms(lag, 'max')} | "
            f"{ms(skew, 'p99')} | {ms(skew, 'max')} | {_fmt(cpu and cpu * 1e6, 0)} | "
            f"{_fmt(sup and sup * 1e6, 0)} | {load['before']:.1f} / {load['after']:.1f} | "
            f"{_pauses(r.get('machine_pauses'))} | {_fmt(beyond and beyond * 1e3, 1)} |"
        )
    out.append("")
    out += _cpu_split_table(doc.get("realtime", []))
    out += _after_sleep(doc.get("stack_step_warm") or {})

    def _work(window: dict | None) -> str:
        if not window or "broadcasts" not in window:
            return "-"  # a soak recorded before the events were counted
        return str(window["broadcasts"] + window["control_updates"])

    for soak in doc.get("soak", []):
        rss, first, last = (
            soak["rss_all_processes"],
            soak["lag_first_window_s"],
            soak["lag_last_window_s"],
        )
        out += [
            f"Soak: N = {soak['agents']}, {soak['simulated_s']:g} s, ended {soak['ended']}; RSS "
            f"of all processes {_fmt(rss.get('start_mib'), 1)} -> {_fmt(rss.get('end_mib'), 1)} "
            f"MiB (largest growth of one process "
            f"{_fmt(100 * rss['max_process_growth'] if 'max_process_growth' in rss else None, 1)}"
            f" %); lag p50 in the first / last {soak['window_s']:g} s "
            f"{ms(first, 'p50')} / {ms(last, 'p50')} ms, p99 "
            f"{ms(first, 'p99')} / {ms(last, 'p99')} ms, max {ms(first, 'max')} / "
            f"{ms(last, 'max')} ms; {_work(first)} / {_work(last)} events (broadcasts + "
            f"control updates); load {soak['load_average_1min']['before']:.1f} / "
            f"{soak['load_average_1min']['after']:.1f}.",
            "",
        ]
        windows = [w for w in soak.get("lag_by_window_s") or [] if w]
        if len(windows) > 2:
            p50, p99 = _trend([w["p50"] for w in windows]), _trend([w["p99"] for w in windows])
            low, high = min(w["p50"] for w in windows), max(w["p50"] for w in windows)
            out += [
                f"Trend over all {len(windows)} windows (least squares; the growth its line "
                f"gives from the first window to the last): lag p50 {100 * p50:+.0f} %, p99 "
                f"{100 * p99:+.0f} %; per window p50 {low * 1e3:.2f}-{high * 1e3:.2f} ms.",
                "",
            ]
        warm, growth = soak.get("lag_after_warmup_window_s"), soak.get("lag_growth_after_warmup")
        if warm and growth:
            w = soak["window_s"]
            out += [
                f"From the first {w:g} s after the warm-up ({w:g}-{2 * w:g} s) to the last: lag "
                f"p50 {ms(warm, 'p50')} -> {ms(last, 'p50')} ms ({100 * growth['p50']:+.0f} %), "
                f"p99 {ms(warm, 'p99')} -> {ms(last, 'p99')} ms ({100 * growth['p99']:+.0f} %); "
                f"{_work(warm)} -> {_work(last)} events; step p50 "
                f"{100 * growth['step_s_p50']:+.0f} %; machine pauses "
                f"{_pauses(warm.get('machine_pauses'))} -> "
                f"{_pauses((soak['lag_by_window_s'][-1] or {}).get('machine_pauses'))} "
                f"(thresholds {soak.get('params')}).",
                "",
            ]
    return out


def _cpu_split_table(runs: list[dict]) -> list[str]:
    """Where the agents' CPU per agent-tick went (``cpu_split_us_per_agent_tick``), and the
    floor it implies with one DDS message per event (issue 25's profile)."""
    rows = [r for r in runs if r.get("cpu_split_us_per_agent_tick")]
    if not rows:
        return []
    cols = ["receive", "bus", "due", "stack", "protocol", "send", "heartbeat"]
    cols += ["dds_threads", "other_threads", "messages", "floor_with_these_messages"]
    out = [
        "Where the agent processes' CPU per agent-tick went (us; `etoc_agent/runtime/"
        "cpu_split.py`: `time.thread_time` at each phase of the process loop, the threads "
        "from `/proc`). receive: DDS's wake and the callbacks; stack: the stacked step; "
        "protocol: the rest of the ticks, scalar steps included; send: packing, tagging, "
        "publishing. messages: "
        "receive + send + DDS's threads, what one DDS message per event and one wake per "
        "tick cost; the floor adds the step's arithmetic alone (`stack_tick` in a warm "
        "loop, `stack_step_warm`): what stays however little Python surrounds them.",
        "",
        "| N | per process | " + " | ".join(c.replace("_", " ") for c in cols) + " |",
        "| --- | --- | " + " | ".join("---" for _ in cols) + " |",
    ]
    for r in rows:
        split = r["cpu_split_us_per_agent_tick"]
        cells = " | ".join(_fmt(split.get(c), 1) for c in cols)
        out.append(f"| {r['agents']} | {r['agents_per_process']} | {cells} |")
    return [*out, ""]


def _after_sleep(warm: dict) -> list[str]:
    """What a wake costs the step: ``stack_step_warm``'s advance warm and right after a
    sleep of one tick (files from before it was measured have neither)."""
    after = warm.get("advance_after_sleep_us_per_lane")
    if after is None:
        return []
    plain = warm.get("plain_loop_us") or {}
    return [
        f"The stacked step of {warm['lanes']} lanes (`stack_step_warm`): "
        f"{warm['advance_us_per_lane']:.1f} us per lane in a warm loop, {after:.1f} right "
        f"after a sleep of one tick ({warm['after_sleep_ratio']:.1f}x); a plain Python loop "
        f"of 200 additions {plain.get('warm', 0.0):.1f} -> {plain.get('after_sleep', 0.0):.1f} "
        "us. Every realtime wake starts that cold.",
        "",
    ]


def _plant_sensing(doc: dict) -> list[str]:
    """``plant_sensing.json``: external plants at each sensing rate against the agents' own
    plants, one realtime run each: what they change (error, events, sample age, residuals)
    and what they cost (the supervisor recording every JointState, the agents, the stand-ins).
    """

    def ms(q: dict | None) -> str:
        if not q:
            return "-"
        return f"{q['p50'] * 1e3:.1f} / {q['p99'] * 1e3:.1f} / {q['max'] * 1e3:.1f}"

    def us(x: float | None) -> str:
        return "-" if x is None else f"{x * 1e6:.0f}"

    def sci(x: float | None) -> str:
        return "-" if x is None else f"{x:.2g}"

    def events(r: dict, key: str) -> str:
        per = r.get(f"{key}_per_agent") or {}
        if not per:
            return str(r.get(key, "-"))
        return f"{r[key]} ({r[key] / len(per):.1f}; max {max(per.values())})"

    def label(r: dict) -> str:
        return "internal" if r["plants"] == "internal" else f"external, {r['sensing_rate_hz']:g} Hz"

    auth = "authenticated" if doc.get("authenticated", True) else "`--no-auth` (every run)"
    out = ["### External plants (`plant_sensing.json`)", ""]
    if doc.get("smoke"):
        out += ["*(smoke run: not a measurement)*", ""]
    if doc.get("tree_unchanged") is False:
        out += ["*(the sources changed while it ran: its rows mix two versions)*", ""]
    tree = doc.get("tree") or {}
    at = (
        f" at `{tree['revision']}`{' with uncommitted changes' if tree['sources_modified'] else ''}"
        f" (sources {tree['sources_sha256']})"
        if tree
        else ""
    )
    out += [
        f"Realtime{at}, h = {doc['h_s'] * 1e3:g} ms, {doc['simulated_s']:g} s per run, one run per "
        f"row, {auth}; `launch.sh --external-plants --sensing-rate HZ` (one `etoc-plant` "
        "stand-in per agent process) against the agents' own plants (`bench/plant_sensing.py`). "
        "Errors: max_i |y_i - y*| at the end and the largest over the last 20 % of the run; the "
        "*twin* row is the in-process reference twin on the same scenario and duration. Events: "
        "total (per agent mean; busiest agent), t = 0 included; *commands*: what the recorder "
        "took on the command topics, against the control updates. Sample age: the agent's clock "
        "at the tick less the stamp of the sample it used, p50 / p99 / max over every tick; "
        "*stale ticks*: ticks that found no newer sample than the tick before. Residual: the "
        "largest model residual (bound in brackets), and samples beyond the bound / checked.",
        "",
        "| N | per process | plants | ended | error at end | max error, last 20 % | broadcasts "
        "| control updates | commands | sample age (ms) | stale ticks | residual max | over "
        "bound |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for case in doc.get("cases", []):
        t = case["twin"]
        out.append(
            f"| {case['agents']} | - | twin | - | {sci(t['error_final'])} | "
            f"{sci(t['error_max_last_20pct'])} | {t['broadcasts']} | {t['control_updates']} | "
            "- | - | - | - | - |"
        )
        for r in case["runs"]:
            ext = r["plants"] == "external"
            same = r.get("commands_equal_control_updates")
            commands = (
                "-" if not ext else f"{r['commands_recorded']} ({'equal' if same else 'NOT equal'})"
            )
            stale = r.get("ticks_without_new_sample")
            out.append(
                f"| {r['agents']} | {r['agents_per_process']} | {label(r)} | {r['ended']} | "
                f"{sci(r['error_final'])} | {sci(r['error_max_last_20pct'])} | "
                f"{events(r, 'broadcasts')} | {events(r, 'control_updates')} | {commands} | "
                f"{ms(r.get('sample_age_s'))} | "
                f"{'-' if stale is None else f'{100 * stale:.0f} %'} | "
                + (
                    f"{r['residual_max']:.2g} ({r['residual_bound']:g}) | "
                    f"{r['residual_over_bound']} / {r['residual_samples']} |"
                    if ext and r.get("residual_max") is not None
                    else "- | - |"
                )
            )
    out += [
        "",
        "Cost: JointState messages recorded while ticking (the recorder takes every sample); "
        "the supervisor's CPU while ticking, in all and per agent-tick (us), and what it adds "
        "to the internal run of the same N (us per agent-tick; us per JointState recorded; "
        "ratio); the agent processes' CPU per agent-tick and what that adds; the stand-ins' "
        "CPU while ticking (cores, all of them; per plant, from /proc every "
        f"{_first_poll(doc)} s); lag p99 / max of the ticks (ms); the 1-minute load average "
        "and the busy fraction of a 1 s window before the run (2 cores, shared); the machine's "
        "longest pause (> 20 ms: how many).",
        "",
        "| N | plants | JointState recorded | supervisor CPU (s) | per agent-tick | added per "
        "agent-tick / per sample / ratio | agents per agent-tick (added) | stand-ins (cores; "
        "per plant) | added cores in all | lag p99 / max | load, busy before | machine pause "
        "max |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for case in doc.get("cases", []):
        for r in case["runs"]:
            add = r.get("supervisor_added_vs_internal") or {}
            standin = r.get("standin_cpu_while_ticking")
            lag = r.get("lag_s")
            agents_added = r.get("agents_added_cpu_s_per_agent_tick")
            sup = r.get("supervisor_cpu_s_ticking")
            out.append(
                f"| {r['agents']} | {label(r)} | "
                f"{r.get('samples_recorded_while_ticking') or '-'} | "
                f"{'-' if sup is None else f'{sup:.2f}'} | "
                f"{us(r.get('supervisor_cpu_s_per_agent_tick'))} | "
                + (
                    f"{us(add.get('cpu_s_per_agent_tick'))} / "
                    f"{us(add.get('cpu_s_per_sample_recorded'))} / "
                    f"{_fmt(add.get('ratio'), 2)} | "
                    if add
                    else "- | "
                )
                + f"{us(r.get('agents_cpu_s_per_agent_tick'))}"
                + (f" (+{us(agents_added)})" if agents_added is not None else "")
                + " | "
                + (
                    f"{standin['cores']:.2f}; {standin['cores_per_plant']:.3f} | "
                    if standin
                    else "- | "
                )
                + ("-" if (cores := _added_cores(r)) is None else f"{cores:.2f}")
                + " | "
                + (f"{lag['p99'] * 1e3:.1f} / {lag['max'] * 1e3:.1f} | " if lag else "- | ")
                + f"{r['load_average']['before'][0]:.1f}, {100 * r['cpu_busy_before']:.0f} % | "
                f"{_pauses(r.get('machine_pauses'))} |"
            )
    fits = [
        f"N = {case['agents']}: {fit[0] * 1e6:.0f} us per JointState recorded, plus "
        f"{fit[1]:.2f} s per run that does not scale with them"
        for case in doc.get("cases", [])
        if (fit := _per_sample_fit(case["runs"])) is not None
    ]
    if fits:
        out += [
            "",
            "The supervisor's added CPU against the JointState messages it recorded while "
            "ticking, a least-squares line through the sensing rates: "
            + "; ".join(fits)
            + ". *Added cores in all*: the supervisor's added CPU over the ticking time, the "
            "agents' added CPU per agent-tick times N / h, and the stand-ins' cores.",
        ]
    wall = doc.get("bench_wall_s")
    if wall is not None:
        out += ["", f"The whole bench took {wall / 60:.1f} min of wall time."]
    return [*out, ""]


def _added_cores(r: dict) -> float | None:
    """What an external run takes of the machine beyond the internal run, in cores: the
    supervisor's added CPU over the ticking time, the agents' added CPU per agent-tick at
    one tick per h, and the stand-ins (which the internal run does not have)."""
    add = r.get("supervisor_added_vs_internal") or {}
    agents = r.get("agents_added_cpu_s_per_agent_tick")
    standin = r.get("standin_cpu_while_ticking")
    if add.get("cpu_s") is None or agents is None or standin is None or not r.get("wall_seconds"):
        return None
    return add["cpu_s"] / r["wall_seconds"] + agents * r["agents"] / r["h_s"] + standin["cores"]


def _per_sample_fit(runs: list[dict]) -> tuple[float, float] | None:
    """(slope s per sample, intercept s) of the supervisor's added CPU against the
    JointState messages recorded while ticking, over the external runs of one N."""
    points = [
        (r["samples_recorded_while_ticking"], r["supervisor_added_vs_internal"]["cpu_s"])
        for r in runs
        if r.get("samples_recorded_while_ticking")
        and (r.get("supervisor_added_vs_internal") or {}).get("cpu_s") is not None
    ]
    if len(points) < 2:
        return None
    n = len(points)
    mx, my = sum(x for x, _ in points) / n, sum(y for _, y in points) / n
    sxx = sum((x - mx) ** 2 for x, _ in points)
    if sxx == 0:
        return None
    slope = sum((x - mx) * (y - my) for x, y in points) / sxx
    return slope, my - slope * mx


def _first_poll(doc: dict) -> str:
    for case in doc.get("cases", []):
        for r in case["runs"]:
            if r.get("standin_cpu_while_ticking"):
                return f"{r['standin_cpu_while_ticking']['poll_s']:g}"
    return "0.25"


def _trend(values: list[float]) -> float:
    """The least-squares line through ``values`` (one per window): its last point over its
    first, less 1. Two single windows swing by more than the soak's 10 % limit (the
    per-minute p50 up to 17 % off its mean in a run with no trend); the line uses every window."""
    n = len(values)
    mx, my = (n - 1) / 2, sum(values) / n
    slope = sum((x - mx) * (y - my) for x, y in enumerate(values)) / sum(
        (x - mx) ** 2 for x in range(n)
    )
    first = my - slope * mx
    return (first + slope * (n - 1)) / first - 1


def _pauses(summary: dict | None) -> str:
    """A run's machine pauses (bench/machine_pauses.py): the longest, and how many > 20 ms."""
    if not summary or "max_s" not in summary:
        return "-"  # a run recorded before the probe, or one whose probe failed
    if not summary["count"]:
        return "none over 4 ms"  # the probe's min_gap
    return f"{summary['max_s'] * 1e3:.1f} ms ({summary['over_20ms']})"


def _tuning_random(doc: dict) -> list[str]:
    """``tuning.json``'s random rows: untuned, tuned, and the front's points."""
    out = [
        "### Tuned random networks (`tuning.json`)",
        "",
        "Per agent to 1e-3, medians over `communication.py`'s 10 initial conditions, which "
        "the tuning never saw (its own: 3 others); the vectorised twin. *Front, capped*: "
        "the fewest broadcasts on the fast evaluator's front within `--max-control-ratio 1`; "
        "*uncapped*: the fewest anywhere on the front (fast evaluator, the tuning's own "
        "initial conditions), what the control cap costs.",
        "",
        "| N | command | wall (s) | untuned | tuned | front, capped | front, uncapped | "
        "DISROPT GT / ADMM |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def pair(d: dict | None, b: str = "broadcasts_per_agent", c: str = "control_updates_per_agent"):
        return "n/a" if not d else f"{_fmt(d.get(b), 1)} / {_fmt(d.get(c), 1)}"

    for r in doc.get("random", []):
        out.append(
            f"| {r['N']} | `{r['command'].split('/')[-1]}` | {r['wall_s']:.0f} | "
            f"{pair(r['untuned'])} | {pair(r['tuned'])} | "
            f"{pair(r.get('front_fewest_broadcasts'))} | "
            f"{pair(r.get('front_fewest_uncapped'), 'broadcasts', 'control_updates')} | "
            f"{_fmt(r.get('disropt_messages_per_agent'), 1)} / "
            f"{_fmt(r.get('admm_messages_per_agent'), 1)} |"
        )
    out += ["", "(broadcasts / control updates per agent)", ""]
    return out


def _lockstep_ab(doc: dict) -> list[str]:
    configs = doc["configs"]
    out = [
        f"### Lockstep against issue 11's code (`lockstep_ab.json`, `{doc['old_revision']}`)",
        "",
        f"N = {doc['agents']}, one process per agent, {doc['ticks']} ticks, {doc['rounds']} "
        "interleaved rounds (`bench/lockstep_ab.py`); ratios are each round's against the "
        f"old tree's run of that round, medians; load average {doc['load_average_1min']:.1f}.",
        "",
        "| tree | tick (ms) | agent CPU per agent-tick (us) | tick ratio | CPU ratio |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, row in configs.items():
        ratio = row.get("tick_ratio_median")
        cpu = row.get("cpu_ratio_median")
        out.append(
            f"| {name} | {row['tick_s_median'] * 1e3:.3f} | "
            f"{row['agent_cpu_s_per_agent_tick_median'] * 1e6:.0f} | "
            f"{'-' if ratio is None else f'{ratio:.2f}'} | {'-' if cpu is None else f'{cpu:.2f}'} |"
        )
    return [*out, ""]


def render(results: Path) -> str:
    """The markdown of every table whose JSON exists."""
    lines: list[str] = ["*Generated by `bench/tables.py` from `bench/results/*.json`.*", ""]
    comm, peer = _load(results, "communication"), _load(results, "peer_disropt")
    dep, thr = _load(results, "deployment"), _load(results, "twin_throughput")
    if comm:
        lines += _headline(comm, peer) + _communication(comm, peer)
    else:
        lines += ["*communication.json missing: run `bench/run_all.sh`.*", ""]
    before = _load(results, "deployment_before")
    lines += _deployment(dep, before) if dep else ["*deployment.json missing.*", ""]
    auth = _load(results, "auth_cost") or dep or {}
    lines += _auth_cost(auth.get("auth_cost"), auth.get("load_average_1min"))
    ab = _load(results, "lockstep_ab")
    lines += _lockstep_ab(ab) if ab else []
    lines += _throughput(thr) if thr else ["*twin_throughput.json missing.*", ""]
    codec = _load(results, "codec")
    lines += _codec(codec, _load(results, "codec_handwritten")) if codec else []
    rt = _load(results, "realtime")
    lines += _realtime_table(rt) if rt else []
    plants = _load(results, "plant_sensing")
    lines += _plant_sensing(plants) if plants else []
    tuning = _load(results, "tuning")
    lines += _tuning_random(tuning) if tuning and tuning.get("random") else []
    lines += mixed_table(tuning["mixed"]) if tuning and tuning.get("mixed") else []
    floor = _load(results, "message_floor")
    lines += floor_table(floor) if floor else []
    discovery, live = _load(results, "discovery"), _load(results, "live_view")
    lines += discovery_table(discovery) if discovery else []
    lines += live_view_table(live) if live else []
    live128 = _load(results, "live_view_n128")
    lines += live_view_table(live128, "live_view_n128.json") if live128 else []
    return "\n".join(lines)


HEAD_BEGIN, HEAD_END = "<!-- headline:begin -->", "<!-- headline:end -->"


def _range(values: list[float], scale: float = 1.0, digits: int = 1) -> str:
    lo, hi = min(values) * scale, max(values) * scale
    return (
        f"{lo:.{digits}f}"
        if f"{lo:.{digits}f}" == f"{hi:.{digits}f}"
        else (f"{lo:.{digits}f}-{hi:.{digits}f}")
    )


def headline(results: Path) -> str:
    """The top README's figures, each from its JSON (quoted nowhere else by hand)."""
    lines: list[str] = [
        "*Generated by `bench/tables.py` from `bench/results/*.json`; how each was "
        "measured, and the load of the machine: [bench/README.md](bench/README.md).*",
        "",
    ]
    comm, peer = _load(results, "communication"), _load(results, "peer_disropt")
    if comm:
        lines += _headline(comm, peer)[2:]
    rows = ["| figure | measured | target |", "| --- | --- | --- |"]
    dep = _load(results, "deployment")
    for r in (dep or {}).get("lockstep", []):
        if r["record_acks"] or r["agents_per_process"] not in (1, 8) or r["agents"] not in (4, 64):
            continue
        rows.append(
            f"| lockstep tick, N = {r['agents']} ({r['agents_per_process']} per process) | "
            f"{r['tick_cost_s'] * 1e3:.2f} ms = {r['tick_cost_over_round_trip']:.1f} round trips "
            f"(real-time factor {r['real_time_factor']:.2f}) | "
            + ("3 round trips |" if r["agents"] == 4 else "real-time factor >= 2 |")
        )
    rt = _load(results, "realtime")
    targets = {16: "5 / 20 ms", 64: "10 / 30 ms", 128: "5 ms / -"}
    by_n: dict[int, list[dict]] = {}
    for r in (rt or {}).get("realtime", []):
        by_n.setdefault(r["agents"], []).append(r)
    for n, runs in sorted(by_n.items()):
        ok = [r for r in runs if r.get("lag_s")]
        if not ok:
            continue
        rows.append(
            f"| realtime lag p99 / max, N = {n}, {len(runs)} runs of "
            f"{runs[0]['simulated_s']:g} s (ended: {', '.join(r['ended'] for r in runs)}) | "
            f"{_range([r['lag_s']['p99'] for r in ok], 1e3)} / "
            f"{_range([r['lag_s']['max'] for r in ok], 1e3)} ms | {targets.get(n, '-')} |"
        )
        cpu = [
            r
            for r in ok
            if r.get("supervisor_cpu_s_per_agent_tick") and r.get("cpu_s_per_agent_tick")
        ]
        if n == 128 and cpu:
            rows.append(
                f"| realtime CPU per agent-tick, N = 128, agents / supervisor "
                f"({cpu[0]['agents_per_process']} agents per process) | "
                f"{_range([r['cpu_s_per_agent_tick'] for r in cpu], 1e6)} / "
                f"{_range([r['supervisor_cpu_s_per_agent_tick'] for r in cpu], 1e6)} us | "
                "30 / 8 us |"
            )
    for soak in (rt or {}).get("soak", []):
        rss, growth = soak["rss_all_processes"], soak.get("lag_growth")
        windows = [w for w in soak.get("lag_by_window_s") or [] if w]
        if not (growth and "growth" in rss and len(windows) > 2):
            continue
        rows.append(
            f"| realtime soak, N = {soak['agents']}, {soak['simulated_s']:g} s (ended "
            f"{soak['ended']}): RSS growth; lag p50 / p99 growth, first minute to last "
            f"(trend over every minute) | {100 * rss['growth']:+.1f} %; "
            f"{100 * growth['p50']:+.0f} / {100 * growth['p99']:+.0f} % "
            f"({100 * _trend([w['p50'] for w in windows]):+.0f} / "
            f"{100 * _trend([w['p99'] for w in windows]):+.0f} %) | <= 10 % |"
        )
    auth = (_load(results, "auth_cost") or {}).get("auth_cost") or {}
    for r in auth.values():
        rows.append(
            f"| authentication, lockstep tick N = {r['agents']} (interleaved, "
            f"{r['repeats']} each) | x{r['tick_cost_ratio']:.2f} "
            f"(CPU x{r['cpu_per_tick_ratio']:.2f}) | <= x1.10 |"
        )
    for r in (_load(results, "tuning") or {}).get("random", []):
        tb, gt = r["tuned"]["broadcasts_per_agent"], r.get("disropt_messages_per_agent")
        if tb is None or not gt:
            continue
        rows.append(
            f"| tuned random N = {r['N']}: broadcasts per agent to 1e-3, 10 unseen initial "
            f"conditions (control updates tuned / untuned) | {tb:.1f} = {tb / gt:.2f}x DISROPT "
            f"gradient tracking ({_fmt(r['tuned']['control_updates_per_agent'], 1)} / "
            f"{_fmt(r['untuned']['control_updates_per_agent'], 1)}) | <= 0.5x, control <= "
            "untuned |"
        )
    rows += mixed_headline((_load(results, "tuning") or {}).get("mixed", []))
    floor = _load(results, "message_floor")
    rows += floor_headline(floor) if floor else []
    tune = (_load(results, "tuning") or {}).get("paper")
    if tune:
        rows.append(
            f"| `{tune['command']}` | {tune['wall_s']:.0f} s, objective "
            f"{tune['objective_to_settle']:.1f} (was {tune['today_file_objective']}) | "
            f"<= {tune['target_wall_s']:.0f} s, <= {tune['today_file_objective']} |"
        )
    return "\n".join([*lines, *rows, ""])


def _replace(text: str, begin: str, end: str, body: str, where: Path) -> str:
    if begin not in text or end not in text:
        raise SystemExit(f"{where}: markers {begin} / {end} not found")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{body}\n{end}{tail}"


def main(argv: list[str] | None = None) -> int:
    """Rewrite the generated part of the README."""
    here = Path(__file__).resolve().parent
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=here / "results")
    ap.add_argument("--readme", type=Path, default=here / "README.md")
    ap.add_argument(
        "--top", type=Path, default=here.parent / "README.md", help="the README with the headline"
    )
    args = ap.parse_args(argv)
    text = args.readme.read_text() if args.readme.exists() else f"# Benchmarks\n\n{BEGIN}\n{END}\n"
    args.readme.write_text(_replace(text, BEGIN, END, render(args.results), args.readme))
    print(f"wrote {args.readme}")
    if args.top.exists() and HEAD_BEGIN in args.top.read_text():
        top = _replace(args.top.read_text(), HEAD_BEGIN, HEAD_END, headline(args.results), args.top)
        args.top.write_text(top)
        print(f"wrote {args.top}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
