"""Commands that run a scenario: ``simulate`` (lockstep), ``run`` (the emulator), ``inject`` (change a
live run), ``compose`` (a docker-compose file for it) and ``acl`` (its access control)."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from zenfdi.access import DEFAULT_ROUTER, INJECT, TLS_MODES, Mesh
from zenfdi.cli.common import (
    OneLineParser,
    Subcommands,
    add_endpoint_args,
    add_scenario_args,
    add_security_args,
    check_endpoint_args,
    format_number,
    scenario_of,
)
from zenfdi.deployment import login_for, read_acl, tls_files, write_acl
from zenfdi.errors import RunError, WireError
from zenfdi.wire.keys import Keys, check_run_id, run_id_from

if TYPE_CHECKING:
    from zenfdi.orchestrator.results.summary import Summary

log = logging.getLogger(__name__)


def print_table(summary: Summary) -> None:
    age = summary.age_bound
    bound = (
        "" if age is None else f" max_age={'off' if age.max_age is None else f'{age.max_age:g}'} proven={age.proven}"
    )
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
    held = [a for a in summary.false_alarms if a.premise_held]
    premise = (
        f" ({len(held)} with the premise of the proof held)" if summary.age_bound and summary.age_bound.proven else ""
    )
    print(f"  false alarms: {len(summary.false_alarms)}{premise}, communication alarms: {summary.link_alarm_count}")
    guarantee = summary.guarantee
    if guarantee is not None:
        print(
            f"  guarantee: outside in {guarantee.outside_fraction:.2%} of ticks (restored {guarantee.restored} times); "
            f"ticks beyond the bound {guarantee.violation_fraction:.2%}, expected from the loss model "
            f"{guarantee.expected_violation_fraction:.2%}"
        )


def cmd_simulate(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.foxglove.outlets import start_live
    from zenfdi.orchestrator.lockstep.runner import simulate
    from zenfdi.orchestrator.run.folders import ResultsFolder
    from zenfdi.orchestrator.run.footprint import describe as describe_footprint
    from zenfdi.orchestrator.run.footprint import estimate
    from zenfdi.orchestrator.run.preflight import preflight

    scenario = scenario_of(args)
    age = preflight(scenario, "lockstep", Path(args.out))
    folder = ResultsFolder(Path(args.out), args.force, inputs=[Path(args.scenario)])
    if args.check:
        bound = {"max_age": age.max_age, "proven": age.proven}
        need = describe_footprint(estimate(scenario, "lockstep", age))
        print(json.dumps({"scenario": scenario.name, "ticks": scenario.ticks, **bound, **need}))
        return 0
    with contextlib.ExitStack() as stack:
        live = start_live(stack, args.live, scenario.robots.count)
        work = stack.enter_context(folder)
        mcap = False if args.no_mcap else None
        summary = simulate(scenario, work, figures=not args.no_figures, age=age, mcap=mcap, live=live, pace=args.pace)
    print_table(summary)
    print(f"results in {args.out}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """The emulator: the options become a :class:`RunPlan` (the deployment policy lives there)."""
    from zenfdi.orchestrator.run.plan import RunOptions, RunPlan

    check_endpoint_args(args)
    scenario = scenario_of(args)
    same = (
        "listen",
        "connect",
        "wait",
        "launch",
        "run_id",
        "acl",
        "no_acl",
        "credentials",
        "tls",
        "force",
        "log_level",
        "live",
    )
    given = {name: getattr(args, name) for name in same}
    figures, mcap = not args.no_figures, not args.no_mcap
    options = RunOptions(Path(args.scenario), Path(args.out), figures=figures, mcap=mcap, **given)
    plan = RunPlan.build(scenario, options)
    if args.check:
        print(json.dumps(plan.describe()))
        return 0
    summary = plan.run()
    args.exit_at_once = plan.stopped_by_user  # the user wants out: no interpreter teardown
    print_table(summary)
    print(f"results in {args.out}")
    return run_exit_code(summary)


ENDED_EARLY = 3  # exit code of a run that ended before its duration without being asked to (a process lost)


def run_exit_code(summary: Summary) -> int:
    """0: ran to its end; 130: interrupted by Ctrl-C or SIGTERM; 3: ended early (the plant, or an agent
    with ``emulator.on_agent_loss: stop``, was lost), so that campaigns and scripts notice."""
    if summary.interrupted in ("SIGINT", "SIGTERM"):
        return 130
    return ENDED_EARLY if summary.interrupted else 0


def cmd_acl(args: argparse.Namespace) -> int:
    """Write the access-control folder of a deployment (router configs, dictionary, credentials)."""
    scenario = scenario_of(args)
    run_id = check_run_id(args.run_id or run_id_from(scenario.name))
    acl = write_acl(Path(args.out), scenario, run_id, Mesh(tuple(args.routers), args.tls_mode))
    routers = ", ".join(str(acl.router_config(name)) for name in acl.mesh.routers)
    print(f"access control of run {run_id} ({scenario.robots.count} robots) written to {args.out}: routers {routers}")
    if acl.mesh.edges and acl.mesh.tls == "none":
        print("note: without TLS the edge routers know the hub by its Zenoh id, which is not authenticated")
    return 0


def cmd_inject(args: argparse.Namespace) -> int:
    """Talk to a live run: add or end a fault, change a link. The orchestrator validates and answers."""
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
    from zenfdi.scenario import parse_yaml
    from zenfdi.wire import messages as msg

    check_endpoint_args(args)
    keys = Keys(check_run_id(args.run))
    if args.what == "end-fault":
        if not re.fullmatch(r"[0-9]{1,9}", args.value):
            raise RunError(f"end-fault: expected a fault index (0, 1, ...) but found {args.value[:40]!r}")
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
    login = login_for(INJECT, args.credentials, os.environ)
    conf = zenoh_config("client", args.listen, args.connect, login=login, tls=tls_files(args.tls, INJECT))
    with ZenohBus.open(conf, args.wait, "for inject ") as bus:
        answer = bus.fetch(keys.inject, timeout=args.wait, payload=msg.encode(request))
    if answer is None:
        refused = " (or its router does not let these credentials inject)" if login else ""
        raise RunError(f"no run {args.run!r} answered on {keys.inject} within {args.wait:.0f} s{refused}")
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
    acl = None if args.no_acl else args.acl
    if acl is not None:
        folder = Path(acl) if Path(acl).is_absolute() else Path(args.output).parent / acl
        if (folder / "deployment.json").exists():  # made already: it must be this run's
            read_acl(folder).check_run(run_id)
        else:
            log.info("write %s with: zenfdi acl %s --run-id %s --out %s", folder, args.scenario, run_id, folder)
    if args.output != "-" and Path(args.output).exists() and not args.force:
        raise RunError(f"--output: expected a new file but {args.output} exists (--force overwrites it)")
    text = compose_yaml(scenario, args.scenario, run_id, image=args.image, acl=acl)
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
        print(f"compose file for {scenario.name} written to {args.output}")
    return 0


def _pace(text: str) -> float:
    try:
        pace = float(text)
    except ValueError:
        pace = -1.0
    if not pace >= 0.0 or pace == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number >= 0 but found {text!r}")
    return pace


def add_view_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-mcap", action="store_true", help="no run.mcap (the run's Foxglove recording)")
    p.add_argument(
        "--live",
        metavar="[HOST:]PORT",
        help="serve the run live to Foxglove/Lichtblick over WebSocket (loopback unless HOST; port 0: a free one)",
    )


def add_results_args(p: argparse.ArgumentParser) -> None:
    """The scenario and the results folder of a run."""
    add_scenario_args(p)
    p.add_argument("--out", required=True, help="results folder (new or empty; see --force)")
    p.add_argument("--force", action="store_true", help="replace a non-empty --out once the new results are complete")
    p.add_argument("--no-figures", action="store_true", help="write no figures (zenfdi plot DIR draws them later)")


def add_commands(sub: Subcommands, parent: OneLineParser) -> None:
    p = sub.add_parser("simulate", help="deterministic lockstep run on the in-memory bus", parents=[parent])
    add_results_args(p)
    p.add_argument(
        "--check", action="store_true", help="validate the scenario and --out, print what would run, and exit"
    )
    add_view_args(p)
    p.add_argument(
        "--pace",
        type=_pace,
        default=1.0,
        help="with --live: play the run at this many times real time, 0 as fast as it goes (default: 1.0)",
    )
    p.set_defaults(func=cmd_simulate, prefix="")

    p = sub.add_parser("run", help="the emulator: one process per robot over Zenoh (the main job)", parents=[parent])
    add_results_args(p)
    p.add_argument("--run-id", help="run id used in every key (default: scenario name and time)")
    p.add_argument(
        "--launch",
        choices=("all", "none"),
        default="all",
        help="all: start the plant and every agent here; none: wait for processes started elsewhere",
    )
    p.add_argument(
        "--acl", metavar="DIR", help="access control from zenfdi acl (default: fresh credentials for this run)"
    )
    p.add_argument("--no-acl", action="store_true", help="no access control: any client of the router may do anything")
    add_endpoint_args(p)
    add_security_args(p)
    add_view_args(p)
    p.set_defaults(func=cmd_run, prefix="orchestrator")

    p = sub.add_parser("inject", help="add or end a fault, or change a link, in a live run", parents=[parent])
    p.add_argument("--run", required=True, help="run id of the live run")
    p.add_argument("what", choices=("fault", "end-fault", "link"), help="what to change")
    p.add_argument(
        "value",
        help="fault: YAML entry as in a scenario (start defaults to now); end-fault: its index; "
        "link: YAML {from: j, to: i, <link settings>}",
    )
    add_endpoint_args(p, wait=5.0)
    add_security_args(p)
    p.set_defaults(func=cmd_inject, prefix="")

    p = sub.add_parser("compose", help="write a docker-compose file for a scenario", parents=[parent])
    add_scenario_args(p)
    p.add_argument("--output", default="docker-compose.yml", help="file to write, or - for stdout")
    p.add_argument("--force", action="store_true", help="overwrite an existing --output")
    p.add_argument("--run-id", help="run id (default: the scenario name)")
    p.add_argument("--image", default="zenfdi:latest", help="image every service runs (built once, by the router)")
    p.add_argument("--acl", default="acl", metavar="DIR", help="the zenfdi acl folder, relative to the compose file")
    p.add_argument("--no-acl", action="store_true", help="a router without access control")
    p.set_defaults(func=cmd_compose, prefix="")

    p = sub.add_parser(
        "acl", help="write the access control of a deployment (router configs, credentials)", parents=[parent]
    )
    add_scenario_args(p)
    p.add_argument("--out", required=True, help="folder to write (made private: it holds every password)")
    p.add_argument("--run-id", help="run id the rules are for (default: the scenario name)")
    p.add_argument(
        "--routers",
        nargs="+",
        default=[DEFAULT_ROUTER],
        metavar="NAME",
        help="router names, the hub (orchestrator side) first; the others connect to it",
    )
    p.add_argument(
        "--tls",
        dest="tls_mode",
        choices=TLS_MODES,
        default="none",
        help="link: router links over TLS (edges know the hub by its certificate); "
        "mutual: every process also presents a certificate named after its user",
    )
    p.set_defaults(func=cmd_acl, prefix="")
