"""Scoring of alarm events into detections, clearings and false alarms."""

from __future__ import annotations

import tracemalloc

from zenfdi.orchestrator.analysis.scoring import LinkAlarmSpans, score
from zenfdi.orchestrator.results.summary import AlarmRecord, LinkAlarmRecord
from zenfdi.scenario import StopFault


def event(t: float, observer: int, target: int, raised: bool) -> AlarmRecord:
    return AlarmRecord(t=t, observer=observer, target=target, raised=raised, residual=0.0, threshold=0.0)


def stop(robot: int, start: float, end: float | None) -> StopFault:
    return StopFault(robot=robot, kind="stop", start=start, end=end)


def test_detection_clearing_and_false_alarms():
    faults = [stop(2, 10.0, 20.0)]
    events = [
        event(5.0, 1, 2, True),  # before the fault: false alarm, still up at onset
        event(11.0, 2, 2, True),
        event(21.0, 2, 2, False),  # raised during the fault, lasting past its end: not false
        event(25.0, 1, 2, False),
        event(30.0, 3, 2, True),  # after the end: false
        event(31.0, 3, 2, False),
        event(12.0, 3, 1, True),  # robot 1 is never faulty
    ]
    result = score(faults, events, count=3, duration=40.0)
    fault = result.faults[0]
    assert fault.detected_by == {"1": 10.0, "2": 11.0, "3": None}
    assert fault.cleared_by == {"1": 25.0, "2": 21.0, "3": 31.0}
    assert (fault.delay.first, fault.delay.median, fault.delay.last) == (0.0, 0.5, None)
    assert not fault.detected_by_all and fault.detected_by_any
    assert [(a.observer, a.target, a.t) for a in result.false_alarms] == [(1, 2, 5.0), (3, 1, 12.0), (3, 2, 30.0)]
    assert [(m.robot, m.kind, m.start, m.observer) for m in result.missed_detections] == [(2, "stop", 10.0, 3)]
    assert fault.wrongly_flagged == [1] and not fault.isolation_correct


def test_alarm_still_up_at_the_end_never_clears():
    result = score([stop(1, 1.0, 2.0)], [event(1.5, 1, 1, True)], count=1, duration=10.0)
    assert result.faults[0].cleared_by == {"1": None}


def test_alarms_are_marked_when_the_network_was_impaired():
    events = [event(5.0, 1, 2, True), event(12.0, 2, 1, True), event(30.0, 3, 2, True)]
    result = score([stop(1, 10.0, None)], events, count=3, duration=40.0, impaired=lambda t: 4.0 <= t < 20.0)
    assert [a.network_impaired for a in result.false_alarms] == [True, False]
    assert result.faults[0].network_impaired_at_detection is True
    assert (result.alarms_raised, result.alarms_raised_while_impaired, result.false_alarms_while_impaired) == (3, 2, 1)


def link(t: float, observer: int, source: int, raised: bool, age: float | None = 0.2) -> LinkAlarmRecord:
    return LinkAlarmRecord(t=t, observer=observer, source=source, raised=raised, age=age)


def test_communication_alarm_spans_pair_each_raise_with_its_clearing_and_mark_false_alarms():
    events = [
        link(1.0, 1, 2, True),
        link(1.5, 1, 2, True),  # already up: the same span
        link(3.0, 1, 2, False),
        link(2.0, 2, 0, True, age=None),  # never cleared, never heard
        link(4.0, 1, 2, True),
    ]
    spans = LinkAlarmSpans.of(events)
    assert [(s.observer, s.source, s.start, s.end, s.worst_age) for s in spans.listed(10)] == [
        (1, 2, 1.0, 3.0, 0.2),
        (2, 0, 2.0, None, None),
        (1, 2, 4.0, None, 0.2),
    ]
    assert len(spans) == 3 and len(spans.listed(2)) == 2
    assert spans.first_raised(1, 2, 2.0, 10.0) == 4.0 and spans.first_raised(2, 2, 0.0, 10.0) is None
    events = [event(0.5, 2, 3, True), event(2.0, 1, 3, True), event(3.5, 1, 3, True), event(2.5, 3, 3, True)]
    # the premise is the whole team's: lost at the first communication alarm anywhere (1.0 s), even at
    # an observer whose own links were fine, and even once that alarm cleared
    result = score([], events, 3, 10.0, link_spans=spans, proven=True)
    held = {(a.observer, a.t): a.premise_held for a in result.false_alarms}
    assert held == {(2, 0.5): True, (1, 2.0): False, (3, 2.5): False, (1, 3.5): False}
    # with intervals outside the guarantee (re-entry), held again outside them
    result = score([], events, 3, 10.0, link_spans=spans, proven=True, outside=[(1.0, 2.2)])
    assert [a.premise_held for a in result.false_alarms] == [True, False, True, True]
    # nothing proven: no premise, and the field is left out of the summary
    unproven = score([], events, 3, 10.0, link_spans=spans)
    assert all(a.premise_held is None for a in unproven.false_alarms)
    assert "premise_held" not in unproven.false_alarms[0].model_dump(mode="json")
    assert result.false_alarms[0].model_dump(mode="json")["premise_held"] is True


def test_a_storm_of_communication_alarms_takes_tens_of_bytes_a_span():
    spans = LinkAlarmSpans()
    tracemalloc.start()
    for n in range(20_000):
        spans.add(link(float(n), 1 + n % 5, 2, n % 2 == 0))
    held = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert len(spans) == 10_000 and held / len(spans) < 64
