"""The plant node: holds commands, applies faults and model uncertainty, integrates, publishes noisy poses.

Step m integrates [t_m, t_m+1] with the commands held at that moment and publishes the measured pose
stamped t_m+1 (the process shell runs step m at its deadline t_m+1). A robot whose commands stop
arriving for ``plant.command_timeout`` s is stopped, and that is published as an event.
"""

from __future__ import annotations

import numpy as np

from zenfdi.plant.dynamics import PlantState, active_faults, bounded_noise, faulty_input, single_integrator_step, unicycle_step
from zenfdi import wire
from zenfdi.bus import Bus
from zenfdi.errors import WireError
from zenfdi.keys import Keys
from zenfdi.scenario import MEASUREMENT_FAULTS, MESSAGE_FAULTS, Fault, FrozenPoseFault, PoseBiasFault, Scenario
from zenfdi.stats import DropCounter

PLANT_SENDER = 0
TELEMETRY_EVERY = 20  # plant steps per telemetry batch
NOISE_BLOCK = 512  # draws of (N, 2) noise made at once


class NoiseSource:
    """Bounded noise drawn in blocks from one generator: same sequence as drawing one at a time
    per block, far fewer numpy calls per step."""

    def __init__(self, rng: np.random.Generator, bound: float, count: int) -> None:
        self.rng, self.bound, self.count = rng, bound, count
        self._block = np.zeros((0, count, 2))
        self._next = 0

    def draw(self) -> np.ndarray:
        if self._next == len(self._block):
            self._block = bounded_noise(self.rng, self.bound, NOISE_BLOCK * self.count).reshape(NOISE_BLOCK, self.count, 2)
            self._next = 0
        self._next += 1
        return self._block[self._next - 1]


class PlantNode:
    def __init__(self, bus: Bus, scenario: Scenario, keys: Keys, rng: np.random.Generator) -> None:
        self.bus, self.scenario, self.keys, self.rng = bus, scenario, keys, rng
        count = scenario.robots.count
        self.count = count
        self.dt = scenario.plant_dt
        self.state = PlantState(points=scenario.initial_positions(), heading=np.full(count, scenario.robots.heading))
        self.commands = np.zeros((count, 2))  # m/s, last command held per robot
        self._command_seq = np.full(count, -1)
        self._last_command_t = np.zeros(count)  # s run time of the last command received
        self.timed_out = np.zeros(count, bool)
        self.faults: list[Fault] = [f for f in scenario.faults if f.kind not in MESSAGE_FAULTS]
        self._frozen_pose: dict[int, np.ndarray] = {}  # fault index -> measured pose held
        self._cmd_subs = {i: bus.subscribe(keys.cmd(i), depth=16) for i in range(1, count + 1)}
        self.drops = DropCounter()
        self.events: list[dict] = []
        self.seq = 0
        self.steps = 0
        for i in range(1, count + 1):
            bus.advertise(keys.pose(i))
        bus.advertise(keys.plant_telemetry)
        for key in (keys.plant_events, keys.plant_stats):
            bus.advertise(key, must_arrive=True)
        self._measurement_noise = NoiseSource(rng, scenario.plant.measurement_noise, count)
        self._model_uncertainty = NoiseSource(rng, scenario.plant.model_uncertainty, count)
        self._telemetry: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def publish_poses(self, t: float, wall: float) -> None:
        """Noisy measurements ``x_{i,m} = x_i + nu_i`` (4), one message per robot."""
        measured = self.state.points + self._measurement_noise.draw()
        for index, fault in enumerate(self.faults):
            if fault.kind not in MEASUREMENT_FAULTS:
                continue
            if not (fault.start <= t and (fault.end is None or t < fault.end)):
                self._frozen_pose.pop(index, None)
            elif isinstance(fault, PoseBiasFault):
                measured[fault.robot - 1] += np.asarray(fault.vector)
            elif isinstance(fault, FrozenPoseFault):
                measured[fault.robot - 1] = self._frozen_pose.setdefault(index, measured[fault.robot - 1].copy())
        self.seq += 1
        for i in range(self.count):
            self.bus.publish(self.keys.pose(i + 1), wire.pack("pose", PLANT_SENDER, self.seq, t, wall, x=measured[i]))

    def _receive(self, t: float, wall: float) -> None:
        for i, subscription in self._cmd_subs.items():
            for _key, payload, _received in subscription.drain():
                try:
                    body = wire.unpack(payload, "cmd", senders=range(i, i + 1))
                    command = wire.array_field(body, "u", (2,))
                except WireError as exc:
                    self.drops.drop("cmd", str(exc))
                    continue
                if body["q"] <= self._command_seq[i - 1]:
                    continue
                self._command_seq[i - 1] = body["q"]
                self.commands[i - 1] = command
                self._last_command_t[i - 1] = t
                if self.timed_out[i - 1]:
                    self.timed_out[i - 1] = False
                    self._event(t, wall, "command_resumed", i)
        silent = (t - self._last_command_t > self.scenario.plant.command_timeout) & ~self.timed_out
        for row in np.flatnonzero(silent):
            self.timed_out[row] = True
            self.commands[row] = 0.0
            self._event(t, wall, "command_timeout", int(row) + 1)

    def _event(self, t: float, wall: float, what: str, robot: int) -> None:
        event = {"t": t, "what": what, "robot": robot}
        self.events.append(event)
        self.bus.publish(self.keys.plant_events, wire.pack("event", PLANT_SENDER, len(self.events), t, wall, what=what, robot=robot))

    def step(self, step: int, wall: float, dt: float | None = None, publish: bool = True) -> None:
        """Integrate from t_step over ``dt`` (default one plant period) and publish the new poses.

        ``publish=False`` skips poses that nobody will read (the lockstep runner's intermediate steps:
        an agent only ever uses the newest pose).
        """
        dt = self.dt if dt is None else dt
        t = step * self.dt
        self._receive(t, wall)
        faults = active_faults(self.faults, t)
        applied = faulty_input(self.commands, faults, t)
        applied += self._model_uncertainty.draw()  # eta (1)
        mask = np.zeros(self.count)
        for fault in faults:
            mask[fault.robot - 1] = 1.0
        self._telemetry.append((t, self.state.points, self.state.heading, self.commands.copy(), mask))
        if self.scenario.plant.model == "unicycle":
            self.state = unicycle_step(self.state, applied, self.scenario.plant.offset, dt)
        else:
            self.state = single_integrator_step(self.state, applied, dt)
        self.steps += 1
        if publish:
            self.publish_poses(t + dt, wall)
        if len(self._telemetry) >= TELEMETRY_EVERY:
            self.flush_telemetry(wall)

    def add_fault(self, fault: Fault) -> None:
        if fault.kind not in MESSAGE_FAULTS:
            self.faults.append(fault)

    def end_fault(self, fault: Fault, end: float) -> None:
        for index, held in enumerate(self.faults):
            if held == fault:
                self.faults[index] = held.model_copy(update={"end": end})

    def flush_telemetry(self, wall: float) -> None:
        if not self._telemetry:
            return
        rows, self._telemetry = self._telemetry, []
        self.bus.publish(
            self.keys.plant_telemetry,
            wire.pack(
                "plant_telemetry", PLANT_SENDER, self.seq, rows[-1][0], wall, rows=len(rows),
                time=np.array([r[0] for r in rows]),
                points=np.stack([r[1] for r in rows]),
                heading=np.stack([r[2] for r in rows]),
                command=np.stack([r[3] for r in rows]),
                faulty=np.stack([r[4] for r in rows]),
            ),
        )

    def finish(self, wall: float, extra: dict | None = None) -> dict:
        self.flush_telemetry(wall)
        stats = {"steps": self.steps, "dropped": self.drops.as_dict(), "events": self.events, **(extra or {})}
        self.bus.publish(self.keys.plant_stats, wire.pack("stats", PLANT_SENDER, self.seq, 0.0, wall, stats=stats))
        return stats


def plant_rng(scenario: Scenario) -> np.random.Generator:
    """The plant's noise stream: a child of the scenario seed, independent of the placement draw."""
    return np.random.default_rng(np.random.SeedSequence(scenario.seed, spawn_key=(1,)))
