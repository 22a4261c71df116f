"""Runtime injection (``zenfdi inject``): faults added or ended and links changed in a live run.

The orchestrator validates a request and forwards it on ``@ctl/fault`` or ``@ctl/link``; the plant
and the agents apply it with :func:`apply_change`. A fault is checked by
:func:`zenfdi.wire.messages.runtime_fault` at both ends. Every change lands in the run's timeline.
"""

from __future__ import annotations

from typing import Any, Protocol

from pydantic import ValidationError

from zenfdi.errors import WireError
from zenfdi.scenario import Fault, LinkSettings
from zenfdi.validation import describe_validation_error
from zenfdi.wire.messages import FaultChange, LinkChange


class Injectable(Protocol):
    """What a node exposes to runtime changes (the agent node and the plant node)."""

    def add_fault(self, fault: Fault) -> None: ...

    def end_fault(self, fault: Fault, end: float) -> None: ...

    def change_link(self, source: int, target: int, settings: LinkSettings) -> None: ...


def parse_link(data: Any) -> LinkSettings:
    try:
        return LinkSettings.model_validate(data)
    except ValidationError as exc:
        raise WireError(f"link: {describe_validation_error(exc, LinkSettings)}") from None


def apply_change(change: FaultChange | LinkChange, node: Injectable) -> None:
    """Apply one decoded runtime change to ``node``."""
    if isinstance(change, LinkChange):
        node.change_link(change.source, change.target, change.settings)
    elif change.action == "add":
        node.add_fault(change.fault)
    elif change.end is not None:
        node.end_fault(change.fault, change.end)
