"""The ``zenfdi`` command. Every error a user can cause ends in one line on stderr and a non-zero exit."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any, NoReturn

from zenfdi.errors import ZenfdiError

THRESHOLD_MODES = ("paper", "exact", "calibrated")


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad argument is one line: what was expected and what was found."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    overrides: dict[str, Any] = {}
    if getattr(args, "seed", None) is not None:
        overrides["seed"] = args.seed
    if getattr(args, "threshold", None) is not None:
        overrides["thresholds.mode"] = args.threshold
    for item in getattr(args, "set", None) or []:
        if "=" not in item:
            raise ZenfdiError(f"--set: expected FIELD=VALUE (e.g. agents.rate=25) but found {item!r}")
        dotted, raw = item.split("=", 1)
        import yaml

        overrides[dotted] = yaml.safe_load(raw)
    return overrides


def _scenario(args: argparse.Namespace):
    from zenfdi.scenario import load_scenario

    return load_scenario(args.scenario, _overrides(args))


def _print_table(summary: dict[str, Any]) -> None:
    print(f"threshold={summary['threshold']} seed={summary['seed']} runner={summary['runner']}")
    for fault in summary["faults"]:
        delay = fault["delay"]
        detected = ", ".join(f"{i}:{t:.2f}" if t is not None else f"{i}:-" for i, t in fault["detected_by"].items())
        median = f"{delay['median']:.2f} s" if delay["median"] is not None else "-"
        print(f"  robot {fault['robot']} {fault['kind']} from {fault['start']} s: detected by [{detected}], median delay {median}")
    print(f"  false alarms: {len(summary['false_alarms'])}")


# --- commands -------------------------------------------------------------------------------------


def cmd_simulate(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.lockstep import simulate

    scenario = _scenario(args)
    summary = simulate(scenario, Path(args.out), figures=not args.no_figures)
    _print_table(summary)
    print(f"results in {args.out}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.calibrate import calibrate, write_calibration

    scenario = _scenario(args)
    path = Path(args.output) if args.output else (scenario.calibration_path() or Path(args.scenario).with_suffix(".calibration.json"))
    command = "zenfdi calibrate " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    data = calibrate(scenario, runs=args.runs, margin=args.margin, transient=args.transient, command=command)
    write_calibration(data, path)
    print(f"calibration of {scenario.name} over seeds {data['seeds'][0]}..{data['seeds'][-1]} written to {path}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.figures import render_figures

    for path in render_figures(Path(args.results)):
        print(path)
    return 0


def cmd_thresholds(args: argparse.Namespace) -> int:
    """Print steady thresholds of every mode next to each other (what the README's finding quotes)."""
    import numpy as np

    from zenfdi.agents.calibration import thresholds_for

    scenario = _scenario(args)
    count = scenario.robots.count
    table = thresholds_for(scenario, range(count))
    print(f"{scenario.name}: {table.mode} threshold at t={scenario.duration} s (row: observer i, column: target k), m")
    for i in range(count):
        print(f"  {i + 1}: " + " ".join(f"{v:8.3f}" for v in table.values[-1, i]))
    print(f"  min {np.min(table.values[-1]):.3f}  max {np.max(table.values[-1]):.3f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="zenfdi", description="Decentralized observer-based FDI for multi-robot teams over Zenoh.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    def scenario_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("scenario", help="scenario YAML file")
        p.add_argument("--seed", type=int, help="override the scenario seed")
        p.add_argument("--threshold", choices=THRESHOLD_MODES, help="override thresholds.mode")
        p.add_argument("--set", action="append", metavar="FIELD=VALUE", help="override any scenario field (dotted)")

    p = sub.add_parser("simulate", help="deterministic lockstep run on the in-memory bus")
    scenario_args(p)
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("calibrate", help="make the calibration file of the 'calibrated' threshold mode")
    scenario_args(p)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--margin", type=float, default=1.5)
    p.add_argument("--transient", type=float, default=10.0, help="s of initial transient left out")
    p.add_argument("--output", help="calibration file (default: the scenario's thresholds.calibration)")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("plot", help="(re)render the figures of a results folder")
    p.add_argument("results")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("thresholds", help="print the steady thresholds of a scenario")
    scenario_args(p)
    p.set_defaults(func=cmd_thresholds)

    from zenfdi.orchestrator.cli import add_process_commands

    add_process_commands(sub, scenario_args)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ZenfdiError as exc:
        print(f"zenfdi {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"zenfdi {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
