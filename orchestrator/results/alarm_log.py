"""Reading a results folder's ``alarms.jsonl`` back into its records (what ``zenfdi export`` records
from, and the tests check a partial run's alarms with)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, TypeAdapter

from zenfdi.errors import ZenfdiError
from zenfdi.orchestrator.results.summary import AlarmRecord, LinkAlarmRecord

ALARM_LINE: TypeAdapter[AlarmRecord | LinkAlarmRecord] = TypeAdapter(
    Annotated[AlarmRecord | LinkAlarmRecord, Field(discriminator="kind")]
)


def read_alarm_log(path: Path) -> list[AlarmRecord | LinkAlarmRecord]:
    """A results folder's ``alarms.jsonl``, robot and link alarms in the order they were written;
    raises :class:`ZenfdiError` naming the first line that is neither."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise ZenfdiError(f"{path}: cannot read the alarm log ({exc.strerror})") from None
    records = []
    for number, line in enumerate(lines, 1):
        try:
            records.append(ALARM_LINE.validate_json(line))
        except ValueError as exc:
            first = str(exc).splitlines()
            found = first[1] if len(first) > 1 else exc
            raise ZenfdiError(f"{path}:{number}: expected a robot or link alarm but {found}") from None
    return records
