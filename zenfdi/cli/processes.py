"""Commands that run one process of an emulator run: ``agent``, ``plant`` and ``router``."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

from zenfdi.cli.common import OneLineParser, Subcommands, add_endpoint_args, check_endpoint_args
from zenfdi.errors import RunError
from zenfdi.keys import Keys, check_run_id
from zenfdi.shell import StopFlag, install_stop_signals


def cmd_agent(args: argparse.Namespace) -> int:
    from zenfdi.agents.process import run_agent

    return _run_role(
        args, f"agent {args.robot}", lambda bus, keys, stop: run_agent(bus, args.robot, keys, stop, args.wait)
    )


def cmd_plant(args: argparse.Namespace) -> int:
    from zenfdi.plant.process import run_plant

    return _run_role(args, "the plant", lambda bus, keys, stop: run_plant(bus, keys, stop, args.wait))


def _run_role(args: argparse.Namespace, who: str, body: Callable[..., object]) -> int:
    check_endpoint_args(args)
    keys = Keys(check_run_id(args.run))
    if getattr(args, "robot", 1) < 1:
        raise RunError(f"--robot: expected a robot number from 1 but found {args.robot}")
    if not args.connect and not args.listen:
        raise RunError("--connect: expected the endpoint of the run's router but found none")
    if args.check:
        print(json.dumps({"role": who, "run": args.run, "connect": args.connect, "mode": args.mode}))
        return 0
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config

    stop = StopFlag()
    install_stop_signals(stop)
    with ZenohBus.open(zenoh_config(args.mode, args.listen, args.connect), args.wait, describe=f"for {who} ") as bus:
        body(bus, keys, stop)
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    check_endpoint_args(args)
    listen = args.listen or ["tcp/0.0.0.0:7447"]
    if args.check:
        print(json.dumps({"router": True, "listen": listen}))
        return 0
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config

    stop = StopFlag()
    install_stop_signals(stop)
    with ZenohBus.open(zenoh_config("router", listen, args.connect, lease_ms=None), args.wait, "for the router "):
        print(f"router | listening on {', '.join(listen)}", flush=True)
        while not stop.wait(1.0):
            pass
    return 0


def add_commands(sub: Subcommands, parent: OneLineParser) -> None:
    for name, func, text in (
        ("agent", cmd_agent, "one robot's agent process"),
        ("plant", cmd_plant, "the plant process"),
    ):
        p = sub.add_parser(name, help=text, parents=[parent])
        if name == "agent":
            p.add_argument("--robot", type=int, required=True, help="robot number, 1..N")
        p.add_argument("--run", required=True, help="run id of the orchestrator to join")
        p.add_argument("--mode", choices=("client", "peer"), default="client")
        add_endpoint_args(p)
        p.set_defaults(func=func, prefix="")

    p = sub.add_parser("router", help="a Zenoh router (a Python session in router mode)", parents=[parent])
    add_endpoint_args(p)
    p.set_defaults(func=cmd_router, prefix="router")
