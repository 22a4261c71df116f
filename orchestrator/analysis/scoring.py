"""Scoring a run from its alarm events (pure: no I/O).

- detection: observer i detects fault f on robot k at the first time in [start, end) at which its alarm
  on k is active (a raise at or after start, or start itself if the alarm was already up);
- clearing (temporary faults): the time after ``end`` from which the alarm on k stays clear to the end
  of the run (None while it is still up at the end);
- false alarm: an alarm *raised* on a robot while that robot has no active actuator or measurement
  fault and no message fault is active (raised before a fault's start, or after its end, counts; one
  raised during a fault and lasting past its end does not). Each says whether the age bound held;
- message faults (frozen_y, biased_y, silent) are their own category: the alarms raised while one is
  active are attributed to it (with the robots they blamed), not counted as false alarms, and it is
  never a missed detection.
"""

from __future__ import annotations

import math
import statistics
from array import array
from collections.abc import Callable, Iterable, Sequence
from typing import NamedTuple

import numpy as np

from zenfdi.network import cut_windows
from zenfdi.orchestrator.results.summary import (
    AlarmRecord,
    Delay,
    FalseAlarm,
    FaultScore,
    LinkAlarmRecord,
    LinkAlarmSpan,
    MessageFaultScore,
    MissedDetection,
    Score,
    TimeToClear,
)
from zenfdi.scenario import MESSAGE_FAULT_TYPES, Fault, LinkSettings, Network

INF = float("inf")
Spans = dict[tuple[int, int], list[list[float]]]


def alarm_intervals(events: Iterable[AlarmRecord]) -> Spans:
    """(observer, target) -> [[raised_t, cleared_t], ...] with cleared_t = inf while still up."""
    intervals: Spans = {}
    for event in sorted(events, key=lambda e: e.t):
        spans = intervals.setdefault((event.observer, event.target), [])
        if event.raised:
            if not spans or spans[-1][1] != INF:
                spans.append([event.t, INF])
        elif spans and spans[-1][1] == INF:
            spans[-1][1] = event.t
    return intervals


class LinkAlarmSpans:
    """Every raise of a communication alarm with its clearing, built as the events arrive, in compact
    columns (about 32 B a span, where the events themselves would take some 500 B): a run whose
    links alarm thousands of times holds kilobytes, not the events."""

    def __init__(self) -> None:
        self.start = array("d")  # s
        self.end = array("d")  # s; inf while still up
        self.worst_age = array("d")  # s at the raise; nan: never heard
        self.observer = array("i")
        self.source = array("i")  # robot, or 0: the own pose
        self._open: dict[tuple[int, int], int] = {}

    @classmethod
    def of(cls, events: Iterable[LinkAlarmRecord]) -> LinkAlarmSpans:
        spans = cls()
        for event in sorted(events, key=lambda e: e.t):
            spans.add(event)
        return spans

    def add(self, event: LinkAlarmRecord) -> None:
        """One change; those of one (observer, source) pair must come in time order."""
        pair = (event.observer, event.source)
        if event.raised and pair not in self._open:
            self._open[pair] = len(self.start)
            self.start.append(event.t)
            self.end.append(INF)
            self.worst_age.append(math.nan if event.age is None else event.age)
            self.observer.append(event.observer)
            self.source.append(event.source)
        elif not event.raised and pair in self._open:
            self.end[self._open.pop(pair)] = event.t

    def __len__(self) -> int:
        return len(self.start)

    def listed(self, limit: int) -> list[LinkAlarmSpan]:
        """The first ``limit`` spans by start time, as records."""
        order = sorted(range(len(self)), key=lambda n: self.start[n])[:limit]
        return [
            LinkAlarmSpan(
                observer=self.observer[n],
                source=self.source[n],
                start=self.start[n],
                end=None if self.end[n] == INF else self.end[n],
                worst_age=None if math.isnan(self.worst_age[n]) else self.worst_age[n],
            )
            for n in order
        ]

    def columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Copies of (observer, source, start, end) as arrays."""
        return np.array(self.observer), np.array(self.source), np.array(self.start), np.array(self.end)

    def first_raised(self, observer: int, source: int, start: float, stop: float) -> float | None:
        """The earliest raise by ``observer`` about ``source`` in [start, stop), if any."""
        observers, sources, starts, _ = self.columns()
        times = starts[(observers == observer) & (sources == source) & (starts >= start) & (starts < stop)]
        return float(times.min()) if times.size else None


class Premise:
    """Whether the premise of the proof held for the whole team up to time t: no communication alarm
    (an age beyond the bound) anywhere before t, or, with ``outside`` intervals [start, end) of the
    guarantee (:mod:`zenfdi.orchestrator.analysis.guarantee`), t in none of them. None when nothing is
    proven."""

    def __init__(
        self, spans: LinkAlarmSpans | None, proven: bool, outside: Sequence[tuple[float, float]] | None = None
    ) -> None:
        self.proven = proven
        if outside is None:
            _, _, start, _ = (spans or LinkAlarmSpans()).columns()
            outside = [(float(start.min()), INF)] if start.size else []
        self.outside = list(outside)

    def held(self, t: float) -> bool | None:
        if not self.proven:
            return None
        return not any(start <= t < end for start, end in self.outside)


def _actuator_or_measurement_on(faults: Sequence[Fault], robot: int, t: float) -> bool:
    return any(f.robot == robot and f.active(t) and not isinstance(f, MESSAGE_FAULT_TYPES) for f in faults)


def _message_fault_at(faults: Sequence[Fault], t: float) -> bool:
    return any(isinstance(f, MESSAGE_FAULT_TYPES) and f.active(t) for f in faults)


def explained(faults: Sequence[Fault], event: AlarmRecord) -> bool:
    """An alarm is no false alarm when its robot has a fault, or a message fault is corrupting estimates."""
    return _actuator_or_measurement_on(faults, event.target, event.t) or _message_fault_at(faults, event.t)


def _first_detection(spans: list[list[float]], start: float, stop: float) -> float | None:
    for raised, cleared in spans:
        if cleared > start and raised < stop:
            return max(raised, start)
    return None


def _cleared_at(spans: list[list[float]], end: float) -> float | None:
    if spans and spans[-1][1] == INF:
        return None
    return max(end, max((c for _, c in spans), default=end))


def score_fault(
    index: int,
    fault: Fault,
    faults: Sequence[Fault],
    events: Sequence[AlarmRecord],
    intervals: Spans,
    count: int,
    recorded_until: float,
    impaired: Callable[[float], bool],
    injected: bool = False,
) -> FaultScore:
    """Detections, clearings, delays and isolation of one actuator or measurement fault."""
    k, start, end, stop = fault.robot, fault.start, fault.end, fault.stop_time
    observers = range(1, count + 1)
    detected_by = {str(i): _first_detection(intervals.get((i, k), []), start, stop) for i in observers}
    cleared_by = {str(i): _cleared_at(intervals.get((i, k), []), end) for i in observers} if end is not None else None
    delays = sorted(t - start for t in detected_by.values() if t is not None)
    wrongly_flagged = sorted(
        {e.target for e in events if e.raised and start <= e.t < stop and not explained(faults, e)}
    )
    clears = sorted(c - end for c in (cleared_by or {}).values() if c is not None) if end is not None else []
    return FaultScore(
        index=index,
        robot=k,
        kind=fault.kind,
        start=start,
        end=end,
        injected=injected,
        spec=fault.model_dump(mode="json"),
        observed=recorded_until > start,
        detected_by=detected_by,
        cleared_by=cleared_by,
        detected_by_any=bool(delays),
        detected_by_all=len(delays) == count,
        delay=Delay(
            first=delays[0] if delays else None,
            median=statistics.median(delays) if delays else None,
            last=delays[-1] if len(delays) == count else None,
        ),
        isolation_correct=bool(delays) and not wrongly_flagged,
        wrongly_flagged=wrongly_flagged,
        time_to_clear=None
        if end is None
        else TimeToClear(
            median=statistics.median(clears) if clears else None,
            last=clears[-1] if len(clears) == count else None,
        ),
        network_impaired_at_detection=impaired(start + delays[0]) if delays else None,
    )


def score_message_fault(
    index: int,
    fault: Fault,
    events: Sequence[AlarmRecord],
    spans: LinkAlarmSpans,
    count: int,
    recorded_until: float,
    injected: bool = False,
) -> MessageFaultScore:
    """Who raised what during a message fault, whom it blamed, and whether a link alarm saw it."""
    start, stop = fault.start, fault.stop_time
    raised = [e for e in events if e.raised and start <= e.t < stop]
    observers = range(1, count + 1)
    link_alarmed_by: dict[str, float | None] = {}
    for i in observers:
        link_alarmed_by[str(i)] = spans.first_raised(i, fault.robot, start, stop)
    return MessageFaultScore(
        index=index,
        robot=fault.robot,
        kind=fault.kind,
        start=start,
        end=fault.end,
        injected=injected,
        spec=fault.model_dump(mode="json"),
        observed=recorded_until > start,
        alarms={str(i): sorted({e.target for e in raised if e.observer == i}) for i in observers},
        attributed_to=sorted({e.target for e in raised}),
        link_alarmed_by=link_alarmed_by,
        seen_as_communication_fault=any(t is not None for t in link_alarmed_by.values()),
    )


def false_alarms(
    faults: Sequence[Fault], events: Sequence[AlarmRecord], impaired: Callable[[float], bool], premise: Premise
) -> list[FalseAlarm]:
    """Every alarm raised on a robot with no fault active at that moment (and no message fault)."""
    return [
        FalseAlarm(
            observer=e.observer,
            target=e.target,
            t=e.t,
            network_impaired=impaired(e.t),
            premise_held=premise.held(e.t),
        )
        for e in sorted(events, key=lambda e: e.t)
        if e.raised and not explained(faults, e)
    ]


def score(
    faults: Sequence[Fault],
    events: Sequence[AlarmRecord],
    count: int,
    duration: float,
    impaired: Callable[[float], bool] | None = None,
    injected: frozenset[int] = frozenset(),
    recorded_until: float | None = None,
    link_spans: LinkAlarmSpans | None = None,
    proven: bool = False,
    outside: Sequence[tuple[float, float]] | None = None,
) -> Score:
    """Score ``events`` against ``faults`` for a team of ``count`` robots over ``duration`` s;
    ``impaired(t)`` says whether the network was impaired at t; ``injected`` lists the indices of
    faults added at run time; ``link_spans`` the communication alarms; ``proven`` whether the thresholds
    are proven, and ``outside`` the intervals outside their guarantee (else: from the first
    communication alarm on).

    Isolation is correct for a fault when some observer flags its robot during the fault and no
    observer raises an unexplained alarm on another robot during that time.
    """
    impaired = impaired or (lambda t: False)
    link_spans = link_spans or LinkAlarmSpans()
    recorded = duration if recorded_until is None else recorded_until
    intervals = alarm_intervals(events)
    scored, message_faults = [], []
    for index, fault in enumerate(faults):
        if isinstance(fault, MESSAGE_FAULT_TYPES):
            message_faults.append(
                score_message_fault(index, fault, events, link_spans, count, recorded, index in injected)
            )
        else:
            scored.append(
                score_fault(index, fault, faults, events, intervals, count, recorded, impaired, index in injected)
            )
    wrong = false_alarms(faults, events, impaired, Premise(link_spans, proven, outside))
    missed = [
        MissedDetection(robot=f.robot, kind=f.kind, start=f.start, observer=int(i))
        for f in scored
        if f.observed
        for i, t in f.detected_by.items()
        if t is None
    ]
    robot_hours = count * duration / 3600.0
    return Score(
        faults=scored,
        message_faults=message_faults,
        false_alarms=wrong,
        false_alarm_rate_per_robot_hour=len(wrong) / robot_hours if robot_hours else 0.0,
        false_alarms_while_impaired=sum(a.network_impaired for a in wrong),
        alarms_raised=sum(1 for e in events if e.raised),
        alarms_raised_while_impaired=sum(1 for e in events if e.raised and impaired(e.t)),
        missed_detections=missed,
    )


class LinkChangeAt(NamedTuple):
    """A runtime link change (``zenfdi inject link``): from run time t on, source -> target has settings."""

    t: float
    source: int
    target: int
    settings: LinkSettings


def impairment(
    network: Network, arcs: Sequence[tuple[int, int]], link_changes: Sequence[LinkChangeAt] = ()
) -> Callable[[float], bool]:
    """``t -> whether any link of the run was impaired at t`` (settings, cuts, runtime changes)."""
    cuts = [w for j, i in arcs for w in cut_windows(network, j, i)]
    static = any(network.settings(j, i).impaired() for j, i in arcs)
    changes = sorted(link_changes, key=lambda c: c.t)

    def impaired(t: float) -> bool:
        if any(a <= t < b for a, b in cuts):
            return True
        if not changes:
            return static
        state = {(j, i): network.settings(j, i).impaired() for j, i in arcs}
        for change in changes:
            if change.t <= t:
                state[(change.source, change.target)] = change.settings.impaired()
        return any(state.values())

    return impaired
