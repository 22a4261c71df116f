"""Pydantic validation errors as one line: the field's dotted path, what was expected, what was found."""

from __future__ import annotations

from pydantic import ValidationError


def describe_validation_error(error: ValidationError) -> str:
    first = error.errors()[0]
    location = ".".join(str(part) for part in first["loc"] if not str(part).startswith("function-after"))
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        return f"{location}: unknown key (expected one of the documented fields)"
    if first["type"] == "missing":
        return f"{location}: expected a value but found none"
    found = first.get("input")
    if "found" in message or isinstance(found, dict):
        return f"{location}: {message}" if location else message
    return f"{location}: {message}, found {found!r}" if location else f"{message}, found {found!r}"
