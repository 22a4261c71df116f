"""Commands that run a scenario: ``simulate`` (lockstep), ``run`` (the emulator), ``inject`` (change a
live run) and ``compose`` (a docker-compose file for it)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from zenfdi.cli.common import (
    OneLineParser,
    Subcommands,
    add_endpoint_args,
    add_scenario_args,
    check_endpoint_args,
    format_number,
    scenario_of,
)
from zenfdi.errors import RunError, WireError
from zenfdi.keys import Keys, check_run_id, run_id_from
from zenfdi.shell import StopFlag, install_stop_signals

if TYPE_CHECKING:
    from zenfdi.orchestrator.results import Summary


def print_table(summary: Summary) -> None:
    age = summary.age_bound
    bound = "" if age is None else f" max_age={age.max_age if age.max_age is not None else 'off'} proven={age.proven}"
    print(f"threshold={summary.threshold} seed={summary.seed} runner={summary.runner}{bound}")
    for fault in summary.faults:
        if not fault.observed:
            print(f"  robot {fault.robot} {fault.kind} from {fault.start} s: not observed (the run ended before)")
            continue
        detected = ", ".join(
            f"{i}:{format_number(t)}" if t is not None else f"{i}:-" for i, t in fault.detected_by.items()
        )
        median = f"{fault.delay.median:.2f} s" if fault.delay.median is not None else "-"
        print(
            f"  robot {fault.robot} {fault.kind} from {fault.start} s: detected by [{detected}], median delay {median}"
        )
    for message_fault in summary.message_faults:
        blamed = ", ".join(str(r) for r in message_fault.attributed_to) or "nobody"
        seen = "a communication fault" if message_fault.seen_as_communication_fault else "no communication alarm"
        print(
            f"  robot {message_fault.robot} {message_fault.kind} from {message_fault.start} s (message fault): "
            f"robots blamed: {blamed}; {seen}"
        )
    print(f"  false alarms: {len(summary.false_alarms)}, communication alarms: {len(summary.link_alarms)}")


def cmd_simulate(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.folders import ResultsFolder
    from zenfdi.orchestrator.lockstep import simulate
    from zenfdi.orchestrator.preflight import preflight

    scenario = scenario_of(args)
    age = preflight(scenario, "lockstep")
    folder = ResultsFolder(Path(args.out), args.force, inputs=[Path(args.scenario)])
    if args.check:
        print(
            json.dumps(
                {"scenario": scenario.name, "ticks": scenario.ticks, "max_age": age.max_age, "proven": age.proven}
            )
        )
        return 0
    with folder as work:
        summary = simulate(scenario, work, figures=not args.no_figures)
    print_table(summary)
    print(f"results in {args.out}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from zenfdi.endpoints import loopback_endpoint, reachable_from_here
    from zenfdi.orchestrator.children import NoLauncher, ProcessLauncher
    from zenfdi.orchestrator.folders import ResultsFolder
    from zenfdi.orchestrator.preflight import preflight
    from zenfdi.orchestrator.run import Orchestrator, default_run_id

    check_endpoint_args(args)
    scenario = scenario_of(args)
    run_id = check_run_id(args.run_id) if args.run_id else default_run_id(scenario)
    listen, connect = list(args.listen), list(args.connect)
    if not listen and not connect:
        listen = [loopback_endpoint()]
    mode = "client" if connect else "router"  # with only a listen endpoint we are the router
    age = preflight(scenario, "emulator")  # refused here, as it would be at a real start
    folder = ResultsFolder(Path(args.out), args.force, inputs=[Path(args.scenario)])
    if args.check:
        print(
            json.dumps(
                {
                    "run_id": run_id,
                    "mode": mode,
                    "listen": listen,
                    "connect": connect,
                    "launch": args.launch,
                    "scenario": scenario.name,
                    "max_age": age.max_age,
                    "proven": age.proven,
                }
            )
        )
        return 0
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config

    children = connect or reachable_from_here(listen)
    launcher = (
        ProcessLauncher(children, args.wait, extra_args=("--log-level", args.log_level))
        if args.launch == "all"
        else NoLauncher()
    )
    stop = StopFlag()
    install_stop_signals(stop)
    with folder as work, ZenohBus.open(zenoh_config(mode, listen, connect), args.wait, "for the orchestrator ") as bus:
        orchestrator = Orchestrator(
            scenario,
            work,
            bus,
            launcher,
            run_id,
            stop,
            wait=args.wait,
            figures=not args.no_figures,
            where=f"{mode} on {', '.join(listen or connect)}",
        )
        summary = orchestrator.run()
    print_table(summary)
    print(f"results in {args.out}")
    return exit_code(summary)


ENDED_EARLY = 3  # exit code of a run that ended before its duration without being asked to (a process lost)


def exit_code(summary: Summary) -> int:
    """0: ran to its end; 130: interrupted by Ctrl-C or SIGTERM; 3: ended early (the plant, or an agent
    with ``emulator.on_agent_loss: stop``, was lost), so that campaigns and scripts notice."""
    if summary.interrupted in ("SIGINT", "SIGTERM"):
        return 130
    return ENDED_EARLY if summary.interrupted else 0


def cmd_inject(args: argparse.Namespace) -> int:
    """Talk to a live run: add or end a fault, change a link. The orchestrator validates and answers."""
    from zenfdi import messages as msg
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
    from zenfdi.scenario import parse_yaml

    check_endpoint_args(args)
    keys = Keys(check_run_id(args.run))
    if args.what == "end-fault":
        if not args.value.isdigit():
            raise RunError(f"end-fault: expected a fault index (0, 1, ...) but found {args.value!r}")
        request = msg.InjectRequest(action="end_fault", index=int(args.value))
    else:
        example = "'{robot: 2, kind: stop}'" if args.what == "fault" else "'{from: 1, to: 2, loss: 0.3}'"
        try:
            data = parse_yaml(args.value)
        except yaml.YAMLError as exc:
            raise RunError(
                f"{args.what}: expected a YAML mapping such as {example} but the parser said: "
                f"{str(exc).splitlines()[0]}"
            ) from None
        if not isinstance(data, dict):
            raise RunError(f"{args.what}: expected a YAML mapping such as {example} but found {args.value!r}")
        request = msg.InjectRequest(action=args.what, entry=data)
    with ZenohBus.open(zenoh_config("client", args.listen, args.connect), args.wait, "for inject ") as bus:
        answer = bus.fetch(keys.inject, timeout=args.wait, payload=msg.encode(request))
    if answer is None:
        raise RunError(f"no run {args.run!r} answered on {keys.inject} within {args.wait:.0f} s")
    try:
        reply = msg.decode(msg.InjectAnswer, answer, msg.Expect.process(0))
    except WireError as exc:
        raise RunError(f"the orchestrator's answer: {exc}") from None
    if not reply.ok:
        raise RunError(reply.message)
    print(reply.message)
    return 0


def cmd_compose(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.compose import compose_yaml

    scenario = scenario_of(args)
    run_id = check_run_id(args.run_id or run_id_from(scenario.name))
    text = compose_yaml(scenario, args.scenario, run_id, image=args.image)
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
        print(f"compose file for {scenario.name} written to {args.output}")
    return 0


def add_commands(sub: Subcommands, parent: OneLineParser) -> None:
    p = sub.add_parser("simulate", help="deterministic lockstep run on the in-memory bus", parents=[parent])
    add_scenario_args(p)
    p.add_argument("--out", required=True, help="results folder (new or empty; see --force)")
    p.add_argument("--force", action="store_true", help="replace a non-empty --out once the new results are complete")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument(
        "--check", action="store_true", help="validate the scenario and --out, print what would run, and exit"
    )
    p.set_defaults(func=cmd_simulate, prefix="")

    p = sub.add_parser("run", help="the emulator: one process per robot over Zenoh (the main job)", parents=[parent])
    add_scenario_args(p)
    p.add_argument("--out", required=True, help="results folder (new or empty; see --force)")
    p.add_argument("--force", action="store_true", help="replace a non-empty --out once the new results are complete")
    p.add_argument("--run-id", help="run id used in every key (default: scenario name and time)")
    p.add_argument(
        "--launch", choices=("all", "none"), default="all", help="none: wait for processes started elsewhere"
    )
    p.add_argument("--no-figures", action="store_true")
    add_endpoint_args(p)
    p.set_defaults(func=cmd_run, prefix="orchestrator")

    p = sub.add_parser("inject", help="add or end a fault, or change a link, in a live run", parents=[parent])
    p.add_argument("--run", required=True, help="run id of the live run")
    p.add_argument("what", choices=("fault", "end-fault", "link"))
    p.add_argument(
        "value",
        help="fault: YAML entry as in a scenario (start defaults to now); end-fault: its index; "
        "link: YAML {from: j, to: i, <link settings>}",
    )
    add_endpoint_args(p, wait=5.0)
    p.set_defaults(func=cmd_inject, prefix="")

    p = sub.add_parser("compose", help="write a docker-compose file for a scenario", parents=[parent])
    add_scenario_args(p)
    p.add_argument("--output", default="docker-compose.yml", help="file to write, or - for stdout")
    p.add_argument("--run-id", help="run id (default: the scenario name)")
    p.add_argument("--image", default="zenfdi:latest")
    p.set_defaults(func=cmd_compose, prefix="")
