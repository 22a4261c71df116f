"""Scoring the accommodation of a run (docs/accommodation.md, "scoring"): pure functions of its series
(``accommodation.npz``), its events and its alarms, and the ``accommodation.json`` they give.

- centroid error ``||mean_M x - mean_M x_d||`` and formation error
  ``sqrt(mean_M ||(x_i - mean_M x) - (x_d,i - mean_M x_d)||^2)`` over the robots M still in the team
  (every robot with ``none``), x the true positions, x_d the slots the team steers to;
- the fault-free level: the median formation error over the 10 s before the first fault's onset;
- recovery after an exclusion: the time from the exclusion until the formation error stays within
  2 x that level (up to the next fault's onset, or the end);
- an exclusion is right when the robot has an actuator or measurement fault started before it, wrong
  otherwise (the worst outcome, counted apart);
- false alarms after the switch: raised after the first exclusion or settled compensation by an
  observer still in the team on a robot still in the team with no active fault.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from zenfdi.orchestrator.results.summary import AlarmRecord
from zenfdi.scenario import ACTUATOR_FAULT_TYPES, MEASUREMENT_FAULT_TYPES, Fault

LEVEL_WINDOW = 10.0  # s before the first onset that sets the fault-free level
RECOVERY_FACTOR = 2.0


def team_errors(points: np.ndarray, desired: np.ndarray, members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) centroid and (T,) formation errors, m, for positions and slots (T, N, 2) and members (T, N) bool."""
    weight = members[:, :, None].astype(float)
    size = np.maximum(weight.sum(axis=1), 1.0)  # (T, 1)
    centre = (points * weight).sum(axis=1) / size
    centre_d = (desired * weight).sum(axis=1) / size
    centroid = np.linalg.norm(centre - centre_d, axis=1)
    shape = (points - centre[:, None]) - (desired - centre_d[:, None])
    formation = np.sqrt((np.einsum("tnd,tnd->tn", shape, shape) * members).sum(axis=1) / size[:, 0])
    return centroid, formation


def physical(faults: Sequence[Fault]) -> list[Fault]:
    return [f for f in faults if isinstance(f, ACTUATOR_FAULT_TYPES + MEASUREMENT_FAULT_TYPES)]


def faulty_at(faults: Sequence[Fault], robot: int, t: float) -> bool:
    """Whether ``robot`` (1-based) has an actuator or measurement fault started at or before t."""
    return any(f.robot == robot and f.start <= t for f in physical(faults))


def active_fault(faults: Sequence[Fault], robot: int, t: float) -> bool:
    return any(f.robot == robot and bool(f.active(t)) for f in physical(faults))


def recovery(t: np.ndarray, formation: np.ndarray, level: float, start: float, stop: float) -> float | None:
    """s from ``start`` until the formation error stays within RECOVERY_FACTOR x ``level`` up to ``stop``."""
    window = (t >= start) & (t < stop)
    if not window.any():
        return None
    over = np.flatnonzero(window & (formation > RECOVERY_FACTOR * level))
    if not len(over):
        return 0.0
    last = over[-1]
    if last + 1 >= len(t) or t[last + 1] >= stop:
        return None  # still over at the end of the window
    return float(t[last + 1] - start)


def score_accommodation(
    mode: str,
    faults: Sequence[Fault],
    events: Sequence[dict[str, Any]],
    alarms: Sequence[AlarmRecord],
    t: np.ndarray,
    formation: np.ndarray,
    centroid: np.ndarray,
    duration: float,
) -> dict[str, Any]:
    """What ``accommodation.json`` holds (see the module docstring)."""
    onsets = sorted(f.start for f in physical(faults))
    first = onsets[0] if onsets else duration
    before = (t >= max(0.0, first - LEVEL_WINDOW)) & (t < first)
    level = float(np.median(formation[before])) if before.any() else float("nan")
    excluded: dict[int, dict[str, Any]] = {}
    for event in events:
        if event["kind"] == "exclude":
            entry = excluded.setdefault(event["robot"], {"robot": event["robot"], "t": event["t"], "by": []})
            entry["by"].append(event["observer"])
            entry["t"] = min(entry["t"], event["t"])
    for robot, entry in excluded.items():
        entry["rightly"] = faulty_at(faults, robot, entry["t"])
        started = [f.start for f in physical(faults) if f.robot == robot and f.start <= entry["t"]]
        entry["onset_to_exclusion"] = entry["t"] - max(started) if started else None
        later = [s for s in onsets if s > entry["t"]]
        entry["recovery"] = recovery(t, formation, level, entry["t"], later[0] if later else duration)
    compensations: dict[int, dict[str, Any]] = {}
    for event in events:
        if event["kind"] in ("compensate", "settled"):
            entry = compensations.setdefault(event["robot"], {"robot": event["robot"], "start": None, "settled": None})
            if event["kind"] == "compensate":
                entry["start"] = event["t"]
            else:
                entry["settled"], entry["phi_hat"] = event["t"], list(event["value"])
    for robot, entry in compensations.items():
        started = [f.start for f in physical(faults) if f.robot == robot and entry["start"] is not None]
        started = [s for s in started if s <= entry["start"]]
        if entry["settled"] is not None and started:
            entry["onset_to_settled"] = entry["settled"] - max(started)
            later = [s for s in onsets if s > entry["settled"]]
            stop = later[0] if later else duration
            entry["recovery"] = recovery(t, formation, level, entry["settled"], stop)
    switches = [e["t"] for e in excluded.values()] + [c["settled"] for c in compensations.values() if c["settled"]]
    switch = min(switches) if switches else None
    out_at: dict[int, float] = {r: e["t"] for r, e in excluded.items()}
    false_after = []
    if switch is not None:
        for alarm in alarms:
            if not alarm.raised or alarm.t < switch:
                continue
            if any(alarm.t >= out_at.get(r, math.inf) for r in (alarm.observer, alarm.target)):
                continue
            if not active_fault(faults, alarm.target, alarm.t):
                false_after.append({"t": alarm.t, "observer": alarm.observer, "target": alarm.target})
    halts = sorted({(e["observer"], e["robot"]) for e in events if e["kind"] == "halt"})
    return {
        "mode": mode,
        "fault_free_level": level,
        "excluded": sorted(excluded.values(), key=lambda e: e["t"]),
        "excluded_wrongly": sorted(r for r, e in excluded.items() if not e["rightly"]),
        "compensated": sorted(compensations.values(), key=lambda e: e["robot"]),
        "first_switch": switch,
        "false_alarms_after_switch": false_after,
        "halted": [list(h) for h in halts],
        "final_formation_error": float(np.median(formation[t >= duration - 5.0])) if len(t) else None,
        "final_centroid_error": float(np.median(centroid[t >= duration - 5.0])) if len(t) else None,
    }


def write_accommodation(out: Path, series: dict[str, np.ndarray], score: dict[str, Any]) -> None:
    """``accommodation.npz`` (t, centroid, formation, points, desired, members) and ``accommodation.json``."""
    np.savez_compressed(out / "accommodation.npz", **series)  # type: ignore[arg-type]  # numpy's stub: **kwds
    (out / "accommodation.json").write_text(json.dumps(_finite(score), indent=1, allow_nan=False) + "\n")


def _finite(value: Any) -> Any:
    """A non-finite number becomes None, as in summary.json."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def read_accommodation(run: Path) -> dict[str, Any] | None:
    """A run folder's ``accommodation.json``, None if it has none."""
    path = run / "accommodation.json"
    return json.loads(path.read_text()) if path.exists() else None
