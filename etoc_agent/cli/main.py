"""``etoc`` command line: ``simulate``, ``audit``, ``compare`` over the ROS-free core;
``inspect``, ``plot``, ``report`` over a recorded bag or a ``simulate --out`` folder;
``recover`` for a bag whose recorder was killed.

Conventions, as Unix tools have them: every expected failure (``EtocError``, YAML errors,
unreadable file) becomes one line ``etoc: error: <message>`` on stderr and exit status 2,
never a traceback; output into a closed pipe (``etoc inspect BAG | head``) ends the
command quietly (SIGPIPE's default action); ``etoc --version`` prints the version.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from etoc_agent.atomic import write_atomic
from etoc_agent.cli import tune_args
from etoc_agent.cli.progress import progress
from etoc_plant_sim.errors import EtocError, ScenarioError

if TYPE_CHECKING:
    from etoc_plant_sim.scenario import Scenario

# The core's numerics (sympy, scipy: 1.6 s of imports) are imported by the commands that
# use them, so that ``etoc keys``, ``inspect`` and ``--help`` start in a fraction of that.

__all__ = ["EXIT_ERROR", "build_parser", "main", "version"]

EXIT_ERROR = 2

Command = Callable[[argparse.Namespace], int]
_COMMANDS: dict[str, Command] = {}


def _command(name: str) -> Callable[[Command], Command]:
    def register(fn: Command) -> Command:
        _COMMANDS[name] = fn
        return fn

    return register


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


class _Parser(argparse.ArgumentParser):
    """Usage errors are bad input too: one line, exit status 2 (``--help`` shows usage)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_ERROR, f"{self.prog}: error: {message}\n")


class _Version(argparse.Action):
    """``--version``, looked up only when asked (reading package metadata is file I/O)."""

    def __init__(self, option_strings: list[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # type: ignore[override]
        print(f"etoc {version()}")
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser; add a subcommand with a subparser plus ``@_command(name)``."""
    parser = _Parser(prog="etoc", description="event-triggered optimal consensus")
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run the in-process twin on a scenario")
    sim.add_argument("scenario", help="scenario YAML file")
    sim.add_argument("--duration", type=_positive, help="override params.duration (s)")
    sim.add_argument("--h", type=_positive, help="override params.h, the tick (s)")
    sim.add_argument(
        "--out", type=Path, help="directory for events.csv, trajectory.csv, summary.json"
    )
    sim.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ins = sub.add_parser("inspect", help="summarise a bag recorded by scripts/launch.sh")
    ins.add_argument("bag", help="bag directory (or its .mcap file)")
    ins.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ins.add_argument(
        "--twin",
        action="store_true",
        help="also run the in-process twin on the recorded scenario and compare the counts",
    )
    ins.add_argument(
        "--csv", type=Path, metavar="DIR", help="also write one CSV per topic into DIR"
    )
    rec = sub.add_parser(
        "recover", help="make a bag cut short by a killed recorder valid and indexed again"
    )
    rec.add_argument("bag", help="bag directory (or its .mcap file)")
    source_help = "bag directory (or its .mcap file, or launch.sh's --out) or simulate --out folder"
    plo = sub.add_parser("plot", help="figures of a recorded or twin run (PNG, paper column)")
    plo.add_argument("source", help=source_help)
    plo.add_argument("--out", type=Path, required=True, help="directory for the PNG files")
    rep = sub.add_parser("report", help="report.md with figures, audit, counts vs the baseline")
    rep.add_argument("source", help=source_help)
    rep.add_argument("--out", type=Path, required=True, help="directory for report.md and figures")
    cmp_ = sub.add_parser("compare", help="the twin in all four trigger modes, one table")
    cmp_.add_argument("scenario", help="scenario YAML file")
    cmp_.add_argument("--duration", type=_positive, help="override params.duration (s)")
    cmp_.add_argument("--h", type=_positive, help="override params.h, the tick (s)")
    cmp_.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    aud = sub.add_parser("audit", help="check Assumptions 1-3 and Lemma 1 / Theorem 1 conditions")
    aud.add_argument("scenario", help="scenario YAML file")
    aud.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    tune_args.add_parser(sub)
    keys = sub.add_parser(
        "keys", help="make a keystore for a scenario: a private key per agent and the supervisor"
    )
    keys.add_argument("scenario", help="scenario YAML file (its agent ids)")
    what = keys.add_mutually_exclusive_group(required=True)
    what.add_argument("--out", help="keystore directory to create (must not exist)")
    what.add_argument(
        "--check", metavar="DIR", help="check that DIR holds every key the scenario's run needs"
    )
    what.add_argument(
        "--links",
        metavar="DIR",
        help="derive run --run-id's link keys from --keystore into DIR, one 0600 file per "
        "--group (checks the keys as --check does)",
    )
    keys.add_argument("--keystore", metavar="DIR", help="with --links: the keystore")
    keys.add_argument("--run-id", help="with --links: the run's id")
    keys.add_argument(
        "--group",
        dest="groups",
        action="append",
        default=[],
        metavar="IDS",
        help="with --links: the agent ids of one process (1,2,3); the file is <first id>.links",
    )
    keys.add_argument(
        "--for",
        dest="hosts",
        action="append",
        default=[],
        metavar="WHO=DIR",
        help="with --check or --links: WHO's keys (supervisor, or agent ids 1,2) are in DIR",
    )
    sub.add_parser("schema", help="print the JSON Schema of the scenario format")
    new = sub.add_parser("new", help="write a commented N-agent starter scenario")
    new.add_argument("n", help="number of agents (2 to 16)")
    new.add_argument("--out", type=Path, help="write here (default: stdout); never overwrites")
    return parser


def version() -> str:
    """The installed package's version (pyproject.toml's)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("etoc")
    except PackageNotFoundError:
        return "unknown"


def _load(path: str) -> Scenario:
    from etoc_plant_sim.scenario import load_scenario

    return load_scenario(path)


def _fmt_interval(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


@_command("simulate")
def _cmd_simulate(args: argparse.Namespace) -> int:
    from etoc_agent.records.twin_folder import write_twin_folder
    from etoc_plant_sim.twin import run_twin

    sc = _load(args.scenario).with_overrides(args.duration, args.h)
    bar = progress("etoc simulate", "tick", quiet=args.json)
    record = args.out is not None
    try:
        result = run_twin(
            sc,
            progress=bar.at if bar else None,
            sample_every=1 if record else 0,
            record_events=record,
        )
    finally:
        if bar:
            bar.close()
    if args.out is not None:
        write_twin_folder(result, args.out, sc, args.scenario)
    summary = result.summary()
    if args.json:
        print(json.dumps(summary))
        return 0
    print(
        f"scenario {summary['scenario']}: y* = {summary['y_star']:.12g}, "
        f"t_final = {summary['t_final']:g} s, max |y_i - y*| = {summary['max_abs_error']:.3g}"
    )
    print(
        f"{'agent':>5} {'comm':>7} {'control':>8} {'y':>14} {'z':>14} "
        f"{'min dt comm':>12} {'min dt ctrl':>12}"
    )
    for a in summary["agents"]:
        print(
            f"{a['id']:>5} {a['comm_events']:>7} {a['control_events']:>8} {a['y']:>14.8g} "
            f"{a['z']:>14.8g} {_fmt_interval(a['min_comm_interval']):>12} "
            f"{_fmt_interval(a['min_control_interval']):>12}"
        )
    if args.out is not None:
        print(f"wrote {args.out}/events.csv, trajectory.csv, summary.json, run.json")
    return 0


def _print_event_rate(rate: dict) -> None:
    """The events per window (the steady state shows), one line per window."""
    print(
        f"events per {rate['window_s']:g} s window (team-wide; largest share of one agent's ticks):"
    )
    for w in rate["windows"]:
        print(
            f"  {w['t0']:8.4g}-{w['t1']:<8.4g} s  broadcasts {w['broadcasts']:>6} "
            f"({100 * w['broadcasts_max_share']:5.1f} %)  control updates "
            f"{w['control_updates']:>6} ({100 * w['control_updates_max_share']:5.1f} %)"
        )


@_command("inspect")
def _cmd_inspect(args: argparse.Namespace) -> int:
    from etoc_agent.records.inspect import (
        health_lines,
        inspect_summary,
        realtime_line,
        restart_lines,
    )
    from etoc_agent.records.plants import plant_lines
    from etoc_agent.records.reader import read_bag

    rec = read_bag(args.bag)
    summary = inspect_summary(rec)
    if args.csv is not None:
        from etoc_agent.records.frames import export_csv, from_recording

        export_csv(from_recording(rec), args.csv)
    twin = None
    if args.twin:
        from etoc_plant_sim.twin import run_twin

        run = rec.run
        twin = run_twin(
            _load(run["scenario_file"]),
            duration=run["duration"],
            h=run["h"],
            sample_every=0,
            record_events=False,
        ).summary()
        summary["twin"] = twin
    if args.json:
        print(json.dumps(summary))
        return 0
    print(
        f"bag {args.bag}: scenario {summary['scenario']}, clock {summary['clock_mode']}, "
        f"ended {summary['ended']} ({summary['detail']})"
    )
    error = summary["max_abs_error"]
    print(
        f"y* = {summary['y_star']:.12g}, t_final = {summary['t_final']:g} s, max |y_i - y*| = "
        + ("-" if error is None else f"{error:.3g}")
    )
    twin_agents = {a["id"]: a for a in twin["agents"]} if twin else {}
    header = f"{'agent':>5} {'broadcasts':>10} {'controls':>9} {'y':>14} {'z':>14}"
    print(header + (f" {'twin bc':>8} {'twin ctl':>8} {'same':>5}" if twin else ""))
    for a in summary["agents"]:
        y = "-" if a["y"] is None else f"{a['y']:.8g}"
        z = "-" if a["z"] is None else f"{a['z']:.8g}"
        row = f"{a['id']:>5} {a['comm_events']:>10} {a['control_events']:>9} {y:>14} {z:>14}"
        if twin:
            t = twin_agents[a["id"]]
            same = (t["comm_events"], t["control_events"]) == (
                a["comm_events"],
                a["control_events"],
            )
            row += f" {t['comm_events']:>8} {t['control_events']:>8} {'yes' if same else 'NO':>5}"
        print(row)
    ticks = round(summary["t_final"] / rec.run["h"]) + 1 if summary["t_final"] else 0
    if ticks and summary["agents"]:
        share = {
            kind: [100 * a[kind] / ticks for a in summary["agents"]]
            for kind in ("comm_events", "control_events")
        }
        print(
            f"share of the {ticks} ticks: broadcasts {min(share['comm_events']):.1f}-"
            f"{max(share['comm_events']):.1f} %, control updates "
            f"{min(share['control_events']):.1f}-{max(share['control_events']):.1f} %"
        )
    controls = {a["id"]: a["control_events"] for a in summary["agents"]}
    for line in plant_lines({a["id"]: a["plant"] for a in summary["agents"]}, controls):
        print(line)
    line = realtime_line(summary["realtime"])
    if line:
        print(line)
    for line in restart_lines(summary["restarts"]):
        print(line)
    for line in health_lines(summary["health"], summary["discovery"]):
        print(line)
    if summary["overloaded"]:
        print(f"OVERLOADED: {summary['overloaded'].removeprefix('overloaded: ')}")
    _print_event_rate(summary["event_rate"])
    print("messages per topic:")
    for topic, count in summary["topics"].items():
        print(f"  {topic:<28} {count:>7}")
    recovered = summary["recovered"]
    if not summary["file_complete"]:
        print("the recording was cut short: this is what it holds up to its last chunk")
    elif recovered:
        print(
            f"recovered by etoc recover: {recovered['messages']} messages "
            f"({recovered['complete_chunks']} complete chunks, "
            f"{recovered['torn_chunk_messages']} from a torn last chunk), "
            f"{recovered['lost_bytes']} bytes lost"
        )
    auth = summary["authenticated"]
    print(
        "messages: "
        + {
            True: "authenticated",
            False: "NOT authenticated",
            None: "recorded before authentication",
        }[auth]
    )
    for doubt in summary["suspicions"]:
        print(f"NOT CLEAN: {doubt}")
    if args.csv is not None:
        print(f"wrote one CSV per topic into {args.csv}")
    return 0


@_command("keys")
def _cmd_keys(args: argparse.Namespace) -> int:
    from etoc_agent.runtime.keys import SUPERVISOR_ID, load_keystore, make_keystore
    from etoc_plant_sim.scenario_yaml import agent_ids

    ids = agent_ids(args.scenario)
    if args.links:
        return _write_links(args, ids)
    if args.check:
        where = _key_folders(args, ids, args.check)
        for folder in sorted(set(where.values())):
            mine = [p for p, f in where.items() if f == folder]
            load_keystore(folder, mine, [SUPERVISOR_ID, *ids])
        print(f"keystore {args.check}: the supervisor's and agents {ids}' keys match the roster")
        return 0
    out = make_keystore(Path(args.scenario).stem, ids, args.out)
    print(
        f"keystore {out}: roster.json (public) and {len(ids) + 1} private keys (mode 0600); "
        "copy roster.json and a host's own agent_<i>.key files to each host"
    )
    return 0


def _key_folders(args: argparse.Namespace, ids: list[int], default: str) -> dict[int, str]:
    """Which keystore copy holds each principal's private key (``--for WHO=DIR``)."""
    from etoc_agent.runtime.keys import SUPERVISOR_ID

    where = {p: default for p in [SUPERVISOR_ID, *ids]}
    for spec in args.hosts:
        who, _, folder = spec.partition("=")
        for name in who.split(","):
            principal = SUPERVISOR_ID if name == "supervisor" else int(name)
            if principal not in where:
                raise EtocError(f"--for {spec}: {name} is not in {args.scenario}")
            where[principal] = folder
    return where


def _write_links(args: argparse.Namespace, ids: list[int]) -> int:
    """``etoc keys --links``: each process's link keys, agreed here and not in the agents."""
    from etoc_agent.runtime.keys import SUPERVISOR_ID, load_keystore, write_link_file
    from etoc_plant_sim.scenario_yaml import edge_pairs

    if not args.keystore or not args.run_id or not args.groups:
        raise EtocError("--links: needs --keystore, --run-id and at least one --group")
    peers: dict[int, set[int]] = {i: {SUPERVISOR_ID} for i in ids}
    for j, i in edge_pairs(args.scenario):
        if i in peers and j in peers:
            peers[i].add(j)
            peers[j].add(i)
    where = _key_folders(args, ids, args.keystore)
    out = Path(args.links)
    out.mkdir(mode=0o700, parents=True, exist_ok=True)
    for text in args.groups:
        try:
            group = [int(part) for part in text.split(",")]
        except ValueError:
            raise EtocError(f"--group {text}: expected agent ids like 1,2,3") from None
        if unknown := [i for i in group if i not in peers]:
            raise EtocError(f"--group {text}: agent {unknown[0]} is not in {args.scenario}")
        store = load_keystore(where[group[0]], group, [SUPERVISOR_ID, *ids])
        write_link_file(store, args.run_id, group, peers, out / f"{group[0]}.links")
    print(f"link keys of run {args.run_id} for {len(args.groups)} processes in {out}")
    return 0


@_command("recover")
def _cmd_recover(args: argparse.Namespace) -> int:
    from etoc_agent.records.recover import recover

    done = recover(args.bag)
    if done.reindexed_only:
        print(f"{done.path}: intact ({done.messages} messages): metadata.yaml regenerated")
        return 0
    print(
        f"{done.path}: recovered {done.messages} messages ({done.complete_chunks} complete "
        f"chunks, {done.torn_chunk_messages} from a torn last chunk, {done.lost_bytes} bytes "
        f"lost); ended {done.ended}: {done.detail}"
    )
    return 0


@_command("plot")
def _cmd_plot(args: argparse.Namespace) -> int:
    from etoc_agent.cli.report import plot

    written = plot(args.source, args.out)
    print(f"wrote {', '.join(p.name for p in written)} into {args.out}")
    return 0


@_command("report")
def _cmd_report(args: argparse.Namespace) -> int:
    from etoc_agent.cli.report import report

    path = report(args.source, args.out)
    print(f"wrote {path}, report.json, the figures and csv/ into {args.out}")
    return 0


def _fmt_per_agent(values: list) -> str:
    return " / ".join(str(v) for v in values)


def _fmt_time(x: float | None) -> str:
    return "not reached" if x is None else f"{x:.4g}"


@_command("compare")
def _cmd_compare(args: argparse.Namespace) -> int:
    from etoc_plant_sim.metrics import compare_modes

    bar = progress("etoc compare", "tick", quiet=args.json)
    try:
        table = compare_modes(
            _load(args.scenario),
            args.duration,
            args.h,
            progress=(lambda label, k, n: bar.at(k, n, label)) if bar else None,
        )
    finally:
        if bar:
            bar.close()
    if args.json:
        print(json.dumps(table))
        return 0
    ids = "/".join(str(i) for i in table["agent_ids"])
    print(
        f"scenario {table['scenario']}: y* = {table['y_star']:.12g}, h = {table['h']:g} s, "
        f"{table['duration']:g} s, periodic baseline {table['baseline_per_agent']} events per agent"
    )
    rows = [
        (
            "communication",
            "control",
            f"broadcasts ({ids})",
            f"control updates ({ids})",
            "max|y-y*|",
            "t to 1e-3 (s)",
        )
    ]
    for m in table["modes"]:
        rows.append(
            (
                m["communication"],
                m["control"],
                _fmt_per_agent([a["broadcasts"] for a in m["agents"]]),
                _fmt_per_agent([a["control_updates"] for a in m["agents"]]),
                f"{m['max_abs_error']:.3g}",
                _fmt_time(m["time_to_0.001"]),
            )
        )
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    for r in rows:
        print(
            "  ".join(
                cell.ljust(w) if c < 2 else cell.rjust(w)
                for c, (cell, w) in enumerate(zip(r, widths, strict=True))
            ).rstrip()
        )
    return 0


@_command("tune")
def _cmd_tune(args: argparse.Namespace) -> int:
    from etoc_plant_sim.kernels import pin_for_search

    pinned = pin_for_search()  # before numpy loads: the same result on every AVX2 CPU
    from etoc_agent.cli import tune_cmd

    return tune_cmd.run(args, args.argv[1:], pinned)


@_command("audit")
def _cmd_audit(args: argparse.Namespace) -> int:
    from etoc_plant_sim.audit import audit

    report = audit(_load(args.scenario))
    if args.json:
        print(json.dumps(report.to_dict()))
        return 0
    lo, hi = report.interval
    print(f"audit of {report.scenario} (Assumption 1 sampled on [{lo:.6g}, {hi:.6g}])")
    for c in report.conditions:
        print(f"{'holds' if c.holds else 'FAILS':>5}  {c.name}: {c.detail}")
    failing = report.failing()
    print(f"{len(report.conditions) - len(failing)} hold, {len(failing)} fail")
    return 0


@_command("schema")
def _cmd_schema(args: argparse.Namespace) -> int:
    from etoc_plant_sim.schema import SCENARIO_SCHEMA

    print(json.dumps(SCENARIO_SCHEMA, indent=2))
    return 0


@_command("new")
def _cmd_new(args: argparse.Namespace) -> int:
    from etoc_plant_sim.template import MAX_TEMPLATE_AGENTS, starter_scenario

    try:
        n = int(args.n)
    except ValueError:
        n = -1
    if not 2 <= n <= MAX_TEMPLATE_AGENTS:
        raise ScenarioError(
            f"etoc new: N: expected an integer 2..{MAX_TEMPLATE_AGENTS}, got {args.n!r}"
        )
    text = starter_scenario(n)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    if args.out.exists():
        raise ScenarioError(f"etoc new: --out {args.out}: exists; not overwritten")
    write_atomic(args.out, text)  # whole or not at all
    print(f"wrote {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``etoc``; returns the exit status."""
    if argv is None and hasattr(signal, "SIGPIPE"):
        # As Unix tools do: a reader that goes away (``| head``) ends us quietly.
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (one line, status 2) and --help (status 0)
        return int(exc.code or 0)
    args.argv = argv
    try:
        return _COMMANDS[args.command](args)
    except (EtocError, yaml.YAMLError, OSError) as exc:
        message = " ".join(str(exc).split())
        print(f"etoc: error: {message}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
