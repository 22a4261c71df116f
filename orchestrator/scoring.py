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
from collections.abc import Callable, Iterable, Sequence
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


def score(
    faults: Sequence[dict[str, Any]],
    events: Sequence[dict[str, Any]],
    count: int,
    duration: float,
    impaired: "Callable[[float], bool] | None" = None,
) -> dict[str, Any]:
    """``faults``: dicts with robot, kind, start, end (None: to the end); ``events``: alarm raises/clears
    with t, observer, target, raised; ``impaired(t)``: whether the network was impaired at t. Robots
    are 1-based.

    Isolation is correct for a fault when some observer flags its robot during the fault and no
    observer raises an alarm on a robot without an active fault during that time.
    """
    impaired = impaired or (lambda t: False)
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
        wrongly_flagged = sorted({
            e["target"] for e in events
            if e["raised"] and start <= e["t"] < stop
            and not any(a <= e["t"] < b for a, b in _fault_windows(faults, e["target"]))
        })
        clears = sorted(c - end for c in (cleared_by.values() if end is not None else []) if c is not None)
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
                "isolation_correct": bool(delays) and not wrongly_flagged,
                "wrongly_flagged": wrongly_flagged,
                "time_to_clear": None if end is None else {
                    "median": statistics.median(clears) if clears else None,
                    "last": clears[-1] if len(clears) == count else None,
                },
                "network_impaired_at_detection": impaired(start + delays[0]) if delays else None,
            }
        )
    false_alarms = []
    for event in sorted(events, key=lambda e: e["t"]):
        if not event["raised"]:
            continue
        windows = _fault_windows(faults, event["target"])
        if not any(a <= event["t"] < b for a, b in windows):
            false_alarms.append({"observer": event["observer"], "target": event["target"], "t": event["t"],
                                 "network_impaired": impaired(event["t"])})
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
        "false_alarms_while_impaired": sum(a["network_impaired"] for a in false_alarms),
        "alarms_raised": sum(1 for e in events if e["raised"]),
        "alarms_raised_while_impaired": sum(1 for e in events if e["raised"] and impaired(e["t"])),
        "missed_detections": missed,
    }


def impairment(network: Any, arcs: Sequence[tuple[int, int]], link_changes: Sequence[dict[str, Any]] = ()) -> Callable[[float], bool]:
    """``t -> whether any link of the run was impaired at t`` (settings, cuts, runtime changes)."""
    from zenfdi.network import cut_windows
    from zenfdi.scenario import LinkSettings

    cuts = [w for j, i in arcs for w in cut_windows(network, j, i)]
    static = any(network.settings(j, i).impaired() for j, i in arcs)
    changes = sorted(link_changes, key=lambda c: c["t"])
    keys = ("delay", "jitter", "loss", "burst", "duplicate", "reorder", "reorder_delay")

    def impaired(t: float) -> bool:
        if any(a <= t < b for a, b in cuts):
            return True
        state = {(j, i): network.settings(j, i).impaired() for j, i in arcs} if changes else None
        if state is None:
            return static
        for change in changes:
            if change["t"] <= t:
                state[(change["from"], change["to"])] = LinkSettings(**{k: change[k] for k in keys}).impaired()
        return any(state.values())

    return impaired
