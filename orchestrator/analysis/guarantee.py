"""Where a run was inside its guarantee (docs/math.md, "a guarantee that comes back"): the ticks at which
the premise of the proof held for the whole team, measured from every agent's record of the lags it
used beyond the bound, and the fraction of ticks the scenario's loss model makes expect outside it.

A run of ticks at which observer i used ``Y_j^seq`` beyond the base lag plus the window adds an error
term E to the bound of every observer, computed by the window's own recursion
(:func:`agents.thresholds.window.window_threshold` with the violations): then ``mu + E`` bounds every fault-free
residual. The thresholds in use are ``(1 + margin) mu`` (``thresholds.reentry_margin``), so the
guarantee holds at every tick at which ``E <= margin mu`` for every observer and target: it is lost
while E is above that, and restored once E has decayed below it. With no margin it is lost for good
at the first violation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from zenfdi.agents.thresholds.age import TICK, AgeBound
from zenfdi.agents.thresholds.tables import bound_of_the_run
from zenfdi.agents.thresholds.window import Run, window_kernels, window_threshold
from zenfdi.orchestrator.analysis.scoring import LinkAlarmSpans
from zenfdi.orchestrator.results.summary import GuaranteeRecord
from zenfdi.scenario import LinkSettings, Scenario
from zenfdi.stats import AgentStats

LISTED_INTERVALS = 50  # intervals outside the guarantee written to the summary


def late_chance(settings: LinkSettings, slack: float) -> float:
    """The probability that a message of the link is released more than ``slack`` s after it was sent:
    its fixed delay, jitter and reordering hold-back (:mod:`zenfdi.network`)."""

    def beyond(x: float) -> float:  # P(jitter > x)
        jitter = settings.jitter
        if x < 0.0:
            return 1.0
        if jitter.kind == "none" or jitter.scale == 0.0:
            return 0.0
        if jitter.kind == "uniform":
            return max(0.0, 1.0 - x / jitter.scale)
        if jitter.kind == "exponential":
            return math.exp(-x / jitter.scale)
        return math.erfc(x / (jitter.scale * math.sqrt(2.0)))  # half-normal

    room = slack + TICK - settings.delay
    held_back = settings.reorder if settings.reorder else 0.0
    return (1.0 - held_back) * beyond(room) + held_back * beyond(room - settings.reorder_delay)


def unavailable_in_a_row(settings: LinkSettings, slacks: Sequence[float]) -> float:
    """The stationary probability that consecutive messages of the link, each needed within its slack
    (s after it was sent), are all lost or late: its Bernoulli loss, and its Gilbert-Elliott chain
    (stepped once per message, then the loss of the state it is in on top, as :mod:`zenfdi.network`
    does); lateness independent of loss."""
    p = settings.loss
    late = [late_chance(settings, slack) for slack in slacks]
    burst = settings.burst
    if burst is None:
        return math.prod(p + (1.0 - p) * x for x in late)
    to_bad, to_good = burst.p_good_to_bad, burst.p_bad_to_good
    stationary = np.array([to_good, to_bad]) / (to_good + to_bad)
    steps = np.array([[1.0 - to_bad, to_bad], [to_good, 1.0 - to_good]])
    lost = np.array([1.0 - (1.0 - p) * (1.0 - burst.loss_good), 1.0 - (1.0 - p) * (1.0 - burst.loss_bad)])
    chance = stationary
    for x in late:  # the state is stepped before each message
        chance = (chance @ steps) * (lost + (1.0 - lost) * x)
    return float(chance.sum())


def expected_violation_fraction(scenario: Scenario, base: int, window: int) -> float:
    """The fraction of ticks at which some agent uses a Y beyond the bound: link j -> i is beyond it at
    tick n when none of ``Y_j^(n-D-K) .. Y_j^(n-D)`` has been released by then (``Y_j^s`` is sent
    ``(n - s + 1) dt`` before tick n); links independent."""
    dt = scenario.agent_dt
    slacks = [(d + 1) * dt for d in range(base, base + window + 1)]
    inside = 1.0
    for j, i in scenario.listened_arcs():
        inside *= 1.0 - unavailable_in_a_row(scenario.network.settings(j, i), slacks)
    return 1.0 - inside


def intervals(outside: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """[start, end) run times of the runs of True in ``outside`` (ticks)."""
    edges = np.diff(np.concatenate([[0], outside.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(a * dt), float(b * dt)) for a, b in zip(starts, ends, strict=True)]


def guarantee_record(
    scenario: Scenario, age: AgeBound, agents: Mapping[int, AgentStats], spans: LinkAlarmSpans, ticks: int
) -> tuple[GuaranteeRecord, list[tuple[float, float]]] | None:
    """The run's guarantee figures and the intervals outside it, or None when nothing is proven."""
    if not age.proven or age.max_age is None:
        return None
    count, dt = scenario.robots.count, scenario.agent_dt
    fixed = scenario.agents.reception == "fixed_lag"
    base, window = (age.lags, age.window) if fixed else (0, age.lags)
    margin = scenario.thresholds.reentry_margin
    expected = expected_violation_fraction(scenario, base, window)
    runs: list[Run] = []
    complete = len(agents) == count
    for robot, stats in agents.items():
        complete = complete and stats.violations_dropped == 0
        runs += [(robot - 1, j - 1, seq, first, last) for j, seq, first, last in stats.violations]
    _, sources, starts, _ = spans.columns()
    pose_late = starts[sources == 0]
    violated = np.zeros(ticks, dtype=bool)
    for _i, _j, _seq, first, last in runs:
        violated[first : min(last, ticks - 1) + 1] = True
    outside = np.zeros(ticks, dtype=bool)
    if not complete:  # some record is missing: no re-entry, from the first communication alarm on
        if starts.size:
            outside[int(np.ceil(starts.min() / dt - 1e-9)) :] = True
    elif runs:
        outside = beyond_margin(scenario, age, base, window, runs, ticks, margin)
    if pose_late.size:  # a late pose is outside the error term: lost for good
        outside[int(np.ceil(pose_late.min() / dt - 1e-9)) :] = True
    spans_out = intervals(outside, dt)
    record = GuaranteeRecord(
        base_lag_s=age.ages(base),
        window_s=window * dt,
        reentry_margin=margin,
        ticks=ticks,
        violation_ticks=int(violated.sum()),
        violation_runs=len(runs),
        violation_fraction=float(violated.mean()) if ticks else 0.0,
        expected_violation_fraction=expected,
        outside_ticks=int(outside.sum()),
        outside_fraction=float(outside.mean()) if ticks else 0.0,
        restored=sum(1 for _start, end in spans_out if end < ticks * dt - 1e-9),
        records_complete=complete,
        outside=[list(span) for span in spans_out[:LISTED_INTERVALS]],
        outside_total=len(spans_out),
    )
    return record, spans_out


def beyond_margin(
    scenario: Scenario, age: AgeBound, base: int, window: int, runs: Sequence[Run], ticks: int, margin: float
) -> np.ndarray:
    """(ticks,) True where the violations' error term E exceeds ``margin`` times the thresholds for some
    observer and target."""
    adjacency, k_o, dt = scenario.adjacency(), scenario.agents.k_o, scenario.agent_dt
    mu = bound_of_the_run(scenario, age)[:ticks]
    kernels = window_kernels(adjacency, k_o, dt, base)
    error = window_threshold(np.zeros_like(mu), kernels, adjacency, k_o, dt, window, runs, mu)
    return np.asarray((error > margin * mu).any(axis=(1, 2)), dtype=bool)
