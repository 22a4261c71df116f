"""Pydantic validation errors as one line: the field's dotted path, what was expected, what was found."""

from __future__ import annotations

import difflib
import typing
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, ValidationError

LIMIT_REASONS = {
    "robots.count": "the emulator is measured up to 200 agents on 2 cores, and the lockstep runner's threshold "
    "table grows as N^2",
    "duration": "a week",
    "agents.rate": "a Python agent cannot keep a faster fixed rate",
    "plant.rate": "the plant cannot integrate faster in real time",
}


def _types_in(annotation: Any) -> list[Any]:
    """The classes an annotation may hold at its next level (Optional, Union, Annotated, list and dict
    values unwrapped)."""
    args = typing.get_args(annotation)
    if isinstance(annotation, type) and not args:
        return [annotation]
    origin = typing.get_origin(annotation)
    if origin is dict and len(args) == 2:
        return _types_in(args[1])
    return [inner for arg in args for inner in _types_in(arg)]


def known_keys(model: Any, location: Sequence[Any]) -> list[str]:
    """The keys the model accepts where ``location`` (a validation error's path, its last part the
    unknown key) points: list indices, dict keys and union tags along the way are passed over."""
    current = _types_in(model) if not isinstance(model, type) else [model]
    for part in location[:-1]:
        models = [t for t in current if isinstance(t, type) and issubclass(t, BaseModel)]
        inner: list[Any] = []
        for candidate in models:
            fields = {f.alias or name: f for name, f in candidate.model_fields.items()}
            if isinstance(part, str) and part in fields:
                inner += _types_in(fields[part].annotation)
        current = inner or current
    names: list[str] = []
    for candidate in current:
        if isinstance(candidate, type) and issubclass(candidate, BaseModel):
            names += [f.alias or name for name, f in candidate.model_fields.items() if f.alias or name not in names]
    return names


def describe_validation_error(error: ValidationError, model: Any = None) -> str:
    """One line for the first error; ``model`` (the model or type validated) lets an unknown key
    suggest the nearest known one."""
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
        key = str(first["loc"][-1]) if first["loc"] else ""
        near = difflib.get_close_matches(key, known_keys(model, first["loc"]), n=1, cutoff=0.6) if model else []
        hint = f"did you mean {near[0]!r}?" if near else "expected one of the documented fields"
        return f"{location}: unknown key ({hint})"
    if first["type"] == "missing":
        return f"{location}: expected a value but found none"
    found = first.get("input")
    if "found" in message or isinstance(found, dict):
        return f"{location}: {message}" if location else message
    return f"{location}: {message}, found {found!r}" if location else f"{message}, found {found!r}"
