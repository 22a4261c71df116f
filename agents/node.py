"""The agent node: bus I/O around :func:`agents.core.agent_step`, shared by the process and the lockstep runner.

Each tick: receive (own pose, latest Y_j of each in-neighbour) -> core step -> publish Y_i, send u_i,
publish alarm changes and (batched) telemetry. Malformed messages are dropped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from zenfdi import messages as msg
from zenfdi.agents.core import AgentOutputs, AgentParams, AgentState, agent_step, initial_agent_state
from zenfdi.agents.message_faults import published_y
from zenfdi.agents.observer import hold_input
from zenfdi.bus import Bus
from zenfdi.errors import WireError
from zenfdi.keys import Keys
from zenfdi.network import LinkModel
from zenfdi.scenario import MESSAGE_FAULT_TYPES, Fault, LinkSettings, MessageFault, Scenario
from zenfdi.stats import AgentStats, DropCounter, LinkStats, LoopTiming, percentiles
from zenfdi.wire import Header


@dataclass
class NeighbourLink:
    """What robot i knows of one in-neighbour j: its latest Y_j and the link's figures."""

    received: int = 0
    stale: int = 0  # arrived with a sequence number not newer than the one held (reordered)
    seq: int = -1
    y: np.ndarray | None = None
    sent_wall: float = 0.0
    latency: list[float] = field(default_factory=list)  # s, publish -> receipt (transport only)
    delay: list[float] = field(default_factory=list)  # s, publish -> release by the link model
    age: list[float] = field(default_factory=list)  # s, publish -> the tick that uses it
    timed_out: int = 0  # ticks at which Y_j was older than network.neighbour_timeout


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
    def __init__(self, bus: Bus, scenario: Scenario, robot: int, thresholds: np.ndarray, keys: Keys) -> None:
        self.bus, self.scenario, self.keys = bus, scenario, keys
        self.robot = robot  # 1-based
        self.index = robot - 1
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
        self._pose: np.ndarray | None = None
        self._pose_seq = -1
        self.state: AgentState | None = None
        self.seq = 0
        self.drops = DropCounter()
        self.ticks = 0
        self.waiting_ticks = 0  # ticks spent waiting for a first pose
        self.caught_up_ticks = 0
        self.published_y = 0
        self._telemetry = TelemetryRows()
        self._last: tuple[int, AgentOutputs] | None = None  # previous tick and its outputs
        self._now = 0.0
        for key in (keys.y(robot), keys.cmd(robot), keys.telemetry(robot)):
            bus.advertise(key)
        for key in (keys.alarm(robot), keys.stats(robot)):
            bus.advertise(key, must_arrive=True)

    # --- receive ---------------------------------------------------------------------------------

    def _receive_pose(self) -> None:
        # only the newest valid pose matters: decode newest first, leave older ones undecoded
        for _key, payload, _received in reversed(self._pose_sub.drain()):
            try:
                pose = msg.decode(msg.Pose, payload, self._expect_pose)
            except WireError as exc:
                self.drops.drop("pose", str(exc))
                continue
            if pose.header.seq > self._pose_seq:
                self._pose, self._pose_seq = pose.x, pose.header.seq
            break

    def _receive_estimates(self) -> None:
        now = self._now
        for j, subscription in self._y_subs.items():
            link, model = self.links[j], self.link_models[j]
            for _key, payload, received in subscription.drain():
                try:
                    estimate = msg.decode(msg.Estimate, payload, self._expect_y[j])
                except WireError as exc:
                    self.drops.drop("y", str(exc))
                    continue
                model.offer((estimate, received), received - self.start_wall)
            for released, (estimate, received) in model.release(now):
                header = estimate.header
                link.received += 1
                link.latency.append(received - header.wall)
                link.delay.append(released - (header.wall - self.start_wall))
                if header.seq <= link.seq:
                    link.stale += 1
                    continue
                link.seq, link.y, link.sent_wall = header.seq, estimate.y, header.wall

    # --- tick ------------------------------------------------------------------------------------

    def tick(self, tick: int, wall: float) -> AgentOutputs | None:
        """Run tick number ``tick`` (run time tick * agent dt) at wall time ``wall``."""
        self._now = wall - self.start_wall
        self._receive_pose()
        self._receive_estimates()
        if self._pose is None:
            self.waiting_ticks += 1
            return None
        dt = self.scenario.agent_dt
        if self.state is None:
            self.state = initial_agent_state(self.params, self._pose)
        elif self._last is not None and tick - self._last[0] > 1:
            # ticks were skipped: the plant held the last commands all along
            gap = (tick - self._last[0] - 1) * dt
            observer = hold_input(self.state.observer, self._last[1].u_hat, gap)
            self.state = AgentState(observer=observer, alarms=self.state.alarms)
            self.caught_up_ticks += tick - self._last[0] - 1
        t = tick * self.scenario.agent_dt
        self.state, out = agent_step(self.state, self.params, self._pose, self._heard(wall), tick, t, dt)
        self._last = (tick, out)
        self.ticks += 1
        self._publish(t, wall, out)
        return out

    def _heard(self, wall: float) -> list[np.ndarray]:
        """The latest Y_j of every in-neighbour heard from (and not timed out), with their ages."""
        heard = []
        timeout = self.scenario.network.neighbour_timeout
        for link in self.links.values():
            if link.y is not None:
                age = wall - link.sent_wall
                if timeout is not None and age > timeout:
                    link.timed_out += 1
                    continue
                heard.append(link.y)
                link.age.append(age)
        return heard

    def _header(self, t: float, wall: float) -> Header:
        return Header(self.robot, self.seq, t, wall)

    def _publish(self, t: float, wall: float, out: AgentOutputs) -> None:
        self.seq += 1
        header = self._header(t, wall)
        y: np.ndarray | None = out.y
        if self.faults:
            y, self._frozen_y = published_y(out.y, self.faults, t, self._frozen_y)
        if y is not None:
            self.published_y += 1
            self.bus.publish(self.keys.y(self.robot), msg.encode(msg.Estimate(header, y)))
        self.bus.publish(self.keys.cmd(self.robot), msg.encode(msg.Command(header, out.command)))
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
        self._telemetry.add(t, out)
        if len(self._telemetry) >= self.scenario.emulator.telemetry_every:
            self.flush_telemetry(wall)

    def flush_telemetry(self, wall: float) -> None:
        rows = self._telemetry
        if not rows:
            return
        self._telemetry = TelemetryRows()
        batch = msg.AgentTelemetry(
            self._header(rows.time[-1], wall),
            time=np.array(rows.time),
            residual=np.stack(rows.residual),
            threshold=np.stack(rows.threshold),
            x_hat=np.stack(rows.x_hat),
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
            latency_s=percentiles(link.latency),
            delay_s=percentiles(link.delay),
            age_s=percentiles(link.age),
        )

    def stats(self, loop: LoopTiming | None = None) -> AgentStats:
        return AgentStats(
            robot=self.robot,
            ticks=self.ticks,
            waiting_ticks=self.waiting_ticks,
            caught_up_ticks=self.caught_up_ticks,
            published=self.published_y,
            dropped=self.drops.summary(),
            links={str(j): self._link_stats(j) for j in self.links},
            loop=loop,
        )

    def finish(self, wall: float, loop: LoopTiming | None = None) -> AgentStats:
        """Flush telemetry and publish the final statistics (``loop``: the shell's deadline figures)."""
        self.flush_telemetry(wall)
        stats = self.stats(loop)
        self.bus.publish(self.keys.stats(self.robot), msg.encode(msg.AgentFinal(self._header(0.0, wall), stats)))
        return stats
