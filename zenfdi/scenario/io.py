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

MAX_FILE_BYTES = 16 * 2**20  # a scenario, campaign or calibration file larger than this is not one
MAX_DOTTED_PARTS = 32  # a dotted --set key deeper than any scenario


def _mapping_without_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    """A mapping, refused when it names a key twice (YAML would keep the last without a word)."""
    seen: set[Any] = set()
    for key_node, _value in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, str | int | float | bool):
            continue
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while reading a mapping", node.start_mark, f"found the key {key!r} twice", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=True)


_Loader.add_constructor("tag:yaml.org,2002:map", _mapping_without_duplicates)


def read_limited(path: Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of ``path``, refused beyond ``limit`` (``/dev/zero`` would fill the memory); raises
    OSError as reading does, and ValueError when the file is too large."""
    with path.open("rb") as handle:
        data = handle.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"expected at most {limit // 2**20} MB but found more")
    return data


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
        text = read_limited(path).decode("utf-8")
        data = parse_yaml(text)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the file ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: expected a UTF-8 YAML file but found binary data (byte {exc.start})") from None
    except ValueError as exc:  # too large (after UnicodeDecodeError, a ValueError too)
        raise ScenarioError(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: expected YAML but the parser said: {yaml_error(exc)}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: expected a mapping at the top level but found {type(data).__name__}")
    return data


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """Copy of ``data`` with ``a.b.0.c`` set to ``value`` (list indices allowed)."""
    parts = dotted.split(".")
    if len(parts) > MAX_DOTTED_PARTS:
        raise ScenarioError(
            f"{dotted[:40]}...: expected a key of at most {MAX_DOTTED_PARTS} parts but found {len(parts)}"
        )
    out = copy.deepcopy(data)
    node: Any = out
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


def run_input(scenario: Scenario) -> dict[str, Any]:
    """The scenario as another process runs it: every field, but ``accommodation`` only when the scenario
    names it (a run scores its accommodation only then, and a full dump would name it everywhere)."""
    data: dict[str, Any] = scenario.model_dump(mode="json")
    if "accommodation" not in scenario.model_fields_set:
        del data["accommodation"]
    return data


def scenario_to_yaml(scenario: Scenario) -> str:
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)


def scenario_from_yaml(text: str) -> Scenario:
    data = parse_yaml(text)
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario: expected a mapping but found {type(data).__name__}")
    return scenario_from_dict(data)
