"""CLI commands of the emulator and campaigns: run, agent, plant, router, inject, campaign, compose."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

from zenfdi.errors import RunError


def _endpoints(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to listen on")
    p.add_argument("--wait", type=float, default=30.0, help="s to wait for the router, the orchestrator or the start")
    p.add_argument("--check", action="store_true", help="validate the arguments, print what would run, and exit")


def _check_endpoints(args: argparse.Namespace) -> None:
    for endpoint in [*args.connect, *args.listen]:
        proto, _, rest = endpoint.partition("/")
        if proto not in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream") or not rest:
            raise RunError(f"endpoint: expected PROTO/ADDRESS such as tcp/127.0.0.1:7447 but found {endpoint!r}")
    if args.wait <= 0:
        raise RunError(f"--wait: expected a positive number of seconds but found {args.wait}")


def cmd_run(args: argparse.Namespace) -> int:
    from zenfdi.cli import _print_table, _scenario
    from zenfdi.orchestrator.run import Orchestrator

    _check_endpoints(args)
    scenario = _scenario(args)
    orchestrator = Orchestrator(
        scenario, Path(args.out), run_id=args.run_id, launch=args.launch, listen=args.listen, connect=args.connect, wait=args.wait,
        figures=not args.no_figures,
    )
    if args.check:
        print(json.dumps({"run_id": orchestrator.run_id, "mode": orchestrator.mode, "listen": orchestrator.listen,
                          "connect": orchestrator.connect, "launch": args.launch, "scenario": scenario.name}))
        return 0
    summary = orchestrator.run()
    _print_table(summary)
    return 130 if summary.get("interrupted") in ("SIGINT", "SIGTERM") else 0


def cmd_agent(args: argparse.Namespace) -> int:
    from zenfdi.agents.process import run_agent
    from zenfdi.keys import check_run_id

    _check_endpoints(args)
    check_run_id(args.run)
    if args.robot < 1:
        raise RunError(f"--robot: expected a robot number from 1 but found {args.robot}")
    if not args.connect and not args.listen:
        raise RunError("--connect: expected the endpoint of the run's router but found none")
    if args.check:
        print(json.dumps({"agent": args.robot, "run": args.run, "connect": args.connect, "mode": args.mode}))
        return 0
    run_agent(args.robot, args.run, args.connect, args.listen, mode=args.mode, wait=args.wait)
    return 0


def cmd_plant(args: argparse.Namespace) -> int:
    from zenfdi.keys import check_run_id
    from zenfdi.plant.process import run_plant

    _check_endpoints(args)
    check_run_id(args.run)
    if not args.connect and not args.listen:
        raise RunError("--connect: expected the endpoint of the run's router but found none")
    if args.check:
        print(json.dumps({"plant": True, "run": args.run, "connect": args.connect, "mode": args.mode}))
        return 0
    run_plant(args.run, args.connect, args.listen, mode=args.mode, wait=args.wait)
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
    from zenfdi.process import StopFlag, install_stop_signals

    _check_endpoints(args)
    listen = args.listen or ["tcp/0.0.0.0:7447"]
    if args.check:
        print(json.dumps({"router": True, "listen": listen}))
        return 0
    stop = StopFlag()
    install_stop_signals(stop)
    with ZenohBus.open(zenoh_config("router", listen, args.connect, lease_ms=None), args.wait, "for the router "):
        print(f"router | listening on {', '.join(listen)}", flush=True)
        while not stop.wait(1.0):
            pass
    return 0


def cmd_inject(args: argparse.Namespace) -> int:
    """Talk to a live run: add or end a fault, change a link. The orchestrator validates and answers."""
    import yaml

    from zenfdi import wire
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
    from zenfdi.errors import WireError
    from zenfdi.keys import Keys, check_run_id

    _check_endpoints(args)
    keys = Keys(check_run_id(args.run))
    if args.what == "end-fault":
        if not args.value.isdigit():
            raise RunError(f"end-fault: expected a fault index (0, 1, ...) but found {args.value!r}")
        request = wire.pack_control("inject", action="end_fault", index=int(args.value))
    else:
        try:
            data = yaml.safe_load(args.value)
        except yaml.YAMLError as exc:
            raise RunError(f"{args.what}: expected a YAML mapping such as '{{robot: 2, kind: stop}}' but the parser said: "
                           f"{str(exc).splitlines()[0]}") from None
        if not isinstance(data, dict):
            raise RunError(f"{args.what}: expected a YAML mapping such as '{{robot: 2, kind: stop}}' but found {args.value!r}")
        request = wire.pack_control("inject", action=args.what, **{args.what: data})
    with ZenohBus.open(zenoh_config("client", args.listen, args.connect), args.wait, "for inject ") as bus:
        answer = bus.fetch(keys.inject, timeout=args.wait, payload=request)
    if answer is None:
        raise RunError(f"no run {args.run!r} answered on {keys.inject} within {args.wait:.0f} s")
    try:
        body = wire.unpack_control(answer, "injected")
    except WireError as exc:
        raise RunError(f"the orchestrator's answer: {exc}") from None
    if not body.get("ok"):
        raise RunError(str(body.get("message")))
    print(body.get("message"))
    return 0


def cmd_compose(args: argparse.Namespace) -> int:
    from zenfdi.cli import _scenario
    from zenfdi.keys import check_run_id
    from zenfdi.orchestrator.compose import compose_yaml

    scenario = _scenario(args)
    run_id = check_run_id(args.run_id or scenario.name)
    text = compose_yaml(scenario, args.scenario, run_id, image=args.image)
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
        print(f"compose file for {scenario.name} written to {args.output}")
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    from zenfdi.orchestrator.campaign import CampaignInterrupted, load_campaign, run_campaign

    if args.jobs < 1:
        raise RunError(f"--jobs: expected at least 1 but found {args.jobs}")
    if args.check:
        spec, runs = load_campaign(Path(args.campaign))
        print(f"campaign {spec.name}: {len(runs)} runs valid")
        return 0
    if not args.out:
        raise RunError("--out: expected the campaign folder but found none")
    import signal

    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM stops a campaign like Ctrl-C
    try:
        result = run_campaign(Path(args.campaign), Path(args.out), runner=args.runner, jobs=args.jobs)
    except CampaignInterrupted as exc:
        print(f"zenfdi campaign: {exc}", file=sys.stderr)
        return 130
    print(f"{result['runs']} runs ({result['ran']} run now), {len(result['failures'])} failed; "
          f"report in {Path(args.out) / 'report.md'}, table in {Path(args.out) / 'campaign.csv'}")
    return 1 if result["failures"] else 0


def add_process_commands(sub: argparse._SubParsersAction, scenario_args: Callable[[argparse.ArgumentParser], None]) -> None:
    p = sub.add_parser("run", help="the emulator: one process per robot over Zenoh (the main job)")
    scenario_args(p)
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--run-id", help="run id used in every key (default: scenario name and time)")
    p.add_argument("--launch", choices=("all", "none"), default="all", help="none: wait for processes started elsewhere")
    p.add_argument("--no-figures", action="store_true")
    _endpoints(p)
    p.set_defaults(func=cmd_run)

    for name, func, helptext in (("agent", cmd_agent, "one robot's agent process"), ("plant", cmd_plant, "the plant process")):
        p = sub.add_parser(name, help=helptext)
        if name == "agent":
            p.add_argument("--robot", type=int, required=True, help="robot number, 1..N")
        p.add_argument("--run", required=True, help="run id of the orchestrator to join")
        p.add_argument("--mode", choices=("client", "peer"), default="client")
        _endpoints(p)
        p.set_defaults(func=func)

    p = sub.add_parser("router", help="a Zenoh router (a Python session in router mode)")
    _endpoints(p)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("inject", help="add or end a fault, or change a link, in a live run")
    p.add_argument("--run", required=True, help="run id of the live run")
    p.add_argument("what", choices=("fault", "end-fault", "link"))
    p.add_argument("value", help="fault: YAML entry as in a scenario (start defaults to now); end-fault: its index; "
                                 "link: YAML {from: j, to: i, <link settings>}")
    _endpoints(p)
    p.set_defaults(func=cmd_inject, wait=5.0)

    p = sub.add_parser("campaign", help="run a grid of scenario sweeps x seeds and report")
    p.add_argument("campaign", help="campaign YAML file")
    p.add_argument("--out", help="campaign folder (rerun to resume); required unless --check")
    p.add_argument("--runner", choices=("emulator", "lockstep"), help="override the campaign's runner")
    p.add_argument("--jobs", type=int, default=1, help="runs at once")
    p.add_argument("--check", action="store_true", help="validate every run and exit")
    p.set_defaults(func=cmd_campaign)

    p = sub.add_parser("compose", help="write a docker-compose file for a scenario")
    scenario_args(p)
    p.add_argument("--output", default="docker-compose.yml", help="file to write, or - for stdout")
    p.add_argument("--run-id", help="run id (default: the scenario name)")
    p.add_argument("--image", default="zenfdi:latest")
    p.set_defaults(func=cmd_compose)
