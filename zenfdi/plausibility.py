"""What a sender can have said by now: the checks every receiver makes after decoding, so that no process
can change what another process is recorded to have said or seen.

Decoding (:mod:`zenfdi.messages`) proves that a message is well formed and that its sender may use its
key. This module proves that the message is *possible* for that sender at this moment:

- **the key names the sender**: ``alarm/<i>``, ``link_alarm/<i>``, ``telemetry/<i>``, ``stats/<i>``
  carry only robot i's messages (the router's access control lets robot i publish on its own keys only,
  so a robot cannot speak for another);
- **the run clock**: nothing stamped later than the receiver's run time plus :data:`CLOCK_SLACK`
  (no message from the future), nothing a tick-driven sender stamps before t = 0;
- **the sender's tick grid**: an agent stamps its tick messages at ``n * dt``, with a sequence number
  at most ``n + 1`` (its ticks so far);
- **no going back**: per key kind and sender, time and sequence number never decrease, so a robot can
  rewrite neither its own past alarms nor anybody else's;
- **one final report per process**, from the right sender, only once the run ends (its clock reaches
  the end, or the orchestrator declared the stop), with figures that are possible
  (:func:`agent_stats_problem`).

Anything else raises :class:`zenfdi.errors.ImplausibleError`, whose ``cause`` the receiver counts
(:meth:`zenfdi.stats.DropCounter.reject`). What an agent does with the estimates it receives (the
newest Y_j) is the reception rules' (:mod:`zenfdi.agents.reception`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from zenfdi.bus import Subscription
from zenfdi.errors import ImplausibleError
from zenfdi.scenario import Scenario
from zenfdi.stats import QUEUE_FULL, AgentStats, DropCounter, Drops, Percentiles, PlantStats
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import robot_of

CLOCK_SLACK = 1.0  # s a sender's run time may be ahead of the receiver's: clocks of the hosts agree within it
GRID_TOLERANCE = 1e-6  # of a tick: n * dt as the sender computes it, give or take rounding

WRONG_KEY = "wrong key"
FUTURE = "from the future"
OFF_GRID = "off the tick grid"
BACKWARDS = "older than the sender's last"
SEQUENCE = "impossible sequence number"
SECOND_FINAL = "second final report"
EARLY_FINAL = "final report before the end"
OUT_OF_RANGE = "out of range"


EMBEDDED = "impossible embedded resend"


def embedded_problem(carrier: Header, embedded: Header, dt: float, depth: int) -> str | None:
    """What makes a Y sent again inside a carrier Y (recovery, docs/recovery.md) impossible, None if
    nothing: it must be the carrier's sender's, older than the carrier and within the ``depth`` Y the
    sender keeps, stamped on the tick of its sequence number (``t = (seq - 1) dt``), and published no
    later than the carrier (run time and wall time). The carrier itself passed the checks of any Y."""
    seq = embedded.seq
    if embedded.sender != carrier.sender:
        return f"expected sender {carrier.sender} (the carrier's) but found {embedded.sender}"
    if not carrier.seq - depth <= seq < carrier.seq:
        oldest = max(1, carrier.seq - depth)
        return f"expected seq in {oldest}..{carrier.seq - 1} (older than the carrier) but found {seq}"
    if abs(embedded.t - (seq - 1) * dt) > GRID_TOLERANCE * dt:
        return f"expected t = {(seq - 1) * dt:.9g} s (the tick of seq {seq}) but found {embedded.t:.9g}"
    if embedded.t >= carrier.t or embedded.wall > carrier.wall:
        return f"expected it published before the carrier (t {carrier.t:g} s) but found t = {embedded.t:.9g}"
    return None


def drained(subscription: Subscription, kind: str, drops: DropCounter) -> list[tuple[str, bytes, float]]:
    """``subscription.drain()``, with what its full queue let go since the last drain counted as dropped."""
    samples = subscription.drain()
    lost = subscription.overflowed - drops.seen_overflow.get(id(subscription), 0)
    if lost > 0:
        drops.seen_overflow[id(subscription)] = subscription.overflowed
        drops.drop(kind, f"{lost} messages pushed out of a full receive queue unread", QUEUE_FULL, lost)
    return samples


@dataclass
class _Last:
    t: float = -math.inf
    seq: int = -1


@dataclass
class Plausibility:
    """One receiver's checks (see the module); ``clock`` gives its run time now (None: before the start,
    taken as 0), or is None where no clock applies (the lockstep runner hands over its own messages)."""

    scenario: Scenario
    clock: Callable[[], float | None] | None = None
    ending: bool = False  # the orchestrator declared the end: final reports are due
    _last: dict[tuple[str, int], _Last] = field(default_factory=dict)
    _finals: set[int] = field(default_factory=set)  # senders whose final report was accepted (0: plant)

    def end(self) -> None:
        """The run ends now (stop sent, or its duration reached): final reports are accepted from here on."""
        self.ending = True

    def _now(self) -> float | None:
        if self.clock is None:
            return None
        now = self.clock()
        return 0.0 if now is None else now

    def tick_message(self, kind: str, key: str, header: Header, owner: int | None = None) -> None:
        """An agent's message stamped on its tick grid (alarm, link alarm, telemetry, command) on ``key``,
        whose robot ``owner`` is (default: the number that ends the key)."""
        sender = header.sender
        owner = robot_of(key) if owner is None else owner
        if owner != sender:
            raise ImplausibleError(WRONG_KEY, f"expected sender {owner} on {key} but found {sender}")
        dt = self.scenario.agent_dt
        tick = round(header.t / dt)
        if tick < 0 or abs(header.t - tick * dt) > GRID_TOLERANCE * dt:
            raise ImplausibleError(OFF_GRID, f"expected a tick time n * {dt:g} s, n >= 0, but found t = {header.t:.9g}")
        if header.seq > tick + 1:
            raise ImplausibleError(
                SEQUENCE, f"expected at most {tick + 1} at t = {header.t:g} s but found {header.seq}"
            )
        self._in_order(kind, header)

    def process_message(self, kind: str, header: Header) -> None:
        """A message of the plant (sender 0 on the plant's own keys): not from the future, in order."""
        self._in_order(kind, header)

    def _in_order(self, kind: str, header: Header) -> None:
        now = self._now()
        if now is not None and header.t > now + CLOCK_SLACK:
            raise ImplausibleError(
                FUTURE, f"expected t <= {now + CLOCK_SLACK:.3f} s (run time now) but found {header.t:.9g}"
            )
        last = self._last.setdefault((kind, header.sender), _Last())
        if header.t < last.t or header.seq < last.seq:
            raise ImplausibleError(
                BACKWARDS,
                f"expected t >= {last.t:g} s and seq >= {last.seq} from sender {header.sender} "
                f"but found t = {header.t:.9g}, seq {header.seq}",
            )
        last.t, last.seq = header.t, header.seq

    def telemetry_rows(self, time: np.ndarray, header: Header, kind: str = "telemetry") -> None:
        """A batch's rows: strictly increasing, after the sender's previous batch, none after its header."""
        previous = self._last.get((f"{kind} rows", header.sender), _Last()).t
        if len(time) > 1 and not bool(np.all(np.diff(time) > 0)):
            raise ImplausibleError(BACKWARDS, "expected strictly increasing row times")
        if time[0] <= previous or time[-1] > header.t:
            raise ImplausibleError(
                BACKWARDS,
                f"expected rows in ({previous:g}, {header.t:g}] s but found {time[0]:.9g}..{time[-1]:.9g}",
            )
        self._last[(f"{kind} rows", header.sender)] = _Last(float(time[-1]), header.seq)

    def final(self, sender: int, problem: str | None) -> None:
        """A final report of ``sender`` (0: the plant), whose figures ``problem`` (None: possible)."""
        if sender in self._finals:
            raise ImplausibleError(SECOND_FINAL, f"expected one final report of sender {sender} but found another")
        now = self._now()
        if now is not None and not self.ending and now < self.scenario.duration - CLOCK_SLACK:
            raise ImplausibleError(
                EARLY_FINAL,
                f"expected it from t = {self.scenario.duration - CLOCK_SLACK:g} s on but it came at {now:.3f}",
            )
        if problem is not None:
            raise ImplausibleError(OUT_OF_RANGE, problem)
        self._finals.add(sender)


def _percentiles_problem(name: str, p: Percentiles, most: int) -> str | None:
    if p.count > most:
        return f"{name}.count: expected at most {most} but found {p.count}"
    values = [v for v in (p.p50, p.p99, p.max) if v is not None]
    if values != sorted(values):
        return f"{name}: expected p50 <= p99 <= max but found {p.p50}, {p.p99}, {p.max}"
    return None


def _drops_problem(drops: Drops) -> str | None:
    if drops.total != sum(drops.by_kind.values()):
        return f"dropped.total: expected the sum of by_kind {sum(drops.by_kind.values())} but found {drops.total}"
    return None


def agent_stats_problem(scenario: Scenario, stats: AgentStats) -> str | None:
    """What is impossible in an agent's final figures (None: nothing): more ticks than the run has, links
    it does not listen to, more dropped, stale or delivered than offered."""
    ticks = scenario.ticks + 1
    if stats.ticks > ticks:
        return f"ticks: expected at most {ticks} but found {stats.ticks}"
    if stats.catch_up_ticks > stats.ticks:
        return f"catch_up_ticks: expected at most ticks {stats.ticks} but found {stats.catch_up_ticks}"
    if stats.published > stats.ticks + 1:
        return f"published: expected at most {stats.ticks + 1} but found {stats.published}"
    listened = {str(j) for j in scenario.in_neighbours(stats.robot)}
    if not set(stats.links) <= listened:
        return f"links: expected in-neighbours among {sorted(listened)} but found {sorted(set(stats.links) - listened)}"
    for j, link in stats.links.items():
        offered, dropped = link.offered, link.dropped_cut + link.dropped_loss
        if dropped > offered:
            return f"links.{j}: expected at most the {offered} offered dropped but found {dropped}"
        if link.duplicated > offered or link.received > offered + link.duplicated:
            return f"links.{j}: expected received <= offered + duplicated but found {link.received}"
        if link.stale > link.received or link.timed_out_ticks > stats.ticks:
            return (
                f"links.{j}: expected stale <= received, timed out <= ticks; found {link.stale}, {link.timed_out_ticks}"
            )
        for name, p in (("latency_s", link.latency_s), ("delay_s", link.delay_s), ("age_s", link.age_s)):
            if problem := _percentiles_problem(f"links.{j}.{name}", p, link.offered + link.duplicated + ticks):
                return problem
    return _percentiles_problem("pose_age_s", stats.pose_age_s, ticks) or _drops_problem(stats.dropped)


def plant_stats_problem(scenario: Scenario, stats: PlantStats) -> str | None:
    """What is impossible in the plant's final figures (None: nothing)."""
    steps = scenario.ticks * scenario.plant_steps_per_tick + 1
    if stats.steps > steps:
        return f"steps: expected at most {steps} but found {stats.steps}"
    if any(not 1 <= e.robot <= scenario.robots.count for e in stats.events):
        return f"events: expected robots in 1..{scenario.robots.count}"
    return _drops_problem(stats.dropped)
