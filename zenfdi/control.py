"""Runtime changes of a live run (``zenfdi inject``): validated by the orchestrator, then sent to the
plant and agents on ``@ctl/fault`` and ``@ctl/link``. Every change lands in the run's timeline."""

from __future__ import annotations

from typing import Any

from pydantic import TypeAdapter, ValidationError

from zenfdi import wire
from zenfdi.errors import WireError
from zenfdi.scenario import Fault, LinkSettings, describe_validation_error

FAULT = TypeAdapter(Fault)


def parse_fault(data: Any) -> Fault:
    try:
        return FAULT.validate_python(data)
    except ValidationError as exc:
        raise WireError(f"fault: {describe_validation_error(exc)}") from None


def parse_link(data: Any) -> LinkSettings:
    try:
        return LinkSettings.model_validate(data)
    except ValidationError as exc:
        raise WireError(f"link: {describe_validation_error(exc)}") from None


def fault_message(action: str, fault: Fault, end: float | None = None) -> bytes:
    return wire.pack_control("fault", action=action, fault=fault.model_dump(mode="json"), end=end)


def link_message(source: int, target: int, settings: LinkSettings) -> bytes:
    return wire.pack_control("link", source=source, target=target, settings=settings.model_dump(mode="json"))


def apply_control(kind: str, payload: bytes, node) -> None:
    """Apply one ``fault`` or ``link`` control message to ``node`` (add_fault / end_fault / change_link).

    Raises :class:`WireError` for a message that does not decode or validate.
    """
    if kind == "fault":
        body = wire.unpack_control(payload, "fault")
        fault = parse_fault(body.get("fault"))
        if body.get("action") == "add":
            node.add_fault(fault)
        elif body.get("action") == "end" and isinstance(body.get("end"), (int, float)):
            node.end_fault(fault, float(body["end"]))
        else:
            raise WireError(f"action: expected add or end (with a time) but found {body.get('action')!r}")
    elif kind == "link":
        body = wire.unpack_control(payload, "link")
        settings = parse_link(body.get("settings"))
        if not isinstance(body.get("source"), int) or not isinstance(body.get("target"), int):
            raise WireError(f"link: expected integer source and target but found {body.get('source')!r}, {body.get('target')!r}")
        if body["target"] == getattr(node, "robot", None):  # only the receiver of the link applies it
            node.change_link(body["source"], settings)
