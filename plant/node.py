"""The plant node: holds commands, integrates every robot (with faults and model uncertainty) and
publishes noisy poses; bus I/O around :func:`plant.dynamics.plant_step` and :func:`plant.measurement.measure`.

Step m integrates [t_m, t_m+1] with the commands held at that moment and publishes the measured pose
stamped t_m+1 (the process shell runs step m at its deadline t_m+1). A robot whose commands stop
arriving for ``plant.command_timeout`` s is stopped, and that is published as an event.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from zenfdi import messages as msg
from zenfdi.bus import Bus
from zenfdi.errors import WireError
from zenfdi.keys import Keys
from zenfdi.placement import initial_positions
from zenfdi.plant.dynamics import PlantModel, PlantState, plant_step
from zenfdi.plant.measurement import measure
from zenfdi.plant.noise import NoiseSource
from zenfdi.scenario import (
    ACTUATOR_FAULT_TYPES,
    MEASUREMENT_FAULT_TYPES,
    ActuatorFault,
    Fault,
    LinkSettings,
    MeasurementFault,
    Scenario,
)
from zenfdi.seeding import Stream, generator
from zenfdi.stats import DropCounter, LoopTiming, PlantEventRecord, PlantStats
from zenfdi.wire import Header

TELEMETRY_EVERY = 20  # plant steps per telemetry batch
HANDSHAKE_EVERY = 0.1  # s between repeats of the initial poses before the start


def plant_rng(scenario: Scenario) -> np.random.Generator:
    """The plant's noise stream, independent of the placement draw."""
    return generator(scenario.seed, Stream.PLANT)


@dataclass
class PlantRows:
    """Plant steps recorded since the last telemetry batch (state at the start of each step)."""

    time: list[float] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)
    heading: list[np.ndarray] = field(default_factory=list)
    command: list[np.ndarray] = field(default_factory=list)
    faulty: list[np.ndarray] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.time)


class PlantNode:
    def __init__(self, bus: Bus, scenario: Scenario, keys: Keys, rng: np.random.Generator) -> None:
        self.bus, self.scenario, self.keys = bus, scenario, keys
        count = scenario.robots.count
        self.count = count
        self.dt = scenario.plant_dt
        self.model = PlantModel(kind=scenario.plant.model, offset=scenario.plant.offset)
        positions = initial_positions(scenario.robots, scenario.seed)
        self.state = PlantState(points=positions, heading=np.full(count, scenario.robots.heading))
        self.commands = np.zeros((count, 2))  # m/s, last command held per robot
        self.applied = np.zeros((count, 2))  # m, integral of the held commands since t = 0
        self._command_seq = np.full(count, -1)
        self._last_command_t = np.zeros(count)  # s run time of the last command received
        self.timed_out = np.zeros(count, bool)
        self.actuator_faults: list[ActuatorFault] = [f for f in scenario.faults if isinstance(f, ACTUATOR_FAULT_TYPES)]
        self.measurement_faults: list[MeasurementFault] = [
            f for f in scenario.faults if isinstance(f, MEASUREMENT_FAULT_TYPES)
        ]
        self._frozen_pose: dict[int, np.ndarray] = {}  # measurement fault index -> measured pose held
        self._expect_cmd = {i: msg.Expect.robot(count, i) for i in range(1, count + 1)}
        self._cmd_subs = {i: bus.subscribe(keys.cmd(i), depth=16) for i in range(1, count + 1)}
        self.drops = DropCounter()
        self.events: list[PlantEventRecord] = []
        self.seq = 0
        self.steps = 0
        for i in range(1, count + 1):
            bus.advertise(keys.pose(i))
        bus.advertise(keys.plant_telemetry)
        for key in (keys.plant_events, keys.plant_stats):
            bus.advertise(key, must_arrive=True)
        self._measurement_noise = NoiseSource(rng, scenario.plant.measurement_noise, count)
        self._model_uncertainty = NoiseSource(rng, scenario.plant.model_uncertainty, count)
        self._telemetry = PlantRows()
        self._initial: list[tuple[str, bytes]] | None = None  # the poses of t = 0, as sent
        self._last_handshake = -float("inf")

    def _header(self, t: float, wall: float, seq: int | None = None) -> Header:
        return Header(msg.PROCESS, self.seq if seq is None else seq, t, wall)

    def publish_initial_poses(self, wall: float) -> None:
        """Before the start: the poses of t = 0, measured once and repeated every ``HANDSHAKE_EVERY`` s
        until the agents have them (the same messages each time)."""
        if self._initial is None:
            self.publish_poses(0.0, wall)
            self._last_handshake = wall
            return
        if wall - self._last_handshake >= HANDSHAKE_EVERY:
            self._last_handshake = wall
            for key, payload in self._initial:
                self.bus.publish(key, payload)

    def publish_poses(self, t: float, wall: float) -> None:
        """Noisy measurements ``x_{i,m} = x_i + nu_i`` (4), one message per robot."""
        noise = self._measurement_noise.draw()
        measured, self._frozen_pose = measure(self.state.points, noise, self.measurement_faults, t, self._frozen_pose)
        self.seq += 1
        header = self._header(t, wall)
        sent = []
        for i in range(self.count):
            payload = msg.encode(msg.Pose(header, measured[i], self.applied[i].copy()))
            self.bus.publish(self.keys.pose(i + 1), payload)
            sent.append((self.keys.pose(i + 1), payload))
        if self._initial is None:
            self._initial = sent

    def _receive(self, t: float, wall: float) -> None:
        for i, subscription in self._cmd_subs.items():
            for _key, payload, _received in subscription.drain():
                try:
                    command = msg.decode(msg.Command, payload, self._expect_cmd[i])
                except WireError as exc:
                    self.drops.drop("cmd", str(exc))
                    continue
                if command.header.seq <= self._command_seq[i - 1]:
                    continue
                self._command_seq[i - 1] = command.header.seq
                self.commands[i - 1] = command.u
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
        self.events.append(PlantEventRecord(t=t, what=what, robot=robot))
        event = msg.PlantEvent(self._header(t, wall, seq=len(self.events)), what=what, robot=robot)
        self.bus.publish(self.keys.plant_events, msg.encode(event))

    def step(self, step: int, wall: float, dt: float | None = None, publish: bool = True) -> None:
        """Integrate from t_step over ``dt`` (default one plant period) and publish the new poses.

        ``publish=False`` skips poses that nobody will read (the lockstep runner's intermediate steps:
        an agent only ever uses the newest pose).
        """
        dt = self.dt if dt is None else dt
        t = step * self.dt
        self._receive(t, wall)
        uncertainty = self._model_uncertainty.draw()  # eta (1)
        rows = self._telemetry
        rows.time.append(t)
        rows.points.append(self.state.points)
        rows.heading.append(self.state.heading)
        rows.command.append(self.commands.copy())
        rows.faulty.append(self._faulty(t))
        self.state = plant_step(self.state, self.model, self.commands, self.actuator_faults, uncertainty, t, dt)
        self.applied = self.applied + dt * self.commands
        self.steps += 1
        if publish:
            self.publish_poses(t + dt, wall)
        if len(rows) >= TELEMETRY_EVERY:
            self.flush_telemetry(wall)

    def _faulty(self, t: float) -> np.ndarray:
        """(N,) 1 for every robot with an actuator or measurement fault acting at t."""
        mask = np.zeros(self.count)
        for fault in (*self.actuator_faults, *self.measurement_faults):
            if fault.active(t):
                mask[fault.robot - 1] = 1.0
        return mask

    # --- runtime changes -----------------------------------------------------------------------

    def add_fault(self, fault: Fault) -> None:
        if isinstance(fault, ACTUATOR_FAULT_TYPES):
            self.actuator_faults.append(fault)
        elif isinstance(fault, MEASUREMENT_FAULT_TYPES):
            self.measurement_faults.append(fault)

    def end_fault(self, fault: Fault, end: float) -> None:
        for index, actuator in enumerate(self.actuator_faults):
            if actuator == fault:
                self.actuator_faults[index] = actuator.model_copy(update={"end": end})
        for index, measurement in enumerate(self.measurement_faults):
            if measurement == fault:
                self.measurement_faults[index] = measurement.model_copy(update={"end": end})

    def change_link(self, source: int, target: int, settings: LinkSettings) -> None:
        """Links are between agents: nothing for the plant to do."""

    # --- end -------------------------------------------------------------------------------------

    def flush_telemetry(self, wall: float) -> None:
        rows = self._telemetry
        if not rows:
            return
        self._telemetry = PlantRows()
        batch = msg.PlantTelemetry(
            self._header(rows.time[-1], wall),
            time=np.array(rows.time),
            points=np.stack(rows.points),
            heading=np.stack(rows.heading),
            command=np.stack(rows.command),
            faulty=np.stack(rows.faulty),
        )
        self.bus.publish(self.keys.plant_telemetry, msg.encode(batch))

    def finish(self, wall: float, loop: LoopTiming | None = None) -> PlantStats:
        self.flush_telemetry(wall)
        stats = PlantStats(steps=self.steps, dropped=self.drops.summary(), events=list(self.events), loop=loop)
        self.bus.publish(self.keys.plant_stats, msg.encode(msg.PlantFinal(self._header(0.0, wall), stats)))
        return stats
