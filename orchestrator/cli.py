"""CLI commands of the emulator's processes: run, agent, plant, router, compose."""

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
        scenario, Path(args.out), run_id=args.run_id, launch=args.launch, listen=args.listen, connect=args.connect, wait=args.wait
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


def add_process_commands(sub: argparse._SubParsersAction, scenario_args: Callable[[argparse.ArgumentParser], None]) -> None:
    p = sub.add_parser("run", help="the emulator: one process per robot over Zenoh (the main job)")
    scenario_args(p)
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--run-id", help="run id used in every key (default: scenario name and time)")
    p.add_argument("--launch", choices=("all", "none"), default="all", help="none: wait for processes started elsewhere")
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

    p = sub.add_parser("compose", help="write a docker-compose file for a scenario")
    scenario_args(p)
    p.add_argument("--output", default="docker-compose.yml", help="file to write, or - for stdout")
    p.add_argument("--run-id", help="run id (default: the scenario name)")
    p.add_argument("--image", default="zenfdi:latest")
    p.set_defaults(func=cmd_compose)
