"""Typed results of a run: what ``summary.json`` and ``alarms.jsonl`` hold, written from and read
into these models (the campaign table and the benchmarks read them back the same way).

Times are run times in s, robots 1-based. JSON written from these models is always valid JSON: a
number that is not finite is written as null.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer

from zenfdi.errors import ZenfdiError
from zenfdi.stats import AgentStats, Drops, Percentiles, PlantEventRecord, PlantStats, Record, RecoveryStats


class AlarmRecord(Record):
    """A line of ``alarms.jsonl``: observer raised or cleared its alarm on robot ``target`` at t."""

    kind: Literal["robot"] = "robot"
    t: float
    observer: int = Field(ge=1)
    target: int = Field(ge=1)
    raised: bool
    residual: float  # m
    threshold: float  # m


class LinkAlarmRecord(Record):
    """A line of ``alarms.jsonl``: observer's data from ``source`` (a robot's Y, or 0 for its own pose)
    became older than the age bound (raised) or fresh again (cleared) at t."""

    kind: Literal["link"] = "link"
    t: float
    observer: int = Field(ge=1)
    source: int = Field(ge=0)
    raised: bool
    age: float | None  # s; None: never heard


class LinkAlarmSpan(Record):
    """How long an observer's data from one source was older than the age bound."""

    observer: int = Field(ge=1)
    source: int = Field(ge=0)  # robot, or 0: the own pose
    start: float
    end: float | None  # None: still active at the end of the run
    worst_age: float | None  # s


class AgeBoundRecord(Record):
    """The age bound of the run's thresholds (docs/math.md, "The observer as it runs") and why it was chosen."""

    requested: str  # off | explicit | derived
    max_age: float | None  # s
    pose_age: float  # s
    lags: int  # whole periods of lag the thresholds allow
    reason: str
    unbounded: list[str]  # what may push ages past the bound (the link alarms report it)
    proven: bool  # the thresholds hold for every age pattern up to max_age
    largest_admissible: float | None  # s, when computed
    note: str
    window: int = 0  # K: fixed-lag reception keeps the guarantee for lags D..D+K


class GuaranteeRecord(Record):
    """Where the run was inside its guarantee (docs/math.md, "a guarantee that comes back"), present
    only where the thresholds are proven."""

    base_lag_s: float  # s: the age at which Y are played out, (D + 1) dt
    window_s: float  # s: K dt above it, within which a late or lost Y keeps the guarantee
    reentry_margin: float  # thresholds are (1 + margin) times the bound: room for a violation's error
    ticks: int
    violation_ticks: int  # ticks at which some agent used a Y beyond the bound
    violation_runs: int | None = None  # runs of ticks beyond the bound the agents recorded (one sender, one Y)
    violation_fraction: float
    expected_violation_fraction: float  # what the configured loss model makes expect (Bernoulli, Gilbert-Elliott)
    outside_ticks: int  # ticks at which the premise did not hold for the whole team
    outside_fraction: float
    restored: int  # times the guarantee came back after being lost
    records_complete: bool  # every agent's record of its violations was received whole (else: no re-entry)
    outside: list[list[float]]  # the first [start, end) intervals outside the guarantee, s
    outside_total: int


class Delay(Record):
    """Detection delays of one fault over its observers (s after the onset)."""

    first: float | None = None  # s after the onset, first observer
    median: float | None = None
    last: float | None = None  # None unless every observer detected it


class TimeToClear(Record):
    """How long the alarms on a fault took to clear after its end (s)."""

    median: float | None = None  # s after the fault's end
    last: float | None = None


class FaultScore(Record):
    """How the observers did on one fault (``spec`` is the fault entry as in the scenario)."""

    index: int = Field(ge=0)
    robot: int = Field(ge=1)
    kind: str
    start: float
    end: float | None
    injected: bool = False
    spec: dict[str, Any]
    observed: bool  # the run was recorded past the fault's start
    detected_by: dict[str, float | None]  # observer -> first alarm time during the fault
    cleared_by: dict[str, float | None] | None  # observer -> time after the end from which it stays clear
    detected_by_any: bool
    detected_by_all: bool
    delay: Delay
    isolation_correct: bool
    wrongly_flagged: list[int]
    time_to_clear: TimeToClear | None
    network_impaired_at_detection: bool | None


class FalseAlarm(Record):
    """An alarm raised on a robot outside its fault windows."""

    observer: int = Field(ge=1)
    target: int = Field(ge=1)
    t: float
    network_impaired: bool
    # the premise of the proof held for the whole team up to this alarm (every Y and pose every agent
    # used was within the age bound, or every violation had been accounted for: docs/math.md, "what the
    # guarantee says"); left out where nothing is proven
    premise_held: bool | None = None

    @model_serializer(mode="wrap")
    def _without_unproven(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out = handler(self)
        if out.get("premise_held") is None:
            out.pop("premise_held", None)
        return out


class MessageFaultScore(Record):
    """A message fault (frozen_y, biased_y, silent) of robot ``robot``: who raised what during it, on
    which robots it was (wrongly) blamed, and whether it showed up as a communication fault."""

    index: int = Field(ge=0)
    robot: int = Field(ge=1)
    kind: str
    start: float
    end: float | None
    injected: bool = False
    spec: dict[str, Any]
    observed: bool
    alarms: dict[str, list[int]]  # observer -> robots it raised alarms on during the fault
    attributed_to: list[int]  # robots flagged during the fault (the fault's robot included if it was)
    link_alarmed_by: dict[str, float | None]  # observer -> first communication alarm on this robot's Y
    seen_as_communication_fault: bool


class MissedDetection(Record):
    """A fault that an observer never flagged."""

    robot: int = Field(ge=1)
    kind: str
    start: float
    observer: int = Field(ge=1)


class Score(Record):
    """The scoring of one run's alarms against its faults."""

    faults: list[FaultScore]
    message_faults: list[MessageFaultScore]
    false_alarms: list[FalseAlarm]
    false_alarm_rate_per_robot_hour: float
    false_alarms_while_impaired: int
    alarms_raised: int
    alarms_raised_while_impaired: int
    missed_detections: list[MissedDetection]


class LinkFigures(Record):
    """One directed link j -> i: what was configured and what the receiver i measured."""

    configured: dict[str, Any]  # link settings and cut windows [[start, end or null], ...]
    sent: int | None
    offered: int | None
    dropped: int
    dropped_cut: int | None
    dropped_loss: int | None
    measured_loss: float | None
    duplicated: int | None
    delivered: int | None
    stale: int | None
    latency_s: Percentiles | None
    delay_s: Percentiles | None
    age_s: Percentiles | None


class NetworkFigures(Record):
    """What the links did over the run, by link ``j->i``."""

    links: dict[str, LinkFigures]  # "j->i"


class DropsByProcess(Record):
    """Messages that did not decode, by the process that dropped them."""

    recorder: Drops
    agents: dict[str, Drops]
    plant: Drops | None


class CpuSeconds(Record):
    """CPU time of the run: the orchestrator's and its children's."""

    children: float
    orchestrator: float


class Timing(Record):
    """How the emulator kept time (absent in the lockstep runner)."""

    wall_s: float
    missed_ticks: dict[str, int]
    missed_tick_fraction: float | None
    agent_cpu_per_tick_s: dict[str, Percentiles]
    cpu_s: CpuSeconds


class LostAgent(Record):
    """An agent whose liveliness token went away, and when."""

    robot: int = Field(ge=1)
    t: float


class Summary(Record):
    """``summary.json``."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    scenario: str
    runner: Literal["lockstep", "emulator"]
    seed: int
    threshold: str
    duration: float
    recorded_until: float
    robots: int
    age_bound: AgeBoundRecord | None
    guarantee: GuaranteeRecord | None = None  # where the thresholds are proven
    faults: list[FaultScore]
    message_faults: list[MessageFaultScore]
    false_alarms: list[FalseAlarm]
    false_alarm_rate_per_robot_hour: float
    false_alarms_while_impaired: int
    alarms_raised: int
    alarms_raised_while_impaired: int
    missed_detections: list[MissedDetection]
    link_alarms: list[LinkAlarmSpan]  # the first spans by start (all of them unless link_alarms_total says more)
    link_alarms_total: int | None = None  # spans in the run (None: a summary from before the count)
    plant_events: list[PlantEventRecord]
    dropped: DropsByProcess
    agents: dict[str, AgentStats]
    network: NetworkFigures
    plant: PlantStats | None
    recovery: RecoveryStats | None = None  # the team's, with agents.recovery.enabled (docs/recovery.md)
    # emulator only
    run_id: str | None = None
    interrupted: str | None = None
    timeline: list[dict[str, Any]] = []
    lost_agents: list[LostAgent] = []
    rejoined_agents: list[LostAgent] = []
    process_exit: dict[str, str] = {}
    timing: Timing | None = None

    @property
    def link_alarm_count(self) -> int:
        """Communication alarm spans of the run, listed or not."""
        return len(self.link_alarms) if self.link_alarms_total is None else self.link_alarms_total


SIGNIFICANT = 6  # digits kept of every float in summary.json: us in a minute-long run, 1e-6 relative elsewhere


def rounded(value: Any) -> Any:
    """``value`` (JSON data) with every float to :data:`SIGNIFICANT` significant digits."""
    if isinstance(value, float):
        return float(f"{value:.{SIGNIFICANT}g}")
    if isinstance(value, dict):
        return {key: rounded(item) for key, item in value.items()}
    if isinstance(value, list):
        return [rounded(item) for item in value]
    return value


def summary_json(summary: Summary) -> str:
    """``summary.json``'s text: floats rounded (:func:`rounded`), two-space indents."""
    return json.dumps(rounded(summary.model_dump(mode="json")), indent=2)


def read_summary(path: Path) -> Summary:
    """A results folder's ``summary.json``; raises :class:`ZenfdiError` when it is not one."""
    try:
        return Summary.model_validate_json(path.read_text())
    except OSError as exc:
        raise ZenfdiError(f"{path}: cannot read the summary ({exc.strerror})") from None
    except ValueError as exc:
        first = str(exc).splitlines()
        raise ZenfdiError(f"{path}: expected a zenfdi summary but {first[1] if len(first) > 1 else exc}") from None
