"""What robot i does with what it receives: the reception rules, shared by the agent node (which decodes
messages from a bus) and the lockstep runner (which hands over the very messages, undecoded).

- Each in-neighbour's Y_j goes through the link model j -> i (seeded per link, :mod:`zenfdi.network`),
  except the initial estimate (sequence number 0, stamped one period before t = 0), which is held at
  once, outside any impairment.
- A Y_j whose header is impossible for its sender is dropped and counted (``implausible``): the
  sequence number of a Y is the index of the estimate it carries, ``seq = tick + 1`` on the sender's
  tick grid (``t = (seq - 1) dt``; the initial estimate ``seq = 0``, ``t = -dt``), and no sender can
  have stamped a tick later than the run clock allows (``t <= now + FUTURE_TOLERANCE``). So no message
  moves a receiver's notion of "newest" past what its sender can have sent.
- A released Y_j goes into a **playout buffer** by sequence number: it is rejected (counted stale) only
  if it is not newer than the Y_j in use, or is already held (a duplicate). A Y overtaken by a later
  one on the link (jitter, reordering) is kept and played out in its turn.
- At tick n (run time t) the Y_j used is the newest held one published at run time ``<= t - lag``, with
  ``lag`` one agent period (newest-message reception) or the base lag ``(D + 1) dt`` (fixed-lag
  reception): a Y_j from the sender's tick n or later is never used at tick n (no-future rule). The
  initial estimate stands for Y_j at every index up to 0, and counts as exactly ``lag`` old then.
- The own pose used is the newest stamped at or before t (else the oldest held).
- An age above the age bound (``AgeBound.limit``: the base lag plus the lag window) raises a
  communication alarm on that source (0: the pose), cleared when fresh data return; every tick used
  outside the bound is recorded (``violations``); a Y_j older than ``network.neighbour_timeout`` is left
  out of the residual.

Recovery hook (docs/math.md, "the playout buffer and recovery"): :meth:`Reception.wanted` says, at a
tick, which (sender, sequence number) the buffer will play out within the remaining slack and does not
hold, with the run time by which each is due; :meth:`Reception.receive_recovered` takes such a Y when it
arrives (it counts as received at its arrival, and is used from the first tick at or after it).
"""

from __future__ import annotations

import math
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
FUTURE_TOLERANCE = 0.5  # s a sender's stamp may be ahead of the receiver's run clock (clock offsets between hosts)
VIOLATIONS_KEPT = 20_000  # runs of ticks beyond the bound recorded per agent (about 4 MB)
GRID_TOLERANCE = 1e-6  # of a period: how far a stamp may be from its sequence number's tick


@dataclass(frozen=True)
class Wanted:
    """A Y_j the playout buffer will need and does not hold (the recovery hook, :meth:`Reception.wanted`).

    ``due``: run time of the tick that plays it out at the base lag; ``last``: run time of the last tick
    at which it can still be used within the bound (base lag + window). A Y_j that arrives after
    ``last`` can no longer change what is used within the bound.
    """

    sender: int
    seq: int
    due: float
    last: float


@dataclass
class NeighbourLink:
    """What robot i knows of one in-neighbour j: the playout buffer of Y_j and the link's figures."""

    held: deque[msg.Estimate]  # released and not yet played out, sequence numbers increasing
    used: msg.Estimate | None = None  # the Y_j of the last tick
    capacity: int = HELD
    received: int = 0
    stale: int = 0  # released not newer than the Y_j in use, or already held (late, duplicated)
    implausible: int = 0  # headers impossible for the sender (off its tick grid, or ahead of the run clock)
    overflow: int = 0  # dropped because the buffer was full (the newest sequence numbers go first)
    recovered: int = 0  # held from the recovery hook (counted in received too)
    latency: Quantiles = field(default_factory=Quantiles)  # s, publish -> receipt (transport only)
    delay: Quantiles = field(default_factory=Quantiles)  # s, publish -> release by the link model
    age: Quantiles = field(default_factory=Quantiles)  # s, age at use on the tick grid
    timed_out: int = 0  # ticks at which Y_j was older than network.neighbour_timeout
    alarm: bool = False  # communication alarm active
    delays: dict[int, float] = field(default_factory=dict)  # seq -> s publish -> release, of the Y_j held
    used_delay: float = 0.0  # s publish -> release of the Y_j of the last tick (0: the initial estimate)

    @classmethod
    def holding(cls, capacity: int) -> NeighbourLink:
        return cls(held=deque(), capacity=capacity)

    def used_seq(self) -> int:
        """The sequence number of the Y_j in use (-1: none yet)."""
        return self.used.header.seq if self.used is not None else -1

    def hold(self, estimate: msg.Estimate, counted: bool) -> bool:
        """Put a released Y_j into the buffer, in sequence order; False (and counted stale) if it is not
        newer than the one in use or is already held."""
        seq, held = estimate.header.seq, self.held
        if seq <= self.used_seq():
            self.stale += counted
            return False
        at = len(held)
        while at and held[at - 1].header.seq > seq:  # arrivals are nearly in order: walk from the end
            at -= 1
        if at and held[at - 1].header.seq == seq:
            self.stale += counted
            return False
        held.insert(at, estimate)
        if len(held) > self.capacity:  # only a flood fills it: keep what is played out soonest
            held.pop()
            self.overflow += 1
            return at < len(held)
        return True

    def newest_usable(self, latest_seq: int) -> msg.Estimate | None:
        """The newest held Y_j with sequence number <= ``latest_seq``, taken out of the buffer with every
        older one held (None: nothing held that may be used yet)."""
        held = self.held
        best = None
        while held and held[0].header.seq <= latest_seq:
            best = held.popleft()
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
        # a Y is played out once it is this old: one period (the newest), or the base lag (fixed lag)
        fixed = scenario.agents.reception == "fixed_lag"
        self.base = age.lags if fixed else 0  # D: Y_j^(n - D) is played out at tick n
        self.usable_lag = age.ages(self.base)
        self.window = age.window if fixed else age.lags  # K: lags D..D+K keep the guarantee
        ahead = math.ceil(FUTURE_TOLERANCE / self.dt) + 1
        capacity = HELD + self.base + ahead  # the buffer holds what waits for its turn, and a margin
        self.neighbours = scenario.in_neighbours(robot)
        self.columns = tuple(self.neighbours)  # the in-neighbours of the scenario: the columns of ages and delays
        self.links = {j: NeighbourLink.holding(capacity) for j in self.neighbours}
        self.link_models = {j: LinkModel.for_link(scenario.network, scenario.seed, j, robot) for j in self.neighbours}
        self.start_wall = 0.0  # wall time of t = 0: run time = wall - start_wall (0 in lockstep)
        self.poses: deque[msg.Pose] = deque(maxlen=POSES_HELD)  # newest valid poses received
        self.pose: msg.Pose | None = None  # the pose of the last tick
        self.pose_alarm = False
        self.pose_age = Quantiles()
        # [sender j, seq used, first tick, last tick] of every run of ticks at which Y_j^seq was used with
        # a lag beyond D + K (lag n - seq at tick n): what the violation's error bound needs (docs/math.md,
        # "a guarantee that comes back"), where the thresholds are proven; the first VIOLATIONS_KEPT
        # runs, the rest only counted
        self.violations: list[list[int]] = []
        self.violations_dropped = 0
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

    def plausible(self, header: msg.Header, now: float) -> bool:
        """Whether a Y_j's header is possible for its sender at run time ``now``: its stamp on the tick of
        its sequence number, and no later than the run clock allows."""
        dt = self.dt
        if header.seq == 0:
            return abs(header.t + dt) <= GRID_TOLERANCE * dt
        return abs(header.t - (header.seq - 1) * dt) <= GRID_TOLERANCE * dt and header.t <= now + FUTURE_TOLERANCE

    def receive_estimate(self, j: int, estimate: msg.Estimate, received: float) -> None:
        """A valid Y_j received at wall time ``received``: dropped if its header is impossible, else the
        initial estimate is held at once and any other is offered to the link model j -> i."""
        header = estimate.header
        now = received - self.start_wall
        link = self.links[j]
        if not self.plausible(header, now):
            link.implausible += 1
            return
        if header.seq == 0:  # the initial estimate: before the run, outside the link model
            link.hold(estimate, counted=False)
            return
        link.latency.add(received - header.wall)
        self.link_models[j].offer(estimate, now)

    def release(self, j: int, now: float) -> list[tuple[float, msg.Estimate]]:
        """Hold what the link model j -> i releases by run time ``now``; returns it (release time, Y_j),
        for what a Y_j carries (recovery)."""
        released = self.link_models[j].release(now)
        if not released:
            return released
        link, start = self.links[j], self.start_wall
        for when, estimate in released:
            link.received += 1
            delay = when - (estimate.header.wall - start)
            link.delay.add(delay)
            link.hold(estimate, counted=True)
            if link.held and link.held[-1] is estimate:
                link.delays[estimate.header.seq] = delay
        return released

    # --- the recovery hook --------------------------------------------------------------------------

    def wanted(self, t: float) -> list[Wanted]:
        """At the tick of run time t (before :meth:`inputs` of that tick): every Y_j that the buffer would
        play out at this tick or a later one within the bound and does not hold, oldest first.

        Y_j with sequence number s is played out at tick ``s + D`` (``due``) and can stand in, within
        the bound, until tick ``s + D + K`` (``last``). Those wanted are the s after the one in use, up
        to the newest the sender has published by t (``s - 1 <= n - 1``), that are not held and whose
        ``last`` tick is not past. A Y received by the recovery path before the run time of a tick is
        used from that tick on (:meth:`receive_recovered`).
        """
        n = round(t / self.dt)
        base, window, dt = self.base, self.window, self.dt
        out: list[Wanted] = []
        for j, link in self.links.items():
            held = {e.header.seq for e in link.held}
            first = max(link.used_seq() + 1, n - base - window, 1)
            for seq in range(first, n + 1):  # the sender's tick n - 1 is the newest it can have published
                if seq not in held:
                    out.append(Wanted(j, seq, (seq + base) * dt, (seq + base + window) * dt))
        return out

    def receive_recovered(self, j: int, estimate: msg.Estimate, arrived: float) -> bool:
        """A Y_j that came back through the recovery path at run time ``arrived`` (the link model of the
        reply already applied by the caller): checked like any Y_j, then held as received at its arrival.
        False if it was dropped (impossible, not newer than the one in use, or already held)."""
        link = self.links[j]
        if not self.plausible(estimate.header, arrived):
            link.implausible += 1
            return False
        link.received += 1
        link.delay.add(arrived - (estimate.header.wall - self.start_wall))
        kept = link.hold(estimate, counted=True)
        link.recovered += kept
        return kept

    def forget(self, j: int) -> None:
        """Stop listening to in-neighbour j (excluded from the team): its Y no longer enters the sum."""
        self.links.pop(j, None)
        self.link_models.pop(j, None)
        if j in self.neighbours:
            self.neighbours = [n for n in self.neighbours if n != j]

    def ready(self) -> bool:
        """Every in-neighbour's initial estimate (or a later Y_j) is held."""
        return all(link.held or link.used for link in self.links.values())

    # --- use at a tick ----------------------------------------------------------------------------

    def inputs(self, t: float, pose: msg.Pose | None) -> tuple[list[np.ndarray], list[LinkAlarmEvent]]:
        """The Y_j to use at run time t, in in-neighbour order (each published at a tick before t), and
        the communication alarms their ages and the age of ``pose`` raise or clear; ages are recorded."""
        heard: list[np.ndarray] = []
        events: list[LinkAlarmEvent] = []
        timeout = self.timeout
        n = round(t / self.dt)
        latest = max(n - self.base, 0)  # Y_j^(n - D); the initial estimate stands for every index up to 0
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
            if self.age.proven and used is not None and n - used.header.seq > self.base + self.window:
                self.violated(j, used.header.seq, n)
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
        if len(ages) != len(self.columns):  # a neighbour was excluded: its column stays, empty
            present = dict(zip(self.links, zip(ages, delays, strict=True), strict=True))
            ages[:] = [present.get(j, (-1.0, 0.0))[0] for j in self.columns]
            delays[:] = [present.get(j, (-1.0, 0.0))[1] for j in self.columns]
        pose_age = abs(t - pose.header.t) if pose is not None else None
        if pose_age is not None:
            self.pose_age.add(pose_age)
        bounded = self.age.max_age is not None
        late_pose = pose_age is None or pose_age > self.age.pose_age + TICK
        if bounded and late_pose != self.pose_alarm:
            events.append(LinkAlarmEvent(POSE, late_pose, pose_age, t))
        self.pose_alarm = late_pose and bounded
        return heard, events

    def violated(self, j: int, seq: int, n: int) -> None:
        """Record that tick n used Y_j^seq beyond the bound, extending the run of ticks it continues."""
        for run in reversed(self.violations[-len(self.links) :]):
            if run[0] == j and run[1] == seq and run[3] == n - 1:
                run[3] = n
                return
        if len(self.violations) < VIOLATIONS_KEPT:
            self.violations.append([j, seq, n, n])
        else:
            self.violations_dropped += 1

    def age_of(self, t: float, estimate: msg.Estimate) -> float:
        """Age at use on the tick grid. Y_j(0), published before the start, stands for Y_j at every
        index up to 0: used at a tick before the reception's own lag has passed it counts as exactly
        that lag (fixed lag: ``Y_j^(n - D) = Y_j^0`` for n <= D), afterwards as old as it is."""
        age = t - estimate.header.t
        return max(age, self.usable_lag) if estimate.header.t < 0.0 else age

    def late(self, age: float | None) -> bool:
        if self.age.max_age is None:
            return False  # no age bound, no communication alarm
        return age is None or age > self.age.ages(self.base + self.window) + TICK

    # --- figures ----------------------------------------------------------------------------------

    def link_stats(self, j: int) -> LinkStats:
        link, counters = self.links[j], self.link_models[j].counters
        return LinkStats(
            received=link.received,
            stale=link.stale,
            implausible=link.implausible,
            overflow=link.overflow,
            recovered=link.recovered,
            offered=counters.offered,
            dropped_cut=counters.dropped_cut,
            dropped_loss=counters.dropped_loss,
            duplicated=counters.duplicated,
            timed_out_ticks=link.timed_out,
            latency_s=link.latency.summary(),
            delay_s=link.delay.summary(),
            age_s=link.age.summary(),
        )
