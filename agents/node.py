"""The agent node: bus I/O around :func:`agents.core.agent_step`, shared by the process and the lockstep runner.

Before the start, :meth:`AgentNode.initialize` sets ``Y_i(0)`` from the first pose and publishes it
(stamped one period before t = 0, outside any link impairment), so that at tick 0 every neighbour's
initial estimate is known, as the analysis assumes (docs/math.md, "message age").

Each tick n (run time t_n = n dt): receive (own pose, the Y_j of each in-neighbour) -> core step ->
publish Y_i, send u_i, publish alarm changes, communication-alarm changes and (batched) telemetry.
The Y_j used at tick n is the newest one its sender published at a tick before n: one arriving early
(from the sender's tick n or later) waits for a later tick, so the emulator's trajectory is always one
the discrete-time analysis covers. Ticks the process missed are stepped late, one by one, with the
data at hand (their ages count). Malformed messages are dropped and counted.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from zenfdi import messages as msg
from zenfdi.agents.age import TICK, AgeBound
from zenfdi.agents.core import AgentOutputs, AgentParams, AgentState, agent_step, initial_agent_state
from zenfdi.agents.message_faults import published_y
from zenfdi.bus import Bus
from zenfdi.errors import WireError
from zenfdi.keys import Keys
from zenfdi.network import LinkModel
from zenfdi.scenario import MESSAGE_FAULT_TYPES, Fault, LinkSettings, MessageFault, Scenario
from zenfdi.stats import AgentStats, DropCounter, LinkStats, LoopTiming, Quantiles
from zenfdi.wire import Header

POSE = 0  # source number of a communication alarm on the own pose
HANDSHAKE_EVERY = 0.1  # s between repeats of the initial estimate before the start
HELD = 64  # released Y_j kept per link, newest first used


@dataclass
class NeighbourLink:
    """What robot i knows of one in-neighbour j: the Y_j it holds and the link's figures."""

    held: deque[msg.Estimate] = field(default_factory=lambda: deque(maxlen=HELD))  # released, by arrival
    used: msg.Estimate | None = None  # the Y_j of the last tick
    received: int = 0
    stale: int = 0  # arrived with a sequence number not newer than one already held (reordered, duplicated)
    latency: Quantiles = field(default_factory=Quantiles)  # s, publish -> receipt (transport only)
    delay: Quantiles = field(default_factory=Quantiles)  # s, publish -> release by the link model
    age: Quantiles = field(default_factory=Quantiles)  # s, age at use on the tick grid
    timed_out: int = 0  # ticks at which Y_j was older than network.neighbour_timeout
    alarm: bool = False  # communication alarm active

    def newest_usable(self, latest_t: float) -> msg.Estimate | None:
        """The newest Y_j published at run time <= ``latest_t``; older ones are forgotten. The initial
        estimate (published before t = 0) is always usable: it stands for Y_j at every time before 0."""
        best = None
        for estimate in self.held:
            usable = estimate.header.t <= latest_t + TICK or estimate.header.t < 0.0
            if usable and (best is None or estimate.header.seq > best.header.seq):
                best = estimate
        if best is not None:
            self.held = deque((e for e in self.held if e.header.seq >= best.header.seq), maxlen=HELD)
        return best


@dataclass
class TelemetryRows:
    """Ticks recorded since the last telemetry batch."""

    time: list[float] = field(default_factory=list)
    residual: list[np.ndarray] = field(default_factory=list)
    threshold: list[np.ndarray] = field(default_factory=list)
    x_hat: list[np.ndarray] = field(default_factory=list)

    def add(self, t: float, out: AgentOutputs) -> None:
        self.time.append(t)
        self.residual.append(out.residuals)
        self.threshold.append(out.thresholds)
        self.x_hat.append(out.x_hat)

    def __len__(self) -> int:
        return len(self.time)


class AgentNode:
    def __init__(
        self, bus: Bus, scenario: Scenario, robot: int, thresholds: np.ndarray, keys: Keys, age: AgeBound
    ) -> None:
        self.bus, self.scenario, self.keys, self.age = bus, scenario, keys, age
        self.robot = robot  # 1-based
        self.index = robot - 1
        self.dt = scenario.agent_dt
        # a Y is used once it is this old: one period (the newest), or the age bound itself (fixed lag)
        fixed = scenario.agents.reception == "fixed_lag"
        self.usable_lag = age.ages(age.lags) if fixed else self.dt
        self.params = AgentParams.from_scenario(scenario, self.index, thresholds)
        self.count = scenario.robots.count
        self.neighbours = scenario.in_neighbours(robot)
        self.start_wall = 0.0  # wall time of t = 0: run time = wall - start_wall (0 in lockstep)
        self.link_models = {j: LinkModel.for_link(scenario.network, scenario.seed, j, robot) for j in self.neighbours}
        self.faults: list[MessageFault] = [
            f for f in scenario.faults if isinstance(f, MESSAGE_FAULT_TYPES) and f.robot == robot
        ]
        self._frozen_y: dict[int, np.ndarray] = {}  # fault index -> Y held
        self._expect_pose = msg.Expect.process(self.count)
        self._expect_y = {j: msg.Expect.robot(self.count, j) for j in self.neighbours}
        self._pose_sub = bus.subscribe(keys.pose(robot), depth=8)
        self._y_subs = {j: bus.subscribe(keys.y(j), depth=64) for j in self.neighbours}
        self.links = {j: NeighbourLink() for j in self.neighbours}
        self.pose: msg.Pose | None = None  # the pose of the last tick
        self._poses: deque[msg.Pose] = deque(maxlen=16)  # newest valid poses received
        self.pose_alarm = False
        self.pose_age = Quantiles()
        self.state: AgentState | None = None
        self.seq = 0
        self.drops = DropCounter()
        self.ticks = 0
        self.catch_up_ticks = 0  # ticks stepped late, after the process missed their deadline
        self.published_y = 0
        self._telemetry = TelemetryRows()
        self._last_tick = -1
        self._last_handshake = -float("inf")
        self._now = 0.0
        for key in (keys.y(robot), keys.cmd(robot), keys.telemetry(robot)):
            bus.advertise(key)
        for key in (keys.alarm(robot), keys.link_alarm(robot), keys.stats(robot)):
            bus.advertise(key, must_arrive=True)

    # --- receive ---------------------------------------------------------------------------------

    def _receive_pose(self) -> None:
        for _key, payload, _received in self._pose_sub.drain():
            try:
                pose = msg.decode(msg.Pose, payload, self._expect_pose)
            except WireError as exc:
                self.drops.drop("pose", str(exc))
                continue
            if not self._poses or pose.header.seq > self._poses[-1].header.seq:
                self._poses.append(pose)

    def _pose_at(self, t: float) -> msg.Pose | None:
        """The newest pose stamped at or before run time t (else the oldest held)."""
        usable = [p for p in self._poses if p.header.t <= t + TICK]
        return usable[-1] if usable else (self._poses[0] if self._poses else None)

    def _receive_estimates(self) -> None:
        for j, subscription in self._y_subs.items():
            link, model = self.links[j], self.link_models[j]
            for _key, payload, received in subscription.drain():
                try:
                    estimate = msg.decode(msg.Estimate, payload, self._expect_y[j])
                except WireError as exc:
                    self.drops.drop("y", str(exc))
                    continue
                if estimate.header.t < 0.0:  # the initial estimate: before the run, outside the link model
                    self._hold(link, estimate, counted=False)
                    continue
                link.latency.add(received - estimate.header.wall)
                model.offer(estimate, received - self.start_wall)
            for released, estimate in model.release(self._now):
                link.received += 1
                link.delay.add(released - (estimate.header.wall - self.start_wall))
                self._hold(link, estimate, counted=True)

    @staticmethod
    def _hold(link: NeighbourLink, estimate: msg.Estimate, counted: bool) -> None:
        known = [e.header.seq for e in link.held] + ([link.used.header.seq] if link.used is not None else [])
        if known and estimate.header.seq <= max(known):
            link.stale += counted
            return
        link.held.append(estimate)

    # --- before the start ------------------------------------------------------------------------

    def initialize(self, wall: float) -> bool:
        """Before the start: set Y_i(0) from the first pose and (re)publish it every
        ``HANDSHAKE_EVERY`` s; True once every in-neighbour's initial estimate is held too."""
        self._receive_pose()
        self._receive_estimates()
        self.pose = self._pose_at(0.0)
        if self.pose is None:
            return False
        if self.state is None:
            self.state = initial_agent_state(self.params, self.pose.measured_y)
        if wall - self._last_handshake >= HANDSHAKE_EVERY or wall < self._last_handshake:
            self._last_handshake = wall
            header = Header(self.robot, 0, -self.dt, wall)  # tick -1: Y_i(0) is what tick 0 will use
            self.bus.publish(self.keys.y(self.robot), msg.encode(msg.Estimate(header, self.state.observer.y)))
        return all(link.held or link.used for link in self.links.values())

    # --- tick ------------------------------------------------------------------------------------

    def tick(self, tick: int, wall: float) -> AgentOutputs | None:
        """Run tick number ``tick`` (run time tick * agent dt) at wall time ``wall``, after stepping any
        ticks missed since the last one."""
        self._now = wall - self.start_wall
        self._receive_pose()
        self._receive_estimates()
        if self.state is None:  # no pose before the start (the handshake gates the start, so only by hand)
            self.pose = self._pose_at(0.0)
            if self.pose is None:
                return None
            self.state = initial_agent_state(self.params, self.pose.measured_y)
        for late in range(self._last_tick + 1, tick):
            self._step(late, wall, publish=False)
            self.catch_up_ticks += 1
        return self._step(tick, wall, publish=True)

    def _step(self, tick: int, wall: float, publish: bool) -> AgentOutputs:
        t = tick * self.dt
        self.pose = self._pose_at(t)
        if self.state is None or self.pose is None:
            raise RuntimeError("an agent steps only once initialized")  # internal: tick() ensures it
        heard = self._inputs(t)
        self.state, out = agent_step(self.state, self.params, self.pose.measured_y, heard, tick, t, self.dt)
        self._last_tick = tick
        self.ticks += 1
        self.seq += 1
        header = Header(self.robot, self.seq, t, wall)
        if publish:
            self._publish_estimate_and_command(header, out)
        self._publish_alarms(header, out)
        self._telemetry.add(t, out)
        if len(self._telemetry) >= self.scenario.emulator.telemetry_every:
            self.flush_telemetry(wall)
        return out

    def _inputs(self, t: float) -> list[np.ndarray]:
        """The Y_j to use at run time t (each published at a tick before t), their ages, and the
        communication alarms they raise or clear."""
        heard = []
        timeout = self.scenario.network.neighbour_timeout
        for j, link in self.links.items():
            newest = link.newest_usable(t - self.usable_lag)
            if newest is not None:
                link.used = newest
            age = None if link.used is None else self._age(t, link.used)
            self._link_alarm(j, link.alarm, age, t)
            link.alarm = self._late(age)
            if link.used is None:
                continue
            if timeout is not None and age is not None and age > timeout:
                link.timed_out += 1
                continue
            heard.append(link.used.y)
            link.age.add(age or 0.0)
        pose_age = abs(t - self.pose.header.t) if self.pose is not None else None
        if pose_age is not None:
            self.pose_age.add(pose_age)
        late_pose = pose_age is None or pose_age > self.age.pose_age + TICK
        if self.age.max_age is not None and late_pose != self.pose_alarm:
            self._publish_link_alarm(POSE, late_pose, pose_age, t)
        self.pose_alarm = late_pose and self.age.max_age is not None
        return heard

    def _age(self, t: float, estimate: msg.Estimate) -> float:
        """Age at use on the tick grid. Y_j(0), published before the start, stands for Y_j at every
        index up to 0: used at a tick before the reception's own lag has passed it counts as exactly
        that lag (fixed lag: ``Y_j^(n - D) = Y_j^0`` for n <= D), afterwards as old as it is."""
        age = t - estimate.header.t
        return max(age, self.usable_lag) if estimate.header.t < 0.0 else age

    def _late(self, age: float | None) -> bool:
        if self.age.max_age is None:
            return False  # no age bound, no communication alarm
        return age is None or age > self.age.max_age + TICK

    def _link_alarm(self, source: int, active: bool, age: float | None, t: float) -> None:
        late = self._late(age)
        if late != active:
            self._publish_link_alarm(source, late, age, t)

    def _publish_link_alarm(self, source: int, raised: bool, age: float | None, t: float) -> None:
        change = msg.LinkAlarmChange(Header(self.robot, self.seq, t, self._now + self.start_wall), source, raised, age)
        self.bus.publish(self.keys.link_alarm(self.robot), msg.encode(change))

    def _publish_estimate_and_command(self, header: Header, out: AgentOutputs) -> None:
        y: np.ndarray | None = out.y
        if self.faults:
            y, self._frozen_y = published_y(out.y, self.faults, header.t, self._frozen_y)
        if y is not None:
            self.published_y += 1
            self.bus.publish(self.keys.y(self.robot), msg.encode(msg.Estimate(header, y)))
        self.bus.publish(self.keys.cmd(self.robot), msg.encode(msg.Command(header, out.command)))

    def _publish_alarms(self, header: Header, out: AgentOutputs) -> None:
        for targets, raised in ((out.raised, True), (out.cleared, False)):
            for k in targets:
                change = msg.AlarmChange(
                    header,
                    target=int(k) + 1,
                    raised=raised,
                    residual=float(out.residuals[k]),
                    threshold=float(out.thresholds[k]),
                )
                self.bus.publish(self.keys.alarm(self.robot), msg.encode(change))

    def flush_telemetry(self, wall: float) -> None:
        rows = self._telemetry
        if not rows:
            return
        self._telemetry = TelemetryRows()
        batch = msg.AgentTelemetry(
            Header(self.robot, self.seq, rows.time[-1], wall),
            time=np.array(rows.time),
            residual=np.stack(rows.residual),
            threshold=np.stack(rows.threshold),
            x_hat=np.stack(rows.x_hat),
            late_ticks=self.catch_up_ticks,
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
        if target == self.robot and source in self.link_models:
            self.link_models[source].change(settings)

    # --- end -------------------------------------------------------------------------------------

    def _link_stats(self, j: int) -> LinkStats:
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

    def stats(self, loop: LoopTiming | None = None) -> AgentStats:
        return AgentStats(
            robot=self.robot,
            ticks=self.ticks,
            catch_up_ticks=self.catch_up_ticks,
            published=self.published_y,
            dropped=self.drops.summary(),
            links={str(j): self._link_stats(j) for j in self.links},
            pose_age_s=self.pose_age.summary(),
            loop=loop,
        )

    def finish(self, wall: float, loop: LoopTiming | None = None) -> AgentStats:
        """Flush telemetry and publish the final statistics (``loop``: the shell's deadline figures)."""
        self.flush_telemetry(wall)
        stats = self.stats(loop)
        self.bus.publish(
            self.keys.stats(self.robot), msg.encode(msg.AgentFinal(Header(self.robot, self.seq, 0.0, wall), stats))
        )
        return stats
