"""The age bound of a run: how old the data an agent uses may be for its thresholds to hold
(docs/math.md, "The observer as it runs").

Ages are counted on the agents' common tick grid: a neighbour's Y published at its tick m and used at
tick n has age ``(n - m) dt``, a whole number of agent periods of at least one (the synchronous update
of the lockstep runner uses every Y_j one period after it was published). The own pose, stamped
``t_p``, has age ``|t_n - t_p|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from zenfdi.errors import ScenarioError
from zenfdi.scenario import LinkSettings, Scenario
from zenfdi.scenario.model import steady
from zenfdi.scenario.recovery import two_way

Runner = Literal["lockstep", "emulator"]
TICK = 1e-9  # s: tolerance when counting whole periods
TRANSPORT_ALLOWANCE = 0.010  # s


@dataclass(frozen=True)
class AgeBound:
    """What the thresholds assume of message age, and why.

    ``requested`` is ``off`` (instant communication), ``explicit`` (the scenario's
    ``thresholds.max_age``) or ``derived`` (from the scenario's configured delays). ``proven`` says
    whether the run's thresholds are the discrete-time bound that holds for every age up to
    ``max_age``; when not, they are the instant-communication bound and ``note`` says why.
    """

    requested: Literal["off", "explicit", "derived"]
    max_age: float | None  # s, bound on the age of a neighbour's Y at use (the communication alarm's)
    pose_age: float  # s, bound on |t_tick - t_pose| of the own measurement
    period: float  # s, the agent period
    reason: str  # how max_age was chosen
    unbounded: tuple[str, ...] = field(default=())  # what may make ages exceed it (the link alarms report it)
    proven: bool = False
    largest_admissible: float | None = None  # s, when computed
    note: str = ""
    window: int = 0  # K: with fixed-lag reception, lags D..D+K keep the guarantee (docs/math.md, "the lag window")

    @property
    def limit(self) -> float | None:
        """s: the largest age at use the guarantee covers: ``max_age``, and the lag window above it."""
        return None if self.max_age is None else self.ages(self.lags + self.window)

    @property
    def lags(self) -> int:
        """D: the most whole periods a used Y may be older than the synchronous one (0 for max_age = 1 period)."""
        if self.max_age is None:
            return 0
        return max(0, math.floor(self.max_age / self.period + TICK) - 1)

    def ages(self, lags: int) -> float:
        """s: the age of a Y used with ``lags`` periods of lag."""
        return (lags + 1) * self.period


def jitter_bound(settings: LinkSettings) -> float | None:
    """s: the largest jitter a message of the link can get, or None when unbounded."""
    jitter = settings.jitter
    if jitter.kind == "none" or jitter.scale == 0.0:
        return 0.0
    return jitter.scale if jitter.kind == "uniform" else None


def transport_allowance(scenario: Scenario, runner: Runner) -> float:
    """s added to derived ages on the emulator, for transport and scheduling (measured: p99 4 ms at
    N = 5, 40 ms at N = 50 on 2 cores, where the period is 100 ms); nothing in the lockstep runner.
    Ages are whole periods, so it changes the lags only when it crosses a period boundary."""
    return TRANSPORT_ALLOWANCE if runner == "emulator" else 0.0


def pose_age_bound(scenario: Scenario, runner: Runner) -> float:
    """s: the lockstep runner's agents use the pose stamped at their tick; the emulator's the newest one
    stamped at or before the tick: one pose period old when the tick's own pose is not there yet (the
    plant period with ``plant.poses: steps``, the agent period with ``ticks``, where the plant sends
    only the poses stamped on ticks), plus one agent period for a late plant step (it only adds
    ``eta_bar`` times this to the measurement noise bound)."""
    if runner != "emulator":
        return 0.0
    if scenario.plant.kind == "ros2":  # a real team: its own pose period, the way to the agent, a late tick
        team = scenario.plant.team
        return 1.0 / team.pose_rate + team.pose_latency + scenario.agent_dt
    pose_period = scenario.agent_dt if scenario.plant.poses == "ticks" else scenario.plant_dt
    return pose_period + scenario.agent_dt


def derived_max_age(scenario: Scenario, runner: Runner) -> tuple[float, str, tuple[str, ...]]:
    """One agent period, plus the largest configured delay, bounded jitter and reordering hold-back
    over the links an agent listens to, plus the transport allowance; with what it does not cover."""
    network = scenario.network
    worst, worst_link, unbounded = 0.0, "", []
    for j, i in scenario.listened_arcs():
        settings = network.settings(j, i)
        jitter = jitter_bound(settings)
        if jitter is None:
            unbounded.append(f"unbounded {settings.jitter.kind} jitter on {j}->{i}")
            jitter = 0.0
        extra = settings.delay + jitter + (settings.reorder_delay if settings.reorder else 0.0)
        if extra > worst:
            worst, worst_link = extra, f"{j}->{i}"
        if settings.loss or settings.burst:
            unbounded.append(f"loss on {j}->{i} (a lost message makes the held one older)")
    if network.down or network.partitions:
        unbounded.append("links cut by down windows or partitions")
    allowance = transport_allowance(scenario, runner)
    retry = retransmission_slack(scenario, worst, allowance)
    value = scenario.agent_dt + worst + allowance + retry
    parts = [f"one agent period {scenario.agent_dt:g} s"]
    if worst:
        parts.append(f"delay + bounded jitter + reordering {worst:g} s (link {worst_link})")
    if allowance:
        parts.append(f"transport allowance {allowance:g} s (emulator)")
    if retry:
        parts.append(f"one retransmission {retry:g} s (agents.recovery.slack)")
    return value, " + ".join(parts), tuple(dict.fromkeys(unbounded))


def retransmission_slack(scenario: Scenario, worst: float, allowance: float) -> float:
    """s of ``agents.recovery.slack`` (docs/recovery.md): with "auto", what one lost Y needs to be asked
    for again and used on the slowest link (``worst``: its delay + jitter bound + reordering): the
    wait before it counts as missing (``worst`` + one period + ``allowance``), both legs of the
    retransmission (2 ``worst``) and one period to the tick that uses it; where some arc is there
    both ways, requests and answers ride the Y and an answer waits for the sender's next tick: one
    period and ``allowance`` more."""
    recovery = scenario.agents.recovery
    if not recovery.enabled:
        return 0.0
    if recovery.slack != "auto":
        return float(recovery.slack)
    dt = scenario.agent_dt
    arcs = set(scenario.listened_arcs())
    riding = any(two_way(arcs, j, i) for j, i in arcs)
    return (worst + dt + allowance) + 2.0 * worst + dt + ((dt + allowance) if riding else 0.0)


def resolve_age_bound(scenario: Scenario, runner: Runner) -> AgeBound:
    """The age bound the scenario asks for (before any admissibility check)."""
    setting = scenario.thresholds.max_age
    pose_age = pose_age_bound(scenario, runner)
    if setting == "off":
        return AgeBound("off", None, pose_age, scenario.agent_dt, "thresholds.max_age: off (instant communication)")
    value, reason, unbounded = derived_max_age(scenario, runner)
    if setting == "auto":
        return AgeBound("derived", value, pose_age, scenario.agent_dt, reason, unbounded)
    return AgeBound("explicit", float(setting), pose_age, scenario.agent_dt, "thresholds.max_age", unbounded)


def obstacles(scenario: Scenario) -> list[str]:
    """What puts a run outside the discrete-time analysis, whatever the ages."""
    reasons = []
    if scenario.thresholds.mode != "exact":
        reasons.append(f"thresholds.mode is {scenario.thresholds.mode!r}: the age analysis is of the exact bound")
    if any(tuple(s.arc) not in scenario.arcs() for s in scenario.network.switching):
        reasons.append("switching arcs change the graph the thresholds are computed for")
    if scenario.network.neighbour_timeout is not None:
        reasons.append("network.neighbour_timeout leaves neighbours out of the residual")
    return reasons


def admissible_lags(scenario: Scenario) -> int:
    """The largest lag D (whole agent periods) the bootstrapped bound admits on the scenario's graph
    with its k_o and agent rate (docs/math.md, "small gain")."""
    from zenfdi.agents.thresholds.discrete import lag_gain, largest_admissible_lags, residual_kernels
    from zenfdi.graph import laplacian

    adjacency = scenario.adjacency()
    kernels = residual_kernels(laplacian(adjacency), scenario.agents.k_o, scenario.agent_dt)
    return largest_admissible_lags(lag_gain(kernels, adjacency, scenario.agents.k_o, scenario.agent_dt))


WINDOW_LOOP_GAIN = 0.5  # the loop gain K * gain that lag_window: auto allows (thresholds about 2x fixed-lag's)


def window_loop_gain(scenario: Scenario, lags: int) -> float:
    """The loop gain of one tick of lag window above a base lag D of fixed-lag reception on the
    scenario's graph: a window of K ticks is admissible iff K times it is below 1 (docs/math.md, "the
    lag window")."""
    from zenfdi.agents.thresholds.window import window_gain, window_kernels

    adjacency, k_o, dt = scenario.adjacency(), scenario.agents.k_o, scenario.agent_dt
    return float(np.max(window_gain(window_kernels(adjacency, k_o, dt, lags), adjacency, k_o, dt)))


def widest_window_lags(scenario: Scenario, lags: int, loop_gain: float = 1.0) -> int:
    """The widest lag window K (whole agent periods) above a base lag D with ``K * gain < loop_gain``
    (``<=`` below 1): 1 is the small-gain condition itself, the widest admissible."""
    gain = window_loop_gain(scenario, lags)
    if gain <= 0.0:
        return 10**9
    if loop_gain >= 1.0:
        return math.ceil(1.0 / gain) - 1
    return math.floor(loop_gain / gain + TICK)


def window_lags(scenario: Scenario, lags: int) -> tuple[int, str]:
    """K of fixed-lag reception above the base lag D, and a note when it is not what was asked: an
    explicit window beyond the widest admissible is refused (:class:`ScenarioError` naming it); ``auto``
    takes the widest whose loop gain is at most ``WINDOW_LOOP_GAIN`` (the steady thresholds grow like
    1 / (1 - loop gain): the widest admissible makes them 10-50 times those of fixed-lag reception on
    the paper graph, and flags nothing), and says so when that is none at all; ``auto`` is 0 where every
    link delivers at a constant lag (:func:`~zenfdi.scenario.model.steady`)."""
    setting = scenario.thresholds.lag_window
    dt = scenario.agent_dt
    if setting == "auto" and steady(scenario.network):
        return 0, ""
    if setting == "auto":
        window = widest_window_lags(scenario, lags, WINDOW_LOOP_GAIN)
        if window == 0:
            return 0, "no lag window fits the loop gain of lag_window: auto: a late or lost Y voids the guarantee"
        return window, ""
    widest = widest_window_lags(scenario, lags)
    window = math.floor(setting / dt + TICK)
    if window > widest:
        raise ScenarioError(
            f"thresholds.lag_window: expected at most {widest * dt:g} s ({widest} agent periods, the widest window "
            f"the small-gain condition admits above a base lag of {lags} periods with k_o = {scenario.agents.k_o:g}) "
            f"but found {setting:g}"
        )
    return window, ""


def admit(scenario: Scenario, runner: Runner) -> AgeBound:
    """The age bound of the run, checked: an explicit ``max_age`` the analysis cannot prove is refused
    (:class:`ScenarioError` naming the largest admissible one); a derived one falls back to the
    instant-communication bound, recorded as not proven."""
    age = resolve_age_bound(scenario, runner)
    if age.requested == "off" or age.max_age is None:
        return replace(age, proven=False, note="thresholds.max_age is off: instant communication is assumed")
    if age.max_age < age.period - TICK:
        raise ScenarioError(
            f"thresholds.max_age: expected at least one agent period ({age.period:g} s: a neighbour's Y is one period "
            f"old when used at the next tick) but found {age.max_age:g}"
        )
    blocked = obstacles(scenario)
    if blocked:
        return replace(age, proven=False, note="; ".join(blocked))
    if scenario.agents.reception == "fixed_lag":  # the exact bound holds for any constant lag
        window, note = window_lags(scenario, age.lags)
        return replace(age, proven=True, window=window, note=note)
    if age.lags == 0:
        return replace(age, proven=True)
    largest = admissible_lags(scenario)
    admissible = age.ages(largest)
    if age.lags <= largest:
        return replace(age, proven=True, largest_admissible=admissible)
    if age.requested == "explicit":
        raise ScenarioError(
            f"thresholds.max_age: expected at most {admissible:g} s ({largest + 1} agent periods, the largest age the "
            f"small-gain condition admits on this graph with k_o = {scenario.agents.k_o:g}) but found {age.max_age:g}"
        )
    note = (
        f"the derived max_age {age.max_age:g} s is above the largest admissible {admissible:g} s: the thresholds fall "
        "back to the instant-communication bound, with no proven guarantee"
    )
    return replace(age, proven=False, largest_admissible=admissible, note=note)
