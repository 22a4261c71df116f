"""Scoring the accommodation of a run (docs/accommodation.md, "scoring"): pure functions of its series
(``accommodation.npz``), its events and its alarms, and the ``accommodation.json`` they give.

One scorer for both runners: the events are those the agents report in their final statistics
(``AgentStats.accommodation``, :func:`reported_events`), the slots and the team steered to are rebuilt from
them (:func:`team_track`, the rule of agents/accommodation/slots.py), and the true positions are the
plant's at each agent tick (the lockstep runner samples them as it goes; the emulator's come from
``traces/plant.npz``, :func:`plant_points`).

- centroid error ``||mean_M x - mean_M x_d||`` and formation error
  ``sqrt(mean_M ||(x_i - mean_M x) - (x_d,i - mean_M x_d)||^2)`` over the robots M still in the team
  (every robot with ``none``), x the true positions, x_d the slots the team steers to;
- the fault-free level: the median formation error over the 10 s before the first fault's onset;
- recovery after an exclusion: the time from the exclusion until the formation error stays within
  2 x that level (up to the next fault's onset, or the end); ``window`` says how long that was, so that
  an exclusion too close to the end of the run to be seen recovering is told from one that did not;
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

from zenfdi.agents.accommodation.slots import reassign
from zenfdi.agents.tasks import TaskReference
from zenfdi.orchestrator.results.summary import AlarmRecord
from zenfdi.orchestrator.results.traces import load_trace
from zenfdi.scenario import ACTUATOR_FAULT_TYPES, MEASUREMENT_FAULT_TYPES, Fault, Scenario
from zenfdi.stats import AgentStats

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


def reported_events(agents: dict[int, AgentStats]) -> list[dict[str, Any]]:
    """Every agent's reported accommodation events, by time then observer (the order the lockstep runner's
    batch takes them in: each agent's own list is already in time order)."""
    events = [e.model_dump() for stats in agents.values() for e in stats.accommodation]
    return sorted(events, key=lambda e: (e["t"], e["observer"]))


def team_track(scenario: Scenario, events: Sequence[dict[str, Any]], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, 2) m slots and (T, N) bool team that the team steers to at each time of ``t``, rebuilt from
    the events: as seen by the first robot still in the team (not excluded by itself, not halted), whose
    slots are re-spaced at each of its exclusions as its agent did (:func:`slots.reassign`). An event at
    tick n changes what is steered to from tick n + 1 on."""
    count = scenario.robots.count
    base = TaskReference.compile(scenario.task, count)
    half = 0.5 * scenario.agent_dt
    out_at = dict.fromkeys(range(1, count + 1), math.inf)  # when each robot left the team or halted
    switches: dict[int, list[tuple[float, np.ndarray, np.ndarray]]] = {}  # observer: (t, members, stages)
    for observer in range(1, count + 1):
        mine = [e for e in events if e["observer"] == observer]
        for e in mine:
            if (e["kind"] == "exclude" and e["robot"] == observer) or e["kind"] == "halt":
                out_at[observer] = min(out_at[observer], e["t"])
        members, stages = np.ones(count, bool), base.stage_positions
        steps = []
        for when in sorted({e["t"] for e in mine if e["kind"] == "exclude"}):
            for e in mine:
                if e["kind"] == "exclude" and e["t"] == when:
                    members = members.copy()
                    members[e["robot"] - 1] = False
            stages = reassign(scenario.task, stages, members)
            steps.append((when, members, stages))
        switches[observer] = steps
    desired = np.empty((len(t), count, 2))
    team = np.ones((len(t), count), bool)
    for n, now in enumerate(t):
        staying = [r for r in range(1, count + 1) if out_at[r] >= now - half]
        row = staying[0] if staying else 1
        members, stages = np.ones(count, bool), base.stage_positions
        for when, after, stage_positions in switches[row]:
            if when < now - half:
                members, stages = after, stage_positions
        centroid, _rate = base.centroid(float(now))
        desired[n] = stages[base.stage(float(now))] + centroid
        team[n] = members
    return desired, team


def plant_points(out: Path, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The agent ticks (T,) s the run recorded and the true positions (T, N, 2) m of ``traces/plant.npz``
    at them, interpolated (the lockstep runner samples the same positions at the same ticks as it goes).
    Raises ``FileNotFoundError`` when the run left no plant trace."""
    trace = load_trace(out / "traces" / "plant.npz")
    when, points = trace["t"], trace["points"]
    t = np.arange(scenario.ticks) * scenario.agent_dt
    t = t[(t >= when[0]) & (t <= when[-1])] if len(when) else t[:0]
    flat = points.reshape(len(when), -1)
    columns = [np.interp(t, when, flat[:, c]) for c in range(flat.shape[1])]
    return t, np.stack(columns, axis=1).reshape(len(t), *points.shape[1:])


def score_run(
    out: Path,
    scenario: Scenario,
    agents: dict[int, AgentStats],
    alarms: Sequence[AlarmRecord],
    t: np.ndarray,
    points: np.ndarray,
) -> dict[str, Any]:
    """Score a run from the agents' final statistics, its alarms and the true positions (T, N, 2) at the
    agent ticks ``t``, and write its ``accommodation.npz`` and ``accommodation.json``; returns the score."""
    events = reported_events(agents)
    desired, members = team_track(scenario, events, t)
    centroid, formation = team_errors(points, desired, members)
    score = score_accommodation(
        scenario.accommodation.mode, scenario.faults, events, alarms, t, formation, centroid, scenario.duration
    )
    score["reported_by"] = sorted(agents)
    score["events"] = events
    series = {"t": t, "centroid": centroid, "formation": formation, "points": points, "desired": desired}
    write_accommodation(out, {**series, "members": members}, score)
    return score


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
        stop = later[0] if later else duration
        entry["recovery"] = recovery(t, formation, level, entry["t"], stop)
        entry["window"] = stop - entry["t"]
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
            entry["window"] = stop - entry["settled"]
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
