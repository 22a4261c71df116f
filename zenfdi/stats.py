"""Figures the processes keep and report at the end of a run: drop counters, percentiles, and the
typed final statistics of an agent and of the plant (sent on ``stats/<i>`` and ``plant/stats``).

The final statistics are pydantic models in strict mode: a receiver validates them exactly (no bool
for an int, no NaN), so a forged or truncated statistics message is dropped, never merged.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from ddsketch import DDSketch
from ddsketch.mapping import LogarithmicMapping
from pydantic import BaseModel, ConfigDict, Field


class Record(BaseModel):
    """Base of every received or written record: strict, frozen, unknown keys rejected, finite numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class Percentiles(Record):
    """p50, p99 and max of a sample (None when empty)."""

    count: int = Field(ge=0)
    p50: float | None = None
    p99: float | None = None
    max: float | None = None


class Quantiles:
    """A stream of values kept in constant memory: exact count and maximum, median and 99th percentile
    within 0.1 % (a DDSketch), whatever the length of the run.

    A DDSketch files each value under the key of its logarithmic bin and keeps only the count per key.
    Values are tallied here by that very key (the sketch's own mapping) and handed over in bulk, one
    representative of each bin with the bin's count as weight: the same bins with the same counts, so
    the same quantiles as adding them one by one, for a fraction of the cost.
    """

    RELATIVE_ACCURACY = 0.001
    MAPPING = LogarithmicMapping(RELATIVE_ACCURACY)  # the mapping a DDSketch of this accuracy bins with
    TALLY = 4096  # bins tallied before they go to the sketch
    BUFFER = 512  # values held as they came before they are binned (a list append per value)

    def __init__(self) -> None:
        self._sketch = DDSketch(relative_accuracy=self.RELATIVE_ACCURACY)
        self._values: list[float] = []  # added, not binned yet
        self._above: Counter[int] = Counter()  # key -> count, of the positive values
        self._below: Counter[int] = Counter()  # key of -value -> count, of the negative values
        self._zeros = 0  # values too small for a bin: the sketch counts them as zeros
        self._count = 0  # binned
        self._largest = -math.inf  # of the binned

    def add(self, value: float) -> None:
        values = self._values
        values.append(value)
        if len(values) >= self.BUFFER:
            self._bin()

    @property
    def count(self) -> int:
        return self._count + len(self._values)

    @property
    def largest(self) -> float:
        return max(self._largest, max(self._values, default=-math.inf))

    def _bin(self) -> None:
        """The values held, filed under their keys, by the very arithmetic of the sketch's mapping."""
        values, self._values = self._values, []
        if not values:
            return
        self._count += len(values)
        array = np.asarray(values, dtype=float)
        self._largest = max(self._largest, float(np.fmax.reduce(array)))  # fmax: a NaN is not the largest
        smallest = self.MAPPING.min_possible
        above, below = array[array > smallest], -array[array < -smallest]
        self._above.update(self._keys(above).tolist())
        self._below.update(self._keys(below).tolist())
        self._zeros += len(array) - len(above) - len(below)
        if len(self._above) + len(self._below) >= self.TALLY:
            self._hand_over()

    @classmethod
    def _keys(cls, values: np.ndarray) -> np.ndarray:
        """``MAPPING.key(v)`` of each of ``values`` (M,) > 0, to the bit: numpy's logarithm may differ
        from the C library's by an ulp, which changes a key only when the scaled logarithm is within
        rounding of an integer; those few are keyed one by one, by the mapping itself."""
        mapping = cls.MAPPING
        scaled = np.log(values) / math.log(2.0) * mapping._multiplier  # the key's own terms
        keys = np.ceil(scaled) + mapping._offset
        near = np.flatnonzero(np.abs(scaled - np.rint(scaled)) < 1e-6 * np.maximum(1.0, np.abs(scaled)))
        keys = keys.astype(np.int64)
        for k in near.tolist():
            keys[k] = mapping.key(float(values[k]))
        return keys

    def _flush(self) -> None:
        """Everything added, in the sketch."""
        self._bin()
        self._hand_over()

    def _hand_over(self) -> None:
        """The bins tallied so far to the sketch, one representative per bin weighted by its count."""
        value = self.MAPPING.value
        for key, times in self._above.items():
            self._sketch.add(value(key), float(times))
        for key, times in self._below.items():
            self._sketch.add(-value(key), float(times))
        if self._zeros:
            self._sketch.add(0.0, float(self._zeros))
        self._above.clear()
        self._below.clear()
        self._zeros = 0

    def summary(self) -> Percentiles:
        self._flush()
        if not self.count:
            return Percentiles(count=0)
        p50, p99 = self._sketch.get_quantile_value(0.5), self._sketch.get_quantile_value(0.99)
        return Percentiles(
            count=self.count,
            p50=float(min(p50, self.largest)) if p50 is not None else None,
            p99=float(min(p99, self.largest)) if p99 is not None else None,
            max=float(self.largest),
        )


class Drops(Record):
    """Messages dropped because they did not decode, by kind, with the last reason."""

    total: int = Field(ge=0)
    by_kind: dict[str, int] = {}
    last_reason: dict[str, str] = {}
    by_cause: dict[str, int] = {}  # "<kind>: <cause>" -> count (undecodable, wrong sender, queue full, ...)


UNDECODABLE = "undecodable"
QUEUE_FULL = "queue full"  # dropped by the receiving subscription's bounded queue before any decoding


@dataclass
class DropCounter:
    """Messages dropped (did not decode, implausible, lost in a full receive queue), by key kind and by
    cause, with the last reason seen."""

    counts: Counter[str] = field(default_factory=Counter)
    last_reason: dict[str, str] = field(default_factory=dict)
    causes: Counter[str] = field(default_factory=Counter)
    seen_overflow: dict[int, int] = field(default_factory=dict)  # id(subscription) -> its overflow counted so far

    def drop(self, kind: str, reason: str, cause: str = UNDECODABLE, times: int = 1) -> None:
        self.counts[kind] += times
        self.causes[f"{kind}: {cause}"] += times
        self.last_reason[kind] = reason[:300]

    def reject(self, kind: str, error: Exception) -> None:
        """Count a message whose decoding or plausibility check raised ``error``."""
        self.drop(kind, str(error), getattr(error, "cause", UNDECODABLE))

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> Drops:
        return Drops(
            total=self.total, by_kind=dict(self.counts), last_reason=dict(self.last_reason), by_cause=dict(self.causes)
        )


class LinkStats(Record):
    """What agent i measured of one in-neighbour j (the link j -> i)."""

    received: int = Field(ge=0)  # decoded and released by the link model
    stale: int = Field(ge=0)  # not newer than the Y_j in use, or already held (late, duplicated)
    implausible: int = Field(default=0, ge=0)  # header impossible for its sender (tick grid, clock)
    overflow: int = Field(default=0, ge=0)  # dropped by a full playout buffer (a flood)
    recovered: int = Field(default=0, ge=0)  # held from the recovery path (in received too)
    offered: int = Field(ge=0)  # valid messages handed to the link model
    dropped_cut: int = Field(ge=0)  # down window, partition, absent switching arc
    dropped_loss: int = Field(ge=0)  # Bernoulli or burst loss
    duplicated: int = Field(ge=0)
    timed_out_ticks: int = Field(ge=0)  # ticks at which Y_j was older than network.neighbour_timeout
    latency_s: Percentiles  # publish -> receipt (transport only)
    delay_s: Percentiles  # publish -> release by the link model
    age_s: Percentiles  # on the tick grid: tick that uses it - tick that published it


class RecoveryStats(Record):
    """What agent i's recovery cost and brought (docs/recovery.md): as a receiver, then as a sender."""

    requests: int = Field(ge=0)  # requests sent
    request_bytes: int = Field(ge=0)
    asked: int = Field(ge=0)  # Y named in them
    replies: int = Field(ge=0)  # Y sent again that came back over the transport
    reply_bytes: int = Field(ge=0)
    lost_request: int = Field(ge=0)  # of those, dropped because the emulated link lost their request
    lost_reply: int = Field(ge=0)  # of those, lost by the emulated link on their way back
    in_time: int = Field(ge=0)  # recovered Y taken into the playout buffer by their last usable tick
    too_late: int = Field(ge=0)  # recovered Y that came after it (or after a newer Y was in use)
    redundant: int = Field(ge=0)  # recovered Y already held (the original arrived after all)
    served: int = Field(ge=0)  # Y this agent sent again as a sender
    served_bytes: int = Field(ge=0)
    refused: int = Field(ge=0)  # requests it did not answer: undecodable, or from a robot it may not serve
    implausible: int = Field(default=0, ge=0)  # Y sent again inside a carrier Y that were impossible: dropped


def total_recovery(stats: list[RecoveryStats]) -> RecoveryStats | None:
    """The team's recovery figures: every agent's summed (None when no agent recovers)."""
    if not stats:
        return None
    return RecoveryStats(**{name: sum(getattr(s, name) for s in stats) for name in RecoveryStats.model_fields})


class LoopTiming(Record):
    """How a process's fixed-rate loop kept its deadlines (absent in the lockstep runner)."""

    scheduled: int = Field(ge=0)  # deadlines passed
    missed: int = Field(ge=0)  # skipped because they started a whole period late
    skips: list[list[int]] = []  # [step run, steps skipped before it], the first 50
    lateness_s: Percentiles  # deadline -> start of the step
    cpu_per_step_s: Percentiles
    cpu_process_s: float = Field(ge=0.0)  # CPU time of the whole process, start-up included
    stopped_by: str


AccommodationKind = Literal["exclude", "halt", "compensate", "settled"]


class AccommodationEvent(Record):
    """What an agent's accommodation did (agents/accommodation/team.py, ``Event``): ``kind`` exclude, halt,
    compensate (its estimator started) or settled (frozen, ``value`` the estimate), at run time t."""

    t: float
    observer: int = Field(ge=1)  # the robot whose agent did it
    kind: AccommodationKind
    robot: int = Field(ge=1)  # the robot it is about
    value: list[float] = []


class AgentStats(Record):
    """An agent's final statistics: ticks, messages, drops, links, pose age, loop timing, and what its
    accommodation did (the events the run's ``accommodation.json`` is scored on, either runner)."""

    robot: int = Field(ge=1)
    ticks: int = Field(ge=0)  # ticks stepped
    catch_up_ticks: int = Field(ge=0)  # ticks stepped late, after their deadline was missed
    published: int = Field(ge=0)  # Y messages sent
    dropped: Drops
    links: dict[str, LinkStats]  # by in-neighbour number
    pose_age_s: Percentiles  # |tick time - pose time| of the own measurement used
    loop: LoopTiming | None = None
    # [sender, seq used, first tick, last tick]: runs of ticks that used a Y beyond the age bound
    # (base lag + window), and how many runs were not kept (docs/math.md, "a guarantee that comes back")
    violations: list[list[int]] = []
    violations_dropped: int = Field(default=0, ge=0)
    recovery: RecoveryStats | None = None  # with agents.recovery.enabled
    accommodation: list[AccommodationEvent] = []  # with an accommodation mode other than none, in time order


class PlantEventRecord(Record):
    """One plant event (a command timed out, resumed, ...) at run time t."""

    t: float
    what: str
    robot: int = Field(ge=1)


class PlantStats(Record):
    """The plant's final statistics: steps, drops, events, loop timing."""

    steps: int = Field(ge=0)
    dropped: Drops
    events: list[PlantEventRecord]
    loop: LoopTiming | None = None
