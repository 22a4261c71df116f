"""Scoring a run from its alarm events (pure: no I/O).

- detection: observer i detects fault f on robot k at the first time in [start, end) at which its alarm
  on k is active (a raise at or after start, or start itself if the alarm was already up);
- clearing (temporary faults): the time after ``end`` from which the alarm on k stays clear to the end
  of the run (None while it is still up at the end);
- false alarm: an alarm *raised* on a robot while that robot has no active fault (raised before a
  fault's start, or after its end, counts; one raised during a fault and lasting past its end does not).
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence
from typing import Any


def alarm_intervals(events: Iterable[dict[str, Any]], duration: float) -> dict[tuple[int, int], list[list[float]]]:
    """(observer, target) -> [[raised_t, cleared_t], ...] with cleared_t = inf while still up."""
    intervals: dict[tuple[int, int], list[list[float]]] = {}
    for event in sorted(events, key=lambda e: e["t"]):
        pair = (event["observer"], event["target"])
        spans = intervals.setdefault(pair, [])
        if event["raised"]:
            if not spans or spans[-1][1] != float("inf"):
                spans.append([event["t"], float("inf")])
        elif spans and spans[-1][1] == float("inf"):
            spans[-1][1] = event["t"]
    return intervals


def _fault_windows(faults: Sequence[dict[str, Any]], robot: int) -> list[tuple[float, float]]:
    return [(f["start"], f["end"] if f["end"] is not None else float("inf")) for f in faults if f["robot"] == robot]


def score(faults: Sequence[dict[str, Any]], events: Sequence[dict[str, Any]], count: int, duration: float) -> dict[str, Any]:
    """``faults``: dicts with robot, kind, start, end (None: to the end); ``events``: alarm raises/clears
    with t, observer, target, raised. Robots are 1-based."""
    intervals = alarm_intervals(events, duration)
    observers = range(1, count + 1)
    scored_faults = []
    for fault in faults:
        k, start, end = fault["robot"], fault["start"], fault["end"]
        stop = end if end is not None else float("inf")
        detected_by: dict[str, float | None] = {}
        cleared_by: dict[str, float | None] = {}
        for i in observers:
            spans = intervals.get((i, k), [])
            first = None
            for raised, cleared in spans:
                if cleared > start and raised < stop:
                    first = max(raised, start)
                    break
            detected_by[str(i)] = first
            if end is not None:
                if spans and spans[-1][1] == float("inf"):
                    cleared_by[str(i)] = None
                else:
                    last_clear = max((c for _, c in spans), default=end)
                    cleared_by[str(i)] = max(end, last_clear)
        delays = sorted(t - start for t in detected_by.values() if t is not None)
        scored_faults.append(
            {
                **fault,
                "detected_by": detected_by,
                "cleared_by": cleared_by if end is not None else None,
                "detected_by_any": bool(delays),
                "detected_by_all": len(delays) == count,
                "delay": {
                    "first": delays[0] if delays else None,
                    "median": statistics.median(delays) if delays else None,
                    "last": delays[-1] if len(delays) == count else None,
                },
            }
        )
    false_alarms = []
    for event in sorted(events, key=lambda e: e["t"]):
        if not event["raised"]:
            continue
        windows = _fault_windows(faults, event["target"])
        if not any(a <= event["t"] < b for a, b in windows):
            false_alarms.append({"observer": event["observer"], "target": event["target"], "t": event["t"]})
    missed = [
        {"robot": f["robot"], "kind": f["kind"], "start": f["start"], "observer": int(i)}
        for f in scored_faults
        for i, t in f["detected_by"].items()
        if t is None
    ]
    robot_hours = count * duration / 3600.0
    return {
        "faults": scored_faults,
        "false_alarms": false_alarms,
        "false_alarm_rate_per_robot_hour": len(false_alarms) / robot_hours if robot_hours else 0.0,
        "missed_detections": missed,
    }
