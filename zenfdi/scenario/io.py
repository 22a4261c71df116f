"""Reading and writing scenarios: YAML files, dotted-key overrides, the resolved copy of a run.

YAML is read with YAML 1.2 booleans: only ``true``/``false`` are booleans, so a key such as ``on``
(the intermittent fault's on-time) stays the string it looks like.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from zenfdi.errors import ScenarioError
from zenfdi.scenario.model import Scenario
from zenfdi.validation import describe_validation_error


class _Loader(yaml.SafeLoader):
    """SafeLoader whose booleans are YAML 1.2's (``true``/``false``), not 1.1's ``on``/``off``/``yes``/``no``."""


_Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:bool"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF")
)


def parse_yaml(text: str) -> Any:
    """One YAML document; raises :class:`yaml.YAMLError` as PyYAML does."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


def yaml_error(exc: yaml.YAMLError) -> str:
    """PyYAML's complaint in one line, with the line and column it points at."""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    return f"{problem} at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else problem


def read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_bytes().decode("utf-8")
        data = parse_yaml(text)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the file ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: expected a UTF-8 YAML file but found binary data (byte {exc.start})") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: expected YAML but the parser said: {yaml_error(exc)}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: expected a mapping at the top level but found {type(data).__name__}")
    return data


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """Copy of ``data`` with ``a.b.0.c`` set to ``value`` (list indices allowed)."""
    out = copy.deepcopy(data)
    node: Any = out
    parts = dotted.split(".")
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(f"{dotted}: expected an index below {len(node)} at {part!r}")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise ScenarioError(f"{dotted}: expected a mapping or list at {part!r} but found {type(node).__name__}")
    return out


def scenario_from_dict(data: dict[str, Any], base_dir: Path | None = None) -> Scenario:
    """Validate ``data``; a relative calibration path is taken relative to ``base_dir``."""
    data = copy.deepcopy(data)
    thresholds = data.get("thresholds")
    if base_dir is not None and isinstance(thresholds, dict) and isinstance(thresholds.get("calibration"), str):
        calibration = Path(thresholds["calibration"])
        if not calibration.is_absolute():
            thresholds["calibration"] = str((base_dir / calibration).resolve())
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(describe_validation_error(exc, Scenario)) from None


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read, override (dotted keys) and validate a scenario file."""
    path = Path(path)
    data = read_yaml(path)
    for dotted, value in (overrides or {}).items():
        data = set_dotted(data, dotted, value)
    return scenario_from_dict(data, base_dir=path.parent)


def scenario_to_yaml(scenario: Scenario) -> str:
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)


def scenario_from_yaml(text: str) -> Scenario:
    data = parse_yaml(text)
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario: expected a mapping but found {type(data).__name__}")
    return scenario_from_dict(data)
