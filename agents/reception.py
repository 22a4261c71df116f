"""What robot i does with what it receives: the reception rules, shared by the agent node (which decodes
messages from a bus) and the lockstep runner (which hands over the very messages, undecoded).

- Each in-neighbour's Y_j goes through the link model j -> i (seeded per link, :mod:`zenfdi.network`),
  except the initial estimate (stamped before t = 0), which is held at once, outside any impairment.
- A released Y_j is held unless its sequence number is not newer than one already held or used: it is
  then counted as stale (reordered or duplicated).
- At tick n (run time t) the Y_j used is the newest held one published at run time ``<= t - lag``, with
  ``lag`` one agent period (newest-message reception) or the age bound (fixed-lag reception): a Y_j
  from the sender's tick n or later is never used at tick n (no-future rule). The initial estimate is
  always usable: it stands for Y_j at every index up to 0, and counts as exactly ``lag`` old then.
- The own pose used is the newest stamped at or before t (else the oldest held).
- An age above the age bound raises a communication alarm on that source (0: the pose), cleared when
  fresh data return; a Y_j older than ``network.neighbour_timeout`` is left out of the residual.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from zenfdi.agents.thresholds.age import TICK, AgeBound
from zenfdi.network import LinkModel
from zenfdi.scenario import Scenario
from zenfdi.stats import LinkStats, Quantiles
from zenfdi.wire import messages as msg

POSE = 0  # source number of a communication alarm on the own pose
HELD = 64  # released Y_j kept per link beyond those fixed-lag reception holds back
POSES_HELD = 16  # newest valid poses kept


@dataclass
class NeighbourLink:
    """What robot i knows of one in-neighbour j: the Y_j it holds and the link's figures."""

    held: deque[msg.Estimate]  # released, by arrival, sequence numbers increasing
    used: msg.Estimate | None = None  # the Y_j of the last tick
    received: int = 0
    stale: int = 0  # arrived with a sequence number not newer than one already held (reordered, duplicated)
    latency: Quantiles = field(default_factory=Quantiles)  # s, publish -> receipt (transport only)
    delay: Quantiles = field(default_factory=Quantiles)  # s, publish -> release by the link model
    age: Quantiles = field(default_factory=Quantiles)  # s, age at use on the tick grid
    timed_out: int = 0  # ticks at which Y_j was older than network.neighbour_timeout
    alarm: bool = False  # communication alarm active
    delays: dict[int, float] = field(default_factory=dict)  # seq -> s publish -> release, of the Y_j held
    used_delay: float = 0.0  # s publish -> release of the Y_j of the last tick (0: the initial estimate)

    @classmethod
    def holding(cls, capacity: int) -> NeighbourLink:
        return cls(held=deque(maxlen=capacity))

    def newest_seq(self) -> int:
        """The newest sequence number held or used (-1: none): ``held`` is in increasing order."""
        newest = self.held[-1].header.seq if self.held else -1
        return max(newest, self.used.header.seq) if self.used is not None else newest

    def hold(self, estimate: msg.Estimate, counted: bool) -> None:
        if estimate.header.seq <= self.newest_seq():
            self.stale += counted
            return
        self.held.append(estimate)

    def newest_usable(self, latest_t: float) -> msg.Estimate | None:
        """The newest Y_j published at run time <= ``latest_t``; older ones are forgotten. The initial
        estimate (published before t = 0) is always usable: it stands for Y_j at every time before 0."""
        held = self.held
        if not held:
            return None
        best = None
        latest_t += TICK
        for estimate in held:
            header = estimate.header
            if (header.t <= latest_t or header.t < 0.0) and (best is None or header.seq > best.header.seq):
                best = estimate
        if best is not None and held[0] is not best:
            keep = best.header.seq
            while held[0].header.seq < keep:
                held.popleft()
        return best


@dataclass(frozen=True)
class LinkAlarmEvent:
    """A communication alarm raised or cleared at run time ``t``: on ``source`` (0: the own pose)."""

    source: int
    raised: bool
    age: float | None  # s at that tick; None: never heard
    t: float


class Reception:
    """Robot i's inputs: its in-neighbours' links (link models, held Y_j, figures) and its own poses."""

    def __init__(self, scenario: Scenario, robot: int, age: AgeBound) -> None:
        self.robot, self.age = robot, age
        self.dt = scenario.agent_dt
        self.timeout = scenario.network.neighbour_timeout
        # a Y is used once it is this old: one period (the newest), or the age bound itself (fixed lag)
        fixed = scenario.agents.reception == "fixed_lag"
        self.usable_lag = age.ages(age.lags) if fixed else self.dt
        capacity = HELD + (age.lags + 1 if fixed else 0)  # fixed lag holds lags + 1 fresher Y_j back
        self.neighbours = scenario.in_neighbours(robot)
        self.links = {j: NeighbourLink.holding(capacity) for j in self.neighbours}
        self.link_models = {j: LinkModel.for_link(scenario.network, scenario.seed, j, robot) for j in self.neighbours}
        self.start_wall = 0.0  # wall time of t = 0: run time = wall - start_wall (0 in lockstep)
        self.poses: deque[msg.Pose] = deque(maxlen=POSES_HELD)  # newest valid poses received
        self.pose: msg.Pose | None = None  # the pose of the last tick
        self.pose_alarm = False
        self.pose_age = Quantiles()
        # per in-neighbour, in order, at the last tick: age at use (s; -1: none held) and its delay (s)
        self.used_ages: list[float] = []
        self.used_delays: list[float] = []

    # --- arrivals ---------------------------------------------------------------------------------

    def receive_pose(self, pose: msg.Pose) -> None:
        if not self.poses or pose.header.seq > self.poses[-1].header.seq:
            self.poses.append(pose)

    def pose_at(self, t: float) -> msg.Pose | None:
        """The newest pose stamped at or before run time t (else the oldest held)."""
        latest = t + TICK
        for pose in reversed(self.poses):  # received in increasing sequence, so stamps increase too
            if pose.header.t <= latest:
                return pose
        return self.poses[0] if self.poses else None

    def receive_estimate(self, j: int, estimate: msg.Estimate, received: float) -> None:
        """A valid Y_j received at wall time ``received``: the initial estimate is held at once, any
        other is offered to the link model j -> i."""
        header = estimate.header
        if header.t < 0.0:  # the initial estimate: before the run, outside the link model
            self.links[j].hold(estimate, counted=False)
            return
        self.links[j].latency.add(received - header.wall)
        self.link_models[j].offer(estimate, received - self.start_wall)

    def release(self, j: int, now: float) -> None:
        """Hold what the link model j -> i releases by run time ``now``."""
        released = self.link_models[j].release(now)
        if not released:
            return
        link, start = self.links[j], self.start_wall
        for when, estimate in released:
            link.received += 1
            delay = when - (estimate.header.wall - start)
            link.delay.add(delay)
            link.hold(estimate, counted=True)
            if link.held and link.held[-1] is estimate:
                link.delays[estimate.header.seq] = delay

    def ready(self) -> bool:
        """Every in-neighbour's initial estimate (or a later Y_j) is held."""
        return all(link.held or link.used for link in self.links.values())

    # --- use at a tick ----------------------------------------------------------------------------

    def inputs(self, t: float, pose: msg.Pose | None) -> tuple[list[np.ndarray], list[LinkAlarmEvent]]:
        """The Y_j to use at run time t, in in-neighbour order (each published at a tick before t), and
        the communication alarms their ages and the age of ``pose`` raise or clear; ages are recorded."""
        heard: list[np.ndarray] = []
        events: list[LinkAlarmEvent] = []
        latest, timeout = t - self.usable_lag, self.timeout
        ages, delays = self.used_ages, self.used_delays
        ages.clear()
        delays.clear()
        for j, link in self.links.items():
            newest = link.newest_usable(latest)
            if newest is not None and newest is not link.used:
                link.used = newest
                seq = newest.header.seq
                link.used_delay = link.delays.pop(seq, 0.0)
                if link.delays:
                    link.delays = {s: d for s, d in link.delays.items() if s > seq}
            used = link.used
            age = None if used is None else self.age_of(t, used)
            ages.append(-1.0 if age is None else age)
            delays.append(link.used_delay)
            late = self.late(age)
            if late != link.alarm:
                events.append(LinkAlarmEvent(j, late, age, t))
                link.alarm = late
            if used is None:
                continue
            if timeout is not None and age is not None and age > timeout:
                link.timed_out += 1
                continue
            heard.append(used.y)
            link.age.add(age or 0.0)
        pose_age = abs(t - pose.header.t) if pose is not None else None
        if pose_age is not None:
            self.pose_age.add(pose_age)
        bounded = self.age.max_age is not None
        late_pose = pose_age is None or pose_age > self.age.pose_age + TICK
        if bounded and late_pose != self.pose_alarm:
            events.append(LinkAlarmEvent(POSE, late_pose, pose_age, t))
        self.pose_alarm = late_pose and bounded
        return heard, events

    def age_of(self, t: float, estimate: msg.Estimate) -> float:
        """Age at use on the tick grid. Y_j(0), published before the start, stands for Y_j at every
        index up to 0: used at a tick before the reception's own lag has passed it counts as exactly
        that lag (fixed lag: ``Y_j^(n - D) = Y_j^0`` for n <= D), afterwards as old as it is."""
        age = t - estimate.header.t
        return max(age, self.usable_lag) if estimate.header.t < 0.0 else age

    def late(self, age: float | None) -> bool:
        if self.age.max_age is None:
            return False  # no age bound, no communication alarm
        return age is None or age > self.age.max_age + TICK

    # --- figures ----------------------------------------------------------------------------------

    def link_stats(self, j: int) -> LinkStats:
        link, counters = self.links[j], self.link_models[j].counters
        return LinkStats(
            received=link.received,
            stale=link.stale,
            offered=counters.offered,
            dropped_cut=counters.dropped_cut,
            dropped_loss=counters.dropped_loss,
            duplicated=counters.duplicated,
            timed_out_ticks=link.timed_out,
            latency_s=link.latency.summary(),
            delay_s=link.delay.summary(),
            age_s=link.age.summary(),
        )
