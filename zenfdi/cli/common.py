"""What the commands share: one-line argument errors, scenario arguments and overrides, endpoints,
the detection table."""

from __future__ import annotations

import argparse
import math
from typing import Any, NoReturn, TypeAlias

import yaml

from zenfdi.cli.help import HelpFormatter
from zenfdi.endpoints import check_connect, resolve_listen
from zenfdi.errors import RunError, ZenfdiError
from zenfdi.logs import LEVELS
from zenfdi.scenario import THRESHOLD_MODES, Scenario, load_scenario, parse_yaml
from zenfdi.scenario.io import yaml_error


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad argument is one line: what was expected and what was found; --help shows
    every option's default and the command's examples (:mod:`zenfdi.cli.help`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


Subcommands: TypeAlias = "argparse._SubParsersAction[OneLineParser]"


def common_parent() -> OneLineParser:
    parent = OneLineParser(add_help=False)
    parent.add_argument("--log-level", choices=LEVELS, default="info", help="diagnostics shown on stderr")
    return parent


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--threshold", choices=THRESHOLD_MODES, help="override thresholds.mode")
    p.add_argument("--set", action="append", metavar="FIELD=VALUE", help="override any scenario field (dotted)")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if getattr(args, "seed", None) is not None:
        out["seed"] = args.seed
    if getattr(args, "threshold", None) is not None:
        out["thresholds.mode"] = args.threshold
    for item in getattr(args, "set", None) or []:
        if "=" not in item:
            raise ZenfdiError(f"--set: expected FIELD=VALUE (e.g. agents.rate=25) but found {item!r}")
        dotted, raw = item.split("=", 1)
        try:
            out[dotted] = parse_yaml(raw)
        except yaml.YAMLError as exc:
            raise ZenfdiError(f"--set {dotted}: expected a YAML value but the parser said: {yaml_error(exc)}") from None
    return out


def scenario_of(args: argparse.Namespace) -> Scenario:
    return load_scenario(args.scenario, overrides(args))


MAX_WAIT_S = 86_400.0  # s: a day


def add_endpoint_args(p: argparse.ArgumentParser, wait: float = 30.0) -> None:
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447",
    )
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to listen on")
    p.add_argument("--wait", type=float, default=wait, help="s to wait for the router, the orchestrator or the start")
    p.add_argument("--check", action="store_true", help="validate the arguments, print what would run, and exit")


def add_security_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--credentials",
        metavar="FILE",
        help="this process's user:password file (from zenfdi acl); default: the ZENFDI_CREDENTIALS variable",
    )
    p.add_argument(
        "--tls", metavar="DIR", help="folder with ca.pem and this process's <user>.pem/.key (tls/ endpoints)"
    )


def check_endpoint_args(args: argparse.Namespace) -> None:
    """Endpoints that can never work fail here at once (a host that does not resolve, a listen port
    in use); a listen port 0 becomes the free port picked, which the command then prints and uses."""
    args.connect = [check_connect(endpoint) for endpoint in args.connect]
    args.listen = [resolve_listen(endpoint) for endpoint in args.listen]
    if not (math.isfinite(args.wait) and 0 < args.wait <= MAX_WAIT_S):  # nan: a wait that never ends
        raise RunError(f"--wait: expected a number of seconds in (0, {MAX_WAIT_S:g}] but found {args.wait}")


def format_number(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"
