"""The agent node: bus I/O around :func:`agents.core.agent_step`, shared by the process and the lockstep runner.

Each tick: receive (own pose, latest Y_j of each in-neighbour) -> core step -> publish Y_i, send u_i,
publish alarm changes and (batched) telemetry. Malformed messages are dropped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from zenfdi.agents.core import AgentOutputs, AgentParams, AgentState, agent_step, initial_agent_state
from zenfdi.agents.observer import hold_input
from zenfdi import wire
from zenfdi.bus import Bus
from zenfdi.errors import WireError
from zenfdi.keys import Keys
from zenfdi.network import LinkModel
from zenfdi.scenario import MESSAGE_FAULTS, BiasedYFault, Fault, FrozenYFault, LinkSettings, Scenario, SilentFault
from zenfdi.stats import DropCounter, percentiles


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


class AgentNode:
    def __init__(self, bus: Bus, scenario: Scenario, robot: int, thresholds: np.ndarray, keys: Keys) -> None:
        self.bus, self.scenario, self.keys = bus, scenario, keys
        self.robot = robot  # 1-based
        self.params = AgentParams.from_scenario(scenario, robot - 1, thresholds)
        self.count = scenario.robots.count
        self.neighbours = sorted({j for j, i in scenario.listened_arcs() if i == robot})  # 1-based
        self.start_wall = 0.0  # wall time of t = 0: run time = wall - start_wall (0 in lockstep)
        self.link_models = {j: LinkModel.for_link(scenario.network, scenario.seed, j, robot) for j in self.neighbours}
        self.faults: list[Fault] = [f for f in scenario.faults if f.kind in MESSAGE_FAULTS and f.robot == robot]
        self._frozen_y: dict[int, np.ndarray] = {}  # fault index -> Y held
        self._senders = range(1, self.count + 1)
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
        self._telemetry: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self._last: tuple[int, AgentOutputs] | None = None  # previous tick and its outputs
        for key in (keys.y(robot), keys.cmd(robot), keys.telemetry(robot)):
            bus.advertise(key)
        for key in (keys.alarm(robot), keys.stats(robot)):
            bus.advertise(key, must_arrive=True)
        self.caught_up_ticks = 0
        self.published_y = 0
        self._now = 0.0

    # --- receive ---------------------------------------------------------------------------------

    def _receive(self) -> None:
        # only the newest valid pose matters: decode newest first, leave older ones undecoded
        for _key, payload, _received in reversed(self._pose_sub.drain()):
            try:
                body = wire.unpack(payload, "pose", senders=range(0, 1))
                pose = wire.array_field(body, "x", (2,))
            except WireError as exc:
                self.drops.drop("pose", str(exc))
                continue
            if body["q"] > self._pose_seq:
                self._pose, self._pose_seq = pose, body["q"]
            break
        now = self._now
        for j, subscription in self._y_subs.items():
            link, model = self.links[j], self.link_models[j]
            for _key, payload, received in subscription.drain():
                model.offer((payload, received), received - self.start_wall)
            for released, (payload, received) in model.release(now):
                try:
                    body = wire.unpack(payload, "y", senders=self._senders)
                    if body["s"] != j:
                        raise WireError(f"expected sender {j} on {self.keys.y(j)} but found {body['s']}")
                    y = wire.array_field(body, "y", (self.count, 2))
                except WireError as exc:
                    self.drops.drop("y", str(exc))
                    continue
                link.received += 1
                link.latency.append(received - body["w"])
                link.delay.append(released - (body["w"] - self.start_wall))
                if body["q"] <= link.seq:
                    link.stale += 1
                    continue
                link.seq, link.y, link.sent_wall = body["q"], y, body["w"]

    # --- tick ------------------------------------------------------------------------------------

    def tick(self, tick: int, wall: float) -> AgentOutputs | None:
        """Run tick number ``tick`` (run time tick * agent dt) at wall time ``wall``."""
        self._now = wall - self.start_wall
        self._receive()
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
        t = tick * self.scenario.agent_dt
        self.state, out = agent_step(self.state, self.params, self._pose, heard, tick, t, dt)
        self._last = (tick, out)
        self.ticks += 1
        self._publish(t, wall, out)
        return out

    def _published_y(self, t: float, y: np.ndarray) -> np.ndarray | None:
        """Y_i as the message faults active at t make it (None: silent)."""
        for index, fault in enumerate(self.faults):
            if not (fault.start <= t and (fault.end is None or t < fault.end)):
                self._frozen_y.pop(index, None)
                continue
            if isinstance(fault, SilentFault):
                return None
            if isinstance(fault, FrozenYFault):
                y = self._frozen_y.setdefault(index, y.copy())
            elif isinstance(fault, BiasedYFault):
                y = y.copy()
                y[fault.block - 1] += np.asarray(fault.vector)
        return y

    def _publish(self, t: float, wall: float, out: AgentOutputs) -> None:
        self.seq += 1
        y = self._published_y(t, out.y) if self.faults else out.y
        if y is not None:
            self.published_y += 1
            self.bus.publish(self.keys.y(self.robot), wire.pack("y", self.robot, self.seq, t, wall, y=y))
        self.bus.publish(self.keys.cmd(self.robot), wire.pack("cmd", self.robot, self.seq, t, wall, u=out.command))
        for targets, raised in ((out.raised, True), (out.cleared, False)):
            for k in targets:
                self.bus.publish(
                    self.keys.alarm(self.robot),
                    wire.pack(
                        "alarm", self.robot, self.seq, t, wall, target=int(k) + 1, raised=raised,
                        residual=float(out.residuals[k]), threshold=float(out.thresholds[k]),
                    ),
                )
        self._telemetry.append((t, out.residuals, out.thresholds, out.x_hat))
        if len(self._telemetry) >= self.scenario.emulator.telemetry_every:
            self.flush_telemetry(wall)

    def flush_telemetry(self, wall: float) -> None:
        if not self._telemetry:
            return
        rows = self._telemetry
        self._telemetry = []
        self.bus.publish(
            self.keys.telemetry(self.robot),
            wire.pack(
                "telemetry", self.robot, self.seq, rows[-1][0], wall, rows=len(rows),
                time=np.array([r[0] for r in rows]),
                residual=np.stack([r[1] for r in rows]),
                threshold=np.stack([r[2] for r in rows]),
                x_hat=np.stack([r[3] for r in rows]),
            ),
        )

    # --- runtime control -----------------------------------------------------------------------

    def add_fault(self, fault: Fault) -> None:
        if fault.kind in MESSAGE_FAULTS and fault.robot == self.robot:
            self.faults.append(fault)

    def end_fault(self, fault: Fault, end: float) -> None:
        for index, held in enumerate(self.faults):
            if held == fault:
                self.faults[index] = held.model_copy(update={"end": end})

    def change_link(self, source: int, settings: LinkSettings) -> None:
        if source in self.link_models:
            self.link_models[source].change(settings)

    # --- end -------------------------------------------------------------------------------------

    def stats(self) -> dict:
        return {
            "robot": self.robot,
            "ticks": self.ticks,
            "waiting_ticks": self.waiting_ticks,
            "caught_up_ticks": self.caught_up_ticks,
            "published": self.published_y,
            "dropped": self.drops.as_dict(),
            "links": {
                str(j): {
                    "received": link.received,
                    "stale": link.stale,
                    "offered": self.link_models[j].counters.offered,
                    "dropped_cut": self.link_models[j].counters.dropped_cut,
                    "dropped_loss": self.link_models[j].counters.dropped_loss,
                    "duplicated": self.link_models[j].counters.duplicated,
                    "timed_out_ticks": link.timed_out,
                    "latency_s": percentiles(link.latency),
                    "delay_s": percentiles(link.delay),
                    "age_s": percentiles(link.age),
                }
                for j, link in self.links.items()
            },
        }

    def finish(self, wall: float, extra: dict | None = None) -> dict:
        """Flush telemetry and publish the final statistics (``extra`` adds the shell's own figures)."""
        self.flush_telemetry(wall)
        stats = {**self.stats(), **(extra or {})}
        self.bus.publish(self.keys.stats(self.robot), wire.pack("stats", self.robot, self.seq, 0.0, wall, stats=stats))
        return stats
