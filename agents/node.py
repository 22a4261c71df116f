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
from zenfdi.graph import in_neighbours
from zenfdi.keys import Keys
from zenfdi.scenario import Scenario
from zenfdi.stats import DropCounter, percentiles


@dataclass
class NeighbourLink:
    """What robot i knows of one in-neighbour j: its latest Y_j and the link's figures."""

    received: int = 0
    stale: int = 0  # arrived with a sequence number not newer than the one held (reordered)
    seq: int = -1
    y: np.ndarray | None = None
    sent_wall: float = 0.0
    latency: list[float] = field(default_factory=list)  # s, publish -> receipt
    age: list[float] = field(default_factory=list)  # s, publish -> the tick that uses it


class AgentNode:
    def __init__(self, bus: Bus, scenario: Scenario, robot: int, thresholds: np.ndarray, keys: Keys) -> None:
        self.bus, self.scenario, self.keys = bus, scenario, keys
        self.robot = robot  # 1-based
        self.params = AgentParams.from_scenario(scenario, robot - 1, thresholds)
        self.count = scenario.robots.count
        self.neighbours = [j + 1 for j in in_neighbours(scenario.adjacency(), robot - 1)]  # 1-based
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
        for j, subscription in self._y_subs.items():
            link = self.links[j]
            for _key, payload, received in subscription.drain():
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
                if body["q"] <= link.seq:
                    link.stale += 1
                    continue
                link.seq, link.y, link.sent_wall = body["q"], y, body["w"]

    # --- tick ------------------------------------------------------------------------------------

    def tick(self, tick: int, wall: float) -> AgentOutputs | None:
        """Run tick number ``tick`` (run time tick * agent dt) at wall time ``wall``."""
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
        for link in self.links.values():
            if link.y is not None:
                heard.append(link.y)
                link.age.append(wall - link.sent_wall)
        t = tick * self.scenario.agent_dt
        self.state, out = agent_step(self.state, self.params, self._pose, heard, tick, t, dt)
        self._last = (tick, out)
        self.ticks += 1
        self._publish(t, wall, out)
        return out

    def _publish(self, t: float, wall: float, out: AgentOutputs) -> None:
        self.seq += 1
        self.bus.publish(self.keys.y(self.robot), wire.pack("y", self.robot, self.seq, t, wall, y=out.y))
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

    # --- end -------------------------------------------------------------------------------------

    def stats(self) -> dict:
        return {
            "robot": self.robot,
            "ticks": self.ticks,
            "waiting_ticks": self.waiting_ticks,
            "caught_up_ticks": self.caught_up_ticks,
            "published": self.seq,
            "dropped": self.drops.as_dict(),
            "links": {
                str(j): {
                    "received": link.received,
                    "stale": link.stale,
                    "latency_s": percentiles(link.latency),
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
