"""docs/scenario.md's reference block is a scenario the schema accepts, and it names every field of the
schema: a field added to the schema and not to the reference fails here."""

from __future__ import annotations

import re
import typing

import yaml
from pydantic import BaseModel

from tests.conftest import ROOT
from zenfdi.scenario import Scenario

REFERENCE = (ROOT / "docs" / "scenario.md").read_text()
BLOCK = re.findall(r"```yaml\n(.*?)```", REFERENCE, flags=re.S)[0]


def fields_of(model: type[BaseModel], path: str = "") -> list[tuple[str, str]]:
    """(dotted path, key) of every field of a model and of the models it holds."""
    found = []
    for name, info in model.model_fields.items():
        key = info.alias or name
        dotted = f"{path}.{key}" if path else key
        found.append((dotted, key))
        inner = typing.get_args(info.annotation) or (info.annotation,)
        for held in inner:
            for candidate in typing.get_args(held) or (held,):
                if isinstance(candidate, type) and issubclass(candidate, BaseModel):
                    found += fields_of(candidate, dotted)
    return found


def test_the_reference_block_is_a_valid_scenario():
    scenario = Scenario.model_validate(yaml.safe_load(BLOCK))
    assert scenario.robots.count == 5


def test_the_reference_names_every_field_of_the_schema():
    missing = sorted({dotted for dotted, key in fields_of(Scenario) if not re.search(rf"\b{re.escape(key)}:", BLOCK)})
    assert missing == []
