"""The margin sweep: every run's traces replayed with the thresholds scaled by a margin, through the
same alarm decision (30) and scoring as a live run."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zenfdi.agents.alarms import decide_alarms, initial_alarm_state
from zenfdi.orchestrator.analysis.scoring import score
from zenfdi.orchestrator.results.summary import AlarmRecord
from zenfdi.scenario import Scenario


@dataclass
class MarginTotals:
    """Counts summed over a campaign's runs at one threshold margin."""

    false_alarms: int = 0
    robot_hours: float = 0.0
    faults: int = 0
    detected_by_all: int = 0
    delays: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class MarginPoint:
    """One point of the margin sweep: false alarms and detection at one threshold multiplier."""

    margin: float
    false_alarm_rate_per_robot_hour: float
    false_alarms: int
    detection_rate: float  # faults detected by every observer
    median_delay_s: float


def replay(
    scenario: Scenario, traces: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]], margins: Sequence[float]
) -> list[list[AlarmRecord]]:
    """For each margin, the alarm events the observers would have raised with ``margin x`` their
    thresholds (by observer, then time). Every margin (and every observer, when they share one time
    grid) goes through the decision function at once, as a batch."""
    times = [t for t, _, _ in traces.values()]
    same_grid = all(len(t) == len(times[0]) and np.array_equal(t, times[0]) for t in times)
    groups = [list(traces)] if same_grid else [[i] for i in traces]
    events: list[list[tuple[int, int, int, int, float, float]]] = [[] for _ in margins]
    scale = np.asarray(margins, float)[:, None, None]
    order = {i: position for position, i in enumerate(traces)}
    dt, hold = scenario.agent_dt, scenario.thresholds.clear_hold
    for group in groups:
        residual = np.stack([traces[i][1] for i in group], axis=1)  # (T, O, N)
        threshold = np.stack([traces[i][2] for i in group], axis=1)
        state = initial_alarm_state((len(margins), *residual.shape[1:]))
        for n in range(len(residual)):
            mu = scale * threshold[n]  # (M, O, N)
            state, raised, cleared = decide_alarms(state, residual[n], mu, dt, hold)
            for mask, kind in ((raised, 0), (cleared, 1)):
                if mask.any():
                    for m, o, k in zip(*np.nonzero(mask), strict=True):
                        events[m].append(
                            (order[group[o]], n, kind, int(k), float(residual[n, o, k]), float(mu[m, o, k]))
                        )
    observers = list(traces)
    return [
        [
            AlarmRecord(
                t=float(traces[observers[o]][0][n]),
                observer=observers[o],
                target=k + 1,
                raised=kind == 0,
                residual=r,
                threshold=mu,
            )
            for o, n, kind, k, r, mu in sorted(found)
        ]
        for found in events
    ]


def load_traces(folder: Path, count: int) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    traces = {}
    for i in range(1, count + 1):
        path = folder / "traces" / f"observer-{i}.npz"
        if path.exists():
            with np.load(path) as trace:
                traces[i] = (trace["t"], trace["residual"], trace["threshold"])
    return traces


def margin_sweep(scenarios: Sequence[Scenario], folders: Sequence[Path], margins: Sequence[float]) -> list[MarginPoint]:
    """False-alarm rate and detection rate per margin, over every finished run."""
    totals = {m: MarginTotals() for m in margins}
    for scenario, folder in zip(scenarios, folders, strict=True):
        if not (folder / "summary.json").exists():
            continue
        traces = load_traces(folder, scenario.robots.count)
        if not traces:  # a run kept without traces (campaign --no-traces) has nothing to replay
            continue
        for margin, events in zip(margins, replay(scenario, traces, margins), strict=True):
            scored = score(scenario.faults, events, scenario.robots.count, scenario.duration)
            total = totals[margin]
            total.false_alarms += len(scored.false_alarms)
            total.robot_hours += scenario.robots.count * scenario.duration / 3600
            for fault in scored.faults:
                total.faults += 1
                total.detected_by_all += fault.detected_by_all
                if fault.delay.median is not None:
                    total.delays.append(fault.delay.median)
    return [
        MarginPoint(
            margin=m,
            false_alarm_rate_per_robot_hour=t.false_alarms / t.robot_hours if t.robot_hours else 0.0,
            false_alarms=t.false_alarms,
            detection_rate=t.detected_by_all / t.faults if t.faults else float("nan"),
            median_delay_s=statistics.median(t.delays) if t.delays else float("nan"),
        )
        for m, t in totals.items()
    ]
