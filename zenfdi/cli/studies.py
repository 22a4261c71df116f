"""Commands that study scenarios and results: ``calibrate``, ``thresholds``, ``plot``, ``export``, ``campaign``."""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
from pathlib import Path

from zenfdi.cli.common import OneLineParser, Subcommands, add_scenario_args, scenario_of
from zenfdi.errors import RunError


def cmd_calibrate(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.campaign.calibrate import calibrate, write_calibration

    scenario = scenario_of(args)
    default = scenario.calibration_path() or Path(args.scenario).with_suffix(".calibration.json")
    path = Path(args.output) if args.output else default
    command = "zenfdi calibrate " + " ".join(shlex.quote(a) for a in args.argv[1:])
    data = calibrate(scenario, runs=args.runs, margin=args.margin, transient=args.transient, command=command)
    write_calibration(data, path)
    print(f"calibration of {scenario.name} over seeds {data['seeds'][0]}..{data['seeds'][-1]} written to {path}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.foxglove.export import export

    written = export(Path(args.results), Path(args.output) if args.output else None, args.start)
    print(f"wrote {written}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.analysis.figures import render_figures

    written = render_figures(Path(args.results))
    if not written:
        print(f"no figures: {args.results}/traces holds no trace to draw")
        return 0
    print(f"{len(written)} figures written to {written[0].parent}: " + ", ".join(p.name for p in written))
    return 0


def cmd_thresholds(args: argparse.Namespace) -> int:
    """The largest admissible max_age for the scenario's graph and gains, the age bound the scenario
    asks for, and the steady thresholds of its mode at that bound (what the README quotes)."""
    import numpy as np

    from zenfdi.agents.thresholds.age import admissible_lags, admit, widest_window_lags
    from zenfdi.agents.thresholds.tables import thresholds_for

    scenario = scenario_of(args)
    runner = args.runner
    largest = admissible_lags(scenario)
    print(
        f"{scenario.name}: largest admissible max_age {(largest + 1) * scenario.agent_dt:g} s "
        f"({largest + 1} agent periods of {scenario.agent_dt:g} s; graph, k_o = {scenario.agents.k_o:g})"
    )
    age = admit(scenario, runner)
    if age.max_age is None:
        print(f"  max_age: off ({age.note})")
    else:
        print(f"  max_age on the {runner}: {age.max_age:g} s ({age.requested}: {age.reason}); proven: {age.proven}")
        if age.note:
            print(f"  {age.note}")
        widest = widest_window_lags(scenario, age.lags)
        dt = scenario.agent_dt
        print(
            f"  widest admissible lag window above the base lag {age.ages(age.lags):g} s (fixed-lag reception): "
            f"{widest * dt:g} s ({widest} agent periods); in use: {age.window * dt:g} s"
        )
    count = scenario.robots.count
    table = thresholds_for(scenario, range(count), age)
    kind = "discrete-time, age-aware" if age.proven else "instant communication"
    print(f"{table.mode} threshold ({kind}) at t={scenario.duration} s (row: observer i, column: target k), m")
    for i in range(count):
        print(f"  {i + 1}: " + " ".join(f"{v:8.3f}" for v in table.values[-1, i]))
    print(f"  min {np.min(table.values[-1]):.3f}  max {np.max(table.values[-1]):.3f}")
    from zenfdi.agents.accommodation.reduced import surviving_exclusions

    survives = surviving_exclusions(scenario)
    cut = [k for k in range(1, count + 1) if k not in survives]
    print(
        f"single exclusions the graph survives (strongly connected without the robot): "
        f"{', '.join(map(str, survives)) or 'none'}"
        + (f"; without any of {', '.join(map(str, cut))} it is not (accommodation halts instead)" if cut else "")
    )
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.campaign.runner import run_campaign
    from zenfdi.orchestrator.campaign.spec import CampaignInterrupted, load_campaign

    if args.jobs is not None and args.jobs < 1:
        raise RunError(f"--jobs: expected at least 1 but found {args.jobs}")
    if args.scheduler and args.jobs is not None:
        raise RunError("--jobs: expected no --jobs with --scheduler (the workers' resources set how many run at once)")
    if not args.scheduler and not args.traces:
        raise RunError("--no-traces: expected with --scheduler (it keeps the traces on the workers) but found none")
    if args.check:
        spec, runs = load_campaign(Path(args.campaign), args.runner)
        print(f"campaign {spec.name}: {len(runs)} runs valid")
        return 0
    if not args.out:
        raise RunError("--out: expected the campaign folder but found none")
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM stops a campaign like Ctrl-C
    try:
        result = run_campaign(
            Path(args.campaign),
            Path(args.out),
            runner=args.runner,
            jobs=args.jobs,
            scheduler=args.scheduler,
            traces=args.traces,
        )
    except CampaignInterrupted as exc:
        print(f"zenfdi campaign: {exc}", file=sys.stderr)
        return 130
    out = Path(args.out)
    print(
        f"{result.runs} runs ({result.ran} run now), {len(result.failures)} failed; "
        f"report in {out / 'report.md'}, table in {out / 'campaign.csv'}"
    )
    return 1 if result.failures else 0


def add_commands(sub: Subcommands, parent: OneLineParser) -> None:
    p = sub.add_parser(
        "calibrate", help="make the calibration file of the 'calibrated' threshold mode", parents=[parent]
    )
    add_scenario_args(p)
    p.add_argument("--runs", type=int, default=5, help="fault-free lockstep runs")
    p.add_argument("--margin", type=float, default=1.5, help="multiplier of the largest residual seen")
    p.add_argument("--transient", type=float, default=10.0, help="s of initial transient left out")
    p.add_argument("--output", help="calibration file (default: the scenario's thresholds.calibration)")
    p.set_defaults(func=cmd_calibrate, prefix="")

    p = sub.add_parser("plot", help="(re)render the figures of a results folder", parents=[parent])
    p.add_argument("results", help="results folder of zenfdi simulate or run")
    p.set_defaults(func=cmd_plot, prefix="")

    p = sub.add_parser("export", help="write the run.mcap of a results folder (Foxglove, Lichtblick)", parents=[parent])
    p.add_argument("results", help="results folder of zenfdi simulate or run")
    p.add_argument("--output", help="file to write (default: RESULTS/run.mcap)")
    p.add_argument(
        "--start", type=float, help="wall-clock time of t = 0, epoch s (default: when scenario.yaml was written)"
    )
    p.set_defaults(func=cmd_export, prefix="")

    p = sub.add_parser(
        "thresholds", help="print the largest admissible max_age and the steady thresholds", parents=[parent]
    )
    add_scenario_args(p)
    p.add_argument("--runner", choices=("lockstep", "emulator"), default="lockstep", help="whose derived max_age")
    p.set_defaults(func=cmd_thresholds, prefix="")

    p = sub.add_parser("campaign", help="run a grid of scenario sweeps x seeds and report", parents=[parent])
    p.add_argument("campaign", help="campaign YAML file")
    p.add_argument("--out", help="campaign folder (rerun to resume); required unless --check")
    p.add_argument("--runner", choices=("emulator", "lockstep"), help="override the campaign's runner")
    p.add_argument(
        "--jobs",
        type=int,
        help="local runs at once (default: the machine's cores for lockstep runs, 1 for the emulator)",
    )
    p.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler's workers instead of locally"
    )
    p.add_argument(
        "--no-traces",
        dest="traces",
        action="store_false",
        help="with --scheduler: bring back summary and alarms only, no traces or run.mcap (margin sweep needs traces)",
    )
    p.add_argument("--check", action="store_true", help="validate every run and exit")
    p.set_defaults(func=cmd_campaign, prefix="")
