"""Diagnostics go through :mod:`logging`; ``print`` is kept for what the user asked to see (tables,
the results folder, a router's address, children's output relayed by the orchestrator).

Each process logs to stderr as ``<prefix> | message`` (``warning: message`` above INFO), so that a
run's merged output reads like ``docker compose up``.
"""

from __future__ import annotations

import logging
import sys

LEVELS = ("debug", "info", "warning", "error")


class _Formatter(logging.Formatter):
    def __init__(self, prefix: str) -> None:
        super().__init__()
        self.prefix = f"{prefix} | " if prefix else ""

    def format(self, record: logging.LogRecord) -> str:
        level = "" if record.levelno <= logging.INFO else f"{record.levelname.lower()}: "
        return f"{self.prefix}{level}{record.getMessage()}"


def configure_logging(level: str = "info", prefix: str = "") -> None:
    """Route the ``zenfdi`` loggers to stderr at ``level``."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter(prefix))
    root = logging.getLogger("zenfdi")
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    root.propagate = False
