"""Pydantic validation errors as one line: the field's dotted path, what was expected, what was found."""

from __future__ import annotations

from pydantic import ValidationError

LIMIT_REASONS = {
    "robots.count": "the emulator is measured up to 200 agents on 2 cores, and the lockstep runner's threshold "
    "table grows as N^2",
    "duration": "a week",
    "agents.rate": "a Python agent cannot keep a faster fixed rate",
    "plant.rate": "the plant cannot integrate faster in real time",
}


def describe_validation_error(error: ValidationError) -> str:
    first = error.errors()[0]
    location = ".".join(str(part) for part in first["loc"] if not str(part).startswith("function-after"))
    message = first["msg"].removeprefix("Value error, ")
    if message.startswith("Input should be "):
        message = "expected " + message.removeprefix("Input should be ")
        reason = LIMIT_REASONS.get(location)
        if reason and first["type"] in ("less_than_equal", "less_than", "greater_than", "greater_than_equal"):
            message += f" ({reason})"
        found = first.get("input")
        return f"{location}: {message} but found {found!r:.60}" if location else f"{message} but found {found!r:.60}"
    if first["type"] == "extra_forbidden":
        return f"{location}: unknown key (expected one of the documented fields)"
    if first["type"] == "missing":
        return f"{location}: expected a value but found none"
    found = first.get("input")
    if "found" in message or isinstance(found, dict):
        return f"{location}: {message}" if location else message
    return f"{location}: {message}, found {found!r}" if location else f"{message}, found {found!r}"
