"""The agent node: bus I/O around :func:`agents.core.agent_step` (a batch of one) and the tick's
publishing step (:class:`agents.publishing.Sender`), both shared with the lockstep runner.

Before the start, :meth:`AgentNode.initialize` sets ``Y_i(0)`` from the first pose and publishes it
(stamped one period before t = 0, outside any link impairment), so that at tick 0 every neighbour's
initial estimate is known, as the analysis assumes (docs/math.md, "The observer as it runs").

Each tick n (run time t_n = n dt): receive (own pose, the Y_j of each in-neighbour) -> core step ->
publish Y_i, send u_i, publish alarm changes, communication-alarm changes and (batched) telemetry.
The Y_j used at tick n is the newest one its sender published at a tick before n: one arriving early
(from the sender's tick n or later) waits for a later tick, so the emulator's trajectory is always one
the discrete-time analysis covers. Ticks the process missed are stepped late, one by one, with the
data at hand (their ages count). Malformed messages are dropped and counted.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np

from zenfdi.agents.accommodation.decision import VoteBook
from zenfdi.agents.accommodation.team import Accommodator, vote_links
from zenfdi.agents.core import AgentOutputs, AgentParams, AgentState, agent_step, initial_agent_state
from zenfdi.agents.observer import neighbour_sum
from zenfdi.agents.publishing import Sender
from zenfdi.agents.reception import LinkAlarmEvent, NeighbourLink, Reception
from zenfdi.agents.recovery import Recovery, recovery_for
from zenfdi.agents.thresholds.age import AgeBound, Runner
from zenfdi.bus import Bus
from zenfdi.network import LinkModel
from zenfdi.plausibility import drained
from zenfdi.scenario import MESSAGE_FAULT_TYPES, Fault, LinkSettings, MessageFault, Scenario
from zenfdi.shell import handshake_every
from zenfdi.stats import AccommodationEvent, AgentStats, DropCounter, LoopTiming, RecoveryStats
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys
from zenfdi.wire.receive import decoded

log = logging.getLogger(__name__)


@dataclass
class TelemetryRows:
    """Ticks recorded since the last telemetry batch."""

    time: list[float] = field(default_factory=list)
    residual: list[np.ndarray] = field(default_factory=list)
    threshold: list[np.ndarray] = field(default_factory=list)
    x_hat: list[np.ndarray] = field(default_factory=list)
    link_age: list[list[float]] = field(default_factory=list)  # per in-neighbour (Reception.used_ages)
    link_latency: list[list[float]] = field(default_factory=list)

    def add(
        self,
        t: float,
        residuals: np.ndarray,
        thresholds: np.ndarray,
        x_hat: np.ndarray,
        ages: list[float],
        delays: list[float],
    ) -> None:
        self.time.append(t)
        self.residual.append(residuals)
        self.threshold.append(thresholds)
        self.x_hat.append(x_hat)
        self.link_age.append(list(ages))
        self.link_latency.append(list(delays))

    def __len__(self) -> int:
        return len(self.time)


def link_alarm_changes(robot: int, seq: int, events: list[LinkAlarmEvent], wall: float) -> list[msg.LinkAlarmChange]:
    return [
        msg.LinkAlarmChange(Header(robot, seq, event.t, wall), event.source, event.raised, event.age)
        for event in events
    ]


def agent_stats(
    robot: int,
    ticks: int,
    catch_up_ticks: int,
    published: int,
    drops: DropCounter,
    reception: Reception,
    loop: LoopTiming | None = None,
    recovery: RecoveryStats | None = None,
    accommodation: list[AccommodationEvent] | None = None,
) -> AgentStats:
    """An agent's final statistics (``loop``: the shell's deadline figures, None in lockstep;
    ``recovery``: with agents.recovery.enabled; ``accommodation``: what its accommodation did)."""
    return AgentStats(
        robot=robot,
        ticks=ticks,
        catch_up_ticks=catch_up_ticks,
        published=published,
        dropped=drops.summary(),
        links={str(j): reception.link_stats(j) for j in reception.links},
        pose_age_s=reception.pose_age.summary(),
        loop=loop,
        violations=[list(run) for run in reception.violations],
        violations_dropped=reception.violations_dropped,
        recovery=recovery,
        accommodation=accommodation or [],
    )


class AgentNode:
    """One robot's agent on a bus: receives its pose and its in-neighbours' Y_j, steps the core
    (a batch of one) at each tick, publishes Y_i, its command, alarm changes and telemetry."""

    def __init__(
        self,
        bus: Bus,
        scenario: Scenario,
        robot: int,
        thresholds: np.ndarray,
        keys: Keys,
        age: AgeBound,
        runner: Runner = "emulator",
    ) -> None:
        """``thresholds`` (T, N) m: this observer's row of the threshold table; ``runner``: which one
        drives the node (the recovery's transport allowance)."""
        self.bus, self.scenario, self.keys, self.age = bus, scenario, keys, age
        self.robot = robot  # 1-based
        self.index = robot - 1
        self.dt = scenario.agent_dt
        self.params = AgentParams.from_scenario(scenario, [self.index], thresholds[:, None, :])
        self.count = scenario.robots.count
        self.reception = Reception(scenario, robot, age)
        self.neighbours = self.reception.neighbours
        faults: list[MessageFault] = [
            f for f in scenario.faults if isinstance(f, MESSAGE_FAULT_TYPES) and f.robot == robot
        ]
        self.sender = Sender(robot, faults, frozen_y={})  # the Y held by a freeze fault, by fault index
        self._expect_pose = msg.Expect.process(self.count)
        self._expect_y = {j: msg.Expect.robot(self.count, j) for j in self.neighbours}
        self._pose_sub = bus.subscribe(keys.pose(robot), depth=8, stamped=False)
        self._y_subs = {j: bus.subscribe(keys.y(j), depth=64, stamped=True) for j in self.neighbours}
        self.state: AgentState | None = None
        self.drops = DropCounter()
        self.recovery: Recovery | None = recovery_for(bus, scenario, keys, robot, self.reception, self.drops, runner)
        self.ticks = 0
        self.catch_up_ticks = 0  # ticks stepped late, after the process missed their deadline
        self._telemetry = TelemetryRows()
        # the first batch is cut short by the robot's number, so that the team's batches (a few kB each)
        # spread over the ticks instead of all going through the router on the same one
        every = scenario.emulator.telemetry_every
        self._telemetry_due = 1 + (robot - 1) % every
        self._last_tick = -1
        self._last_handshake = -float("inf")
        self._handshake_every = handshake_every(self.count)
        self._now = 0.0
        self._events_logged = 0
        for key in (keys.y(robot), keys.cmd(robot), keys.telemetry(robot)):
            bus.advertise(key)
        # accommodation (issue 23): None with ``accommodation: none``, which leaves every tick as it was
        self.accommodator: Accommodator | None = None
        if scenario.accommodation.mode != "none":
            self.accommodator = Accommodator.create(
                scenario, [self.index], thresholds[:, None, :], age, self.params.reference
            )
            self.params = dataclasses.replace(
                self.params, thresholds=self.accommodator.table, reference=self.accommodator.reference
            )
            self._vote_links = vote_links(scenario, robot)
            self._vote_subs = {j: bus.subscribe(keys.votes(j), depth=16, stamped=True) for j in self.neighbours}
            bus.advertise(keys.votes(robot))
        for key in (keys.alarm(robot), keys.link_alarm(robot), keys.stats(robot)):
            bus.advertise(key, must_arrive=True)

    @property
    def start_wall(self) -> float:
        """Wall time of t = 0: run time = wall - start_wall (0 in lockstep)."""
        return self.reception.start_wall

    @start_wall.setter
    def start_wall(self, wall: float) -> None:
        self.reception.start_wall = wall

    @property
    def links(self) -> dict[int, NeighbourLink]:
        return self.reception.links

    @property
    def link_models(self) -> dict[int, LinkModel]:
        return self.reception.link_models

    @property
    def pose(self) -> msg.Pose | None:
        return self.reception.pose

    @property
    def faults(self) -> list[MessageFault]:
        """This robot's message faults, as they stand now."""
        return self.sender.faults

    @property
    def seq(self) -> int:
        """The sequence number of the last tick."""
        return self.sender.seq

    # --- receive ---------------------------------------------------------------------------------

    def _receive_pose(self) -> None:
        for _key, pose, _received in decoded(
            msg.Pose, drained(self._pose_sub, "pose", self.drops), self._expect_pose, self.drops, "pose"
        ):
            self.reception.receive_pose(pose)

    def _receive_estimates(self) -> None:
        for j, subscription in self._y_subs.items():
            for _key, estimate, received in decoded(
                msg.Estimate, drained(subscription, "y", self.drops), self._expect_y[j], self.drops, "y"
            ):
                self.reception.receive_estimate(j, estimate, received)
            released = self.reception.release(j, self._now)
            if self.recovery is not None:
                self.recovery.collect(j, self._now, self.start_wall, released)

    # --- before the start ------------------------------------------------------------------------

    def initialize(self, wall: float) -> bool:
        """Before the start: set Y_i(0) from the first pose and (re)publish it every
        :func:`zenfdi.shell.handshake_every` s; True once every in-neighbour's initial estimate is held too."""
        self._receive_pose()
        self._receive_estimates()
        pose = self.reception.pose = self.reception.pose_at(0.0)
        if pose is None:
            return False
        if self.state is None:
            self.state = initial_agent_state(self.params, pose.measured_y[None])
        if wall - self._last_handshake >= self._handshake_every or wall < self._last_handshake:
            self._last_handshake = wall
            header = Header(self.robot, 0, -self.dt, wall)  # tick -1: Y_i(0) is what tick 0 will use
            self.bus.publish(self.keys.y(self.robot), msg.encode(msg.Estimate(header, self.state.observer.y[0])))
        return self.reception.ready()

    # --- tick ------------------------------------------------------------------------------------

    def tick(self, tick: int, wall: float) -> AgentOutputs | None:
        """Run tick number ``tick`` (run time tick * agent dt) at wall time ``wall``, after stepping any
        ticks missed since the last one; the outputs are those of a batch of one."""
        self._now = wall - self.start_wall
        self._receive_pose()
        self._receive_estimates()
        if self.state is None:  # no pose before the start (the handshake gates the start, so only by hand)
            pose = self.reception.pose = self.reception.pose_at(0.0)
            if pose is None:
                return None
            self.state = initial_agent_state(self.params, pose.measured_y[None])
        for late in range(self._last_tick + 1, tick):
            self._step(late, wall, publish=False)
            self.catch_up_ticks += 1
        return self._step(tick, wall, publish=True)

    def _step(self, tick: int, wall: float, publish: bool) -> AgentOutputs:
        t = tick * self.dt
        pose = self.reception.pose = self.reception.pose_at(t)
        if self.state is None or pose is None:
            raise RuntimeError("an agent steps only once initialized")  # internal: tick() ensures it
        heard, events = self.reception.inputs(t, pose)
        self.publish_link_alarms(events)
        total, count = neighbour_sum(heard, self.count)
        own = pose.measured_y[None]
        if self.accommodator is not None:
            own = self.accommodator.own_y(own)
        self.state, out = agent_step(self.state, self.params, own, total[None], np.array([count]), tick, t, self.dt)
        if self.accommodator is not None:
            out = self._accommodate(tick, t, wall, out, pose.measured_y[None])
        self._last_tick = tick
        self.ticks += 1
        header, y, alarms = self.sender.tick(out, 0, t, wall, send_y=publish)
        if y is not None:
            if self.recovery is not None:  # this tick's requests and answers ride the Y (docs/recovery.md)
                asks, resends = self.recovery.carry(t)
                estimate = msg.Estimate(header, y, asks, resends)
            else:
                estimate = msg.Estimate(header, y)
            self.bus.publish(self.keys.y(self.robot), msg.encode(estimate))
            if self.recovery is not None:
                self.recovery.published(estimate)
        if publish:
            self.bus.publish(self.keys.cmd(self.robot), msg.encode(msg.Command(header, out.command[0])))
            if self.recovery is not None:
                self.recovery.ask(t, wall)
        for change in alarms:
            self.bus.publish(self.keys.alarm(self.robot), msg.encode(change))
        reception = self.reception
        self._telemetry.add(
            t, out.residuals[0], out.thresholds[0], out.x_hat[0], reception.used_ages, reception.used_delays
        )
        if len(self._telemetry) >= self._telemetry_due:
            self.flush_telemetry(wall)
            self._telemetry_due = self.scenario.emulator.telemetry_every
        return out

    def _accommodate(self, tick: int, t: float, wall: float, out: AgentOutputs, measured: np.ndarray) -> AgentOutputs:
        """Vote books in (through their links' models), decisions and the estimator, the book out; an
        excluded robot's Y and votes are no longer listened to."""
        acc = self.accommodator
        if acc is None or self.state is None:
            raise RuntimeError("accommodation only with an accommodator, once initialized")  # internal
        for j, subscription in list(self._vote_subs.items()):
            expect = msg.Expect.robot(self.count, j)
            for _key, votes, received in decoded(msg.Votes, subscription.drain(), expect, self.drops, "votes"):
                self._vote_links[j].offer(votes, received - self.start_wall)
            for _when, votes in self._vote_links[j].release(t):
                acc.receive_votes(0, VoteBook(votes.stamp, votes.since, votes.compensated, votes.gave_up))
        before = acc.members[0].copy()
        commands = acc.after_step(tick, self.state.alarms.active, measured, out.command)
        for k in np.flatnonzero(before & ~acc.members[0]):
            robot = int(k) + 1
            self.reception.forget(robot)
            self._y_subs.pop(robot, None)
            self._vote_subs.pop(robot, None)
            self._vote_links.pop(robot, None)
            self.neighbours = self.reception.neighbours
        for event in acc.events[self._events_logged :]:
            log.info("robot %d: %s robot %d at t = %g s", self.robot, event.kind, event.robot, event.t)
        self._events_logged = len(acc.events)
        self.params = dataclasses.replace(self.params, reference=acc.reference)
        if acc.votes_due(tick):
            book = acc.outgoing(0, tick)
            votes = msg.Votes(
                Header(self.robot, self.seq + 1, t, wall), book.stamp, book.since, book.compensated, book.gave_up
            )
            self.bus.publish(self.keys.votes(self.robot), msg.encode(votes))
        return dataclasses.replace(out, command=commands)

    def publish_link_alarms(self, events: list[LinkAlarmEvent]) -> None:
        for change in link_alarm_changes(self.robot, self.seq, events, self._now + self.start_wall):
            self.bus.publish(self.keys.link_alarm(self.robot), msg.encode(change))

    def flush_telemetry(self, wall: float) -> None:
        rows = self._telemetry
        if not rows:
            return
        self._telemetry = TelemetryRows()
        batch = msg.AgentTelemetry(
            Header(self.robot, self.seq, rows.time[-1], wall),
            time=np.array(rows.time),
            residual=np.array(rows.residual),
            threshold=np.array(rows.threshold),
            x_hat=np.array(rows.x_hat),
            late_ticks=self.catch_up_ticks,
            link_age=np.array(rows.link_age, dtype=np.float64).reshape(len(rows), len(self.reception.columns)),
            link_latency=np.array(rows.link_latency, dtype=np.float64).reshape(len(rows), len(self.reception.columns)),
        )
        self.bus.publish(self.keys.telemetry(self.robot), msg.encode(batch))

    # --- runtime changes -----------------------------------------------------------------------

    def add_fault(self, fault: Fault) -> None:
        if isinstance(fault, MESSAGE_FAULT_TYPES) and fault.robot == self.robot:
            self.faults.append(fault)

    def end_fault(self, fault: Fault, end: float) -> None:
        for index, held in enumerate(self.faults):
            if held == fault:
                self.faults[index] = held.model_copy(update={"end": end})

    def change_link(self, source: int, target: int, settings: LinkSettings) -> None:
        """Only the receiver of a link applies its change."""
        if target == self.robot and source in self.reception.link_models:
            self.reception.link_models[source].change(settings)
            if self.recovery is not None:
                self.recovery.change(source, settings)

    # --- end -------------------------------------------------------------------------------------

    def stats(self, loop: LoopTiming | None = None) -> AgentStats:
        recovery = self.recovery.stats() if self.recovery is not None else None
        return agent_stats(
            self.robot,
            self.ticks,
            self.catch_up_ticks,
            self.sender.published,
            self.drops,
            self.reception,
            loop,
            recovery,
            self.accommodator.reported(self.robot) if self.accommodator is not None else None,
        )

    def finish(self, wall: float, loop: LoopTiming | None = None) -> AgentStats:
        """Flush telemetry and publish the final statistics (``loop``: the shell's deadline figures)."""
        self.flush_telemetry(wall)
        stats = self.stats(loop)
        self.bus.publish(
            self.keys.stats(self.robot), msg.encode(msg.AgentFinal(Header(self.robot, self.seq, 0.0, wall), stats))
        )
        return stats
