"""CLI commands of the emulator's processes (run, agent, plant, router, compose); filled in by the emulator."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def add_process_commands(sub: argparse._SubParsersAction, scenario_args: Callable[[argparse.ArgumentParser], None]) -> None:
    return None
