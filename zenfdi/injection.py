"""Runtime injection (``zenfdi inject``): faults added or ended and links changed in a live run.

The orchestrator validates a request and forwards it on ``@ctl/fault`` or ``@ctl/link``; the plant
and the agents apply it with :func:`apply_change`. Every change lands in the run's timeline.
"""

from __future__ import annotations

from typing import Any, Protocol

from pydantic import TypeAdapter, ValidationError

from zenfdi.errors import WireError
from zenfdi.scenario import Fault, LinkSettings
from zenfdi.validation import describe_validation_error
from zenfdi.wire.messages import FaultChange, LinkChange

FAULT: TypeAdapter[Fault] = TypeAdapter(Fault)


class Injectable(Protocol):
    """What a node exposes to runtime changes (the agent node and the plant node)."""

    def add_fault(self, fault: Fault) -> None: ...

    def end_fault(self, fault: Fault, end: float) -> None: ...

    def change_link(self, source: int, target: int, settings: LinkSettings) -> None: ...


def parse_fault(data: Any, count: int) -> Fault:
    """A fault entry as in a scenario, for a team of ``count`` robots."""
    try:
        fault = FAULT.validate_python(data)
    except ValidationError as exc:
        raise WireError(f"fault: {describe_validation_error(exc)}") from None
    if not 1 <= fault.robot <= count:
        raise WireError(f"fault.robot: expected a robot in 1..{count} but found {fault.robot}")
    block = getattr(fault, "block", None)
    if block is not None and not 1 <= block <= count:
        raise WireError(f"fault.block: expected a robot in 1..{count} but found {block}")
    return fault


def parse_link(data: Any) -> LinkSettings:
    try:
        return LinkSettings.model_validate(data)
    except ValidationError as exc:
        raise WireError(f"link: {describe_validation_error(exc)}") from None


def apply_change(change: FaultChange | LinkChange, node: Injectable) -> None:
    """Apply one decoded runtime change to ``node``."""
    if isinstance(change, LinkChange):
        node.change_link(change.source, change.target, change.settings)
    elif change.action == "add":
        node.add_fault(change.fault)
    elif change.end is not None:
        node.end_fault(change.fault, change.end)
