"""The ``zenfdi`` command: the one layer above every role (agents, plant, orchestrator).

Every error a user can cause ends in one line on stderr and a non-zero exit (2).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys

from zenfdi import __version__
from zenfdi.cli import processes, runs, studies
from zenfdi.cli.common import OneLineParser, common_parent
from zenfdi.cli.help import describe
from zenfdi.errors import ZenfdiError
from zenfdi.logs import configure_logging


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog="zenfdi")
    parser.add_argument("--version", action="version", version=f"zenfdi {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser, metavar="COMMAND")
    parent = common_parent()
    runs.add_commands(sub, parent)
    processes.add_commands(sub, parent)
    studies.add_commands(sub, parent)
    describe(parser, dict(sub.choices))
    return parser


def main(argv: list[str] | None = None, program: bool = False) -> int:
    """``program``: this is the process's own command (``python -m zenfdi``), which may end it at once."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # as typed, for what a command records of itself
    configure_logging(args.log_level, args.prefix)
    try:
        code = int(args.func(args) or 0)
        if program and getattr(args, "exit_at_once", False):
            exit_at_once(code)
        return code
    except ZenfdiError as exc:
        print(f"zenfdi {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"zenfdi {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the output was piped into a program that stopped reading (| head)
        sys.stderr.close()
        return 0


def exit_at_once(code: int) -> None:
    """End the process now, its output flushed: after a user's stop, the interpreter's own teardown
    (modules, Zenoh's runtime) took 0.2-0.6 s more on a loaded machine, with everything already written."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    sys.exit(main(program=True))
