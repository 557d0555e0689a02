"""``etoc`` command line: ``simulate`` and ``audit`` over the ROS-free core.

Every expected failure (``EtocError``, YAML errors, unreadable file) becomes one line
``etoc: error: <message>`` on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import yaml

from etoc_plant_sim.audit import audit
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.scenario import Scenario, load_scenario
from etoc_plant_sim.twin import TwinResult, run_twin

__all__ = ["EXIT_ERROR", "build_parser", "main", "write_outputs"]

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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser; add a subcommand with a subparser plus ``@_command(name)``."""
    parser = argparse.ArgumentParser(prog="etoc", description="event-triggered optimal consensus")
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
    aud = sub.add_parser("audit", help="check Assumptions 1-3 and Lemma 1 / Theorem 1 conditions")
    aud.add_argument("scenario", help="scenario YAML file")
    aud.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    return parser


def _load(path: str) -> Scenario:
    return load_scenario(path)


def write_outputs(result: TwinResult, out: Path) -> None:
    """Write events.csv, trajectory.csv, summary.json atomically (temp dir, then rename)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        with open(tmp / "events.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["tick", "t", "agent", "kind", "z", "v", "u"])
            for e in result.events:
                w.writerow(
                    [
                        e["tick"],
                        repr(e["t"]),
                        e["agent"],
                        e["kind"],
                        repr(e["z"]),
                        repr(e["v"]),
                        repr(e["u"]),
                    ]
                )
        nx = max((len(r["x"]) for r in result.trajectory), default=0)
        with open(tmp / "trajectory.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(
                ["tick", "t", "agent", *[f"x{k + 1}" for k in range(nx)], "y", "z", "v", "u"]
            )
            for r in result.trajectory:
                xs = [repr(q) for q in r["x"]] + [""] * (nx - len(r["x"]))
                w.writerow(
                    [
                        r["tick"],
                        repr(r["t"]),
                        r["agent"],
                        *xs,
                        repr(r["y"]),
                        repr(r["z"]),
                        repr(r["v"]),
                        repr(r["u"]),
                    ]
                )
        (tmp / "summary.json").write_text(json.dumps(result.summary(), indent=2) + "\n")
        if out.exists():
            backup = out.with_name(f".{out.name}.old")
            shutil.rmtree(backup, ignore_errors=True)
            os.replace(out, backup)
            os.replace(tmp, out)
            shutil.rmtree(backup, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _progress_printer() -> Callable[[int, int], None]:
    def show(k: int, n: int) -> None:
        sys.stderr.write(f"\retoc: tick {k}/{n} ({100 * k // max(n, 1)}%)")
        if k == n:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def _fmt_interval(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


@_command("simulate")
def _cmd_simulate(args: argparse.Namespace) -> int:
    sc = _load(args.scenario)
    progress = _progress_printer() if (not args.json and sys.stderr.isatty()) else None
    record = args.out is not None
    result = run_twin(
        sc,
        duration=args.duration,
        h=args.h,
        progress=progress,
        sample_every=1 if record else 0,
        record_events=record,
    )
    if args.out is not None:
        write_outputs(result, args.out)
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
        print(f"wrote {args.out}/events.csv, trajectory.csv, summary.json")
    return 0


@_command("inspect")
def _cmd_inspect(args: argparse.Namespace) -> int:
    from .recording import inspect_summary, read_bag

    summary = inspect_summary(read_bag(args.bag))
    twin = None
    if args.twin:
        run = read_bag(args.bag).run
        twin = run_twin(
            load_scenario(run["scenario_file"]),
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
    print("messages per topic:")
    for topic, count in summary["topics"].items():
        print(f"  {topic:<28} {count:>7}")
    if not summary["file_complete"]:
        print("the recording was cut short: this is what it holds up to its last chunk")
    return 0


@_command("audit")
def _cmd_audit(args: argparse.Namespace) -> int:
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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``etoc``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except (EtocError, yaml.YAMLError, OSError) as exc:
        message = " ".join(str(exc).split())
        print(f"etoc: error: {message}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
