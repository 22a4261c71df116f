"""Commands that run one process of an emulator run: ``agent``, ``plant``, ``ros2`` and ``router``."""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from pathlib import Path

from zenfdi.access import DEFAULT_ROUTER, PLANT, ROS2, robot_user, router_user
from zenfdi.bus import AliveWatch, Bus
from zenfdi.cli.common import (
    OneLineParser,
    Subcommands,
    add_endpoint_args,
    add_security_args,
    check_endpoint_args,
)
from zenfdi.deployment import login_for, read_acl, tls_files
from zenfdi.errors import RunError
from zenfdi.shell import StopFlag, install_stop_signals
from zenfdi.wire.keys import Keys, check_run_id


def cmd_agent(args: argparse.Namespace) -> int:
    from zenfdi.agents.process import run_agent

    return _run_role(
        args,
        f"agent {args.robot}",
        robot_user(args.robot),
        lambda bus, keys, stop: run_agent(bus, args.robot, keys, stop, args.wait),
    )


def cmd_plant(args: argparse.Namespace) -> int:
    from zenfdi.plant.process import run_plant

    return _run_role(args, "the plant", PLANT, lambda bus, keys, stop: run_plant(bus, keys, stop, args.wait))


def cmd_ros2(args: argparse.Namespace) -> int:
    """The ROS 2 adapter; with ``--ros-connect`` its ROS 2 side is a second session, a client of the
    robots' router (``rmw_zenohd``), else the run's own session."""
    from zenfdi.ros2.adapter.process import run_adapter

    def body(bus: Bus, keys: Keys, stop: StopFlag) -> object:
        from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config

        def open_ros(endpoints: list[str]) -> ZenohBus:
            conf = zenoh_config("client", None, endpoints)
            return ZenohBus.open(conf, args.wait, describe="for the ROS 2 side ", stopped=stop.__bool__)

        if not args.ros_connect:
            return run_adapter(bus, keys, stop, args.wait, open_ros=open_ros)
        with open_ros(args.ros_connect) as ros_bus:
            return run_adapter(bus, keys, stop, args.wait, ros_bus)

    return _run_role(args, "the ROS 2 adapter", ROS2, body)


def _run_role(args: argparse.Namespace, who: str, user: str, body: Callable[..., object]) -> int:
    check_endpoint_args(args)
    keys = Keys(check_run_id(args.run))
    if getattr(args, "robot", 1) < 1:
        raise RunError(f"--robot: expected a robot number from 1 but found {args.robot}")
    if not args.connect and not args.listen:
        raise RunError("--connect: expected the endpoint of the run's router but found none")
    login = login_for(user, args.credentials, os.environ)
    tls = tls_files(args.tls, user)
    if args.check:
        described = {"role": who, "run": args.run, "connect": args.connect, "mode": args.mode}
        print(json.dumps({**described, "user": login.user if login else None, "tls": tls is not None}))
        return 0
    from zenfdi.bus.zenoh_bus import ZenohBus, use_one_runtime_thread, zenoh_config

    stop = StopFlag()
    install_stop_signals(stop)
    conf = zenoh_config(args.mode, args.listen, args.connect, login=login, tls=tls)
    if args.mode == "client":
        use_one_runtime_thread()
    with ZenohBus.open(conf, args.wait, describe=f"for {who} ", stopped=stop.__bool__) as bus:
        orchestrator = bus.watch_alive(keys.alive_orchestrator) if args.exit_with_orchestrator else None
        body(bus, keys, stop)
        if orchestrator is not None:
            wait_until_gone(orchestrator, stop, args.wait)
    return 0


def wait_until_gone(watch: AliveWatch, stop: StopFlag, limit: float) -> bool:
    """Block until the watched token (seen alive at least once) goes away, the stop flag is set or
    ``limit`` s pass; True if it went away. A token never seen counts as gone."""
    deadline = time.monotonic() + limit
    alive = False
    while True:
        for _key, state in watch.drain():
            alive = state
        if not alive:
            return True
        if stop or time.monotonic() > deadline:
            return False
        watch.wait(min(0.2, max(0.0, deadline - time.monotonic())))


def cmd_router(args: argparse.Namespace) -> int:
    """A router on its own: with ``--acl DIR`` it polices its clients with router ``--name``'s rules;
    with ``--connect`` it joins the router there (the hub) as user ``router-<name>``."""
    check_endpoint_args(args)
    listen = args.listen or ["tcp/0.0.0.0:7447"]
    acl = read_acl(Path(args.acl)) if args.acl else None
    name = acl.mesh.check_router(args.name or acl.mesh.hub) if acl else (args.name or DEFAULT_ROUTER)
    if acl:
        acl.check_tls(args.tls)
    if acl and args.connect and name == acl.mesh.hub:
        raise RunError(f"--name: expected an edge router of the deployment with --connect but found the hub {name!r}")
    login = None
    if args.connect:
        login = login_for(router_user(name), args.credentials, os.environ)
        if login is None and acl is not None:
            login = acl.login(router_user(name))
    tls = tls_files(args.tls, router_user(name))
    if args.check:
        print(json.dumps({"router": name, "listen": listen, "connect": args.connect, "acl": acl is not None}))
        return 0
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config

    stop = StopFlag()
    install_stop_signals(stop)
    conf = zenoh_config(
        "router",
        listen,
        args.connect,
        base=acl.router_config(name) if acl else None,
        users_file=acl.users_file if acl else None,
        login=login,
        tls=tls,
    )
    with ZenohBus.open(conf, args.wait, "for the router ", stopped=stop.__bool__):
        policed = f", access control of run {acl.run}" if acl else ""
        print(f"router | listening on {', '.join(listen)} as router {name}{policed}", flush=True)
        while not stop.wait(1.0):
            pass
    return 0


def add_commands(sub: Subcommands, parent: OneLineParser) -> None:
    for name, func, text in (
        ("agent", cmd_agent, "one robot's agent process"),
        ("plant", cmd_plant, "the plant process"),
        ("ros2", cmd_ros2, "the ROS 2 adapter: the team's estimates and alarms as topics, a real team as plant"),
    ):
        p = sub.add_parser(name, help=text, parents=[parent])
        if name == "agent":
            p.add_argument("--robot", type=int, required=True, help="robot number, 1..N")
        if name == "ros2":
            p.add_argument(
                "--ros-connect",
                action="append",
                metavar="ENDPOINT",
                help="the ROS 2 side's router (rmw_zenohd, e.g. tcp/127.0.0.1:7447); default: the scenario's "
                "ros2.connect, else the run's session",
            )
        p.add_argument("--run", required=True, help="run id of the orchestrator to join")
        p.add_argument("--mode", choices=("client", "peer"), default="client", help="Zenoh session mode")
        p.add_argument(
            "--exit-with-orchestrator",
            action="store_true",
            help="after the run, stay until the orchestrator has ended (at most --wait s), so that "
            "`docker compose up --exit-code-from orchestrator` ends with the run and its results",
        )
        add_endpoint_args(p)
        add_security_args(p)
        p.set_defaults(func=func, prefix="")

    p = sub.add_parser("router", help="a Zenoh router (a Python session in router mode)", parents=[parent])
    add_endpoint_args(p)
    add_security_args(p)
    p.add_argument("--acl", metavar="DIR", help="access-control folder from zenfdi acl: police the clients")
    p.add_argument(
        "--name", help=f"this router's name in the deployment (default: its hub; {DEFAULT_ROUTER} without --acl)"
    )
    p.set_defaults(func=cmd_router, prefix="router")
