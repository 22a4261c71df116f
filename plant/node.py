"""The plant node: holds commands, integrates every robot (with faults and model uncertainty) and
publishes noisy poses; bus I/O around :func:`plant.dynamics.plant_step` and :func:`plant.measurement.measure`.

Step m integrates [t_m, t_m+1] with the commands held at that moment and publishes the measured pose
stamped t_m+1 (the process shell runs step m at its deadline t_m+1). A robot whose commands stop
arriving for ``plant.command_timeout`` s is stopped, and that is published as an event.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from zenfdi.bus import Bus
from zenfdi.placement import initial_positions
from zenfdi.plant.dynamics import PlantModel, PlantState, acting, plant_steps
from zenfdi.plant.measurement import measure
from zenfdi.plant.noise import NoiseSource
from zenfdi.plausibility import Plausibility, drained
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
from zenfdi.shell import handshake_every
from zenfdi.stats import DropCounter, LoopTiming, PlantEventRecord, PlantStats
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys
from zenfdi.wire.receive import decoded

TELEMETRY_EVERY = 20  # plant steps per telemetry batch


def plant_rng(scenario: Scenario) -> np.random.Generator:
    """The plant's noise stream, independent of the placement draw."""
    return generator(scenario.seed, Stream.PLANT)


@dataclass
class PlantRows:
    """Plant steps recorded since the last telemetry batch (state at the start of each step), in chunks
    of consecutive steps."""

    time: list[np.ndarray] = field(default_factory=list)  # (S,) s
    points: list[np.ndarray] = field(default_factory=list)  # (S, N, 2) m
    heading: list[np.ndarray] = field(default_factory=list)  # (S, N) rad
    command: list[np.ndarray] = field(default_factory=list)  # (S, N, 2) m/s
    faulty: list[np.ndarray] = field(default_factory=list)  # (S, N)
    rows: int = 0

    def add(
        self, time: np.ndarray, points: np.ndarray, heading: np.ndarray, command: np.ndarray, faulty: np.ndarray
    ) -> None:
        self.time.append(time)
        self.points.append(points)
        self.heading.append(heading)
        self.command.append(command)
        self.faulty.append(faulty)
        self.rows += len(time)

    def __len__(self) -> int:
        return self.rows


class PlantNode:
    """The plant on a bus: holds the newest command of each robot, integrates the team, measures and
    publishes the poses, announces plant events and telemetry."""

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
        self._cmd_subs = {i: bus.subscribe(keys.cmd(i), depth=16, stamped=False) for i in range(1, count + 1)}
        self.drops = DropCounter()
        self.start_wall: float | None = None  # wall time of t = 0, once the start came (the plausibility clock)
        self._run_time = 0.0  # s, run time of the receiving step's wall time (or of the step itself)
        self._plausible = Plausibility(scenario, clock=lambda: self._run_time)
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
        self._handshake_every = handshake_every(count)
        # where telemetry batches go: published on the bus, or handed over as they are (lockstep runner)
        self.telemetry_sink: Callable[[msg.PlantTelemetry], None] = self._publish_telemetry

    def _header(self, t: float, wall: float, seq: int | None = None) -> Header:
        return Header(msg.PROCESS, self.seq if seq is None else seq, t, wall)

    def publish_initial_poses(self, wall: float) -> None:
        """Before the start: the poses of t = 0, measured once and repeated every
        :func:`zenfdi.shell.handshake_every` s until the agents have them (the same messages each time)."""
        if self._initial is None:
            self.publish_poses(0.0, wall)
            self._last_handshake = wall
            return
        if wall - self._last_handshake >= self._handshake_every:
            self._last_handshake = wall
            for key, payload in self._initial:
                self.bus.publish(key, payload)

    def measure_poses(self, t: float, wall: float) -> list[msg.Pose]:
        """Noisy measurements ``x_{i,m} = x_i + nu_i`` (4) at run time t, one message per robot."""
        noise = self._measurement_noise.draw()
        measured, self._frozen_pose = measure(self.state.points, noise, self.measurement_faults, t, self._frozen_pose)
        self.seq += 1
        header = self._header(t, wall)
        return [msg.Pose(header, measured[i], self.applied[i].copy()) for i in range(self.count)]

    def publish_poses(self, t: float, wall: float) -> None:
        sent = []
        for i, pose in enumerate(self.measure_poses(t, wall)):
            payload = msg.encode(pose)
            self.bus.publish(self.keys.pose(i + 1), payload)
            sent.append((self.keys.pose(i + 1), payload))
        if self._initial is None:
            self._initial = sent

    def _receive(self, t: float, wall: float) -> None:
        for i, subscription in self._cmd_subs.items():

            def plausible(key: str, command: msg.Command, owner: int = i) -> None:
                self._run_time = t if self.start_wall is None else max(t, wall - self.start_wall)  # late steps
                self._plausible.tick_message("cmd", key, command.header, owner=owner)

            samples = drained(subscription, "cmd", self.drops)
            for _key, command, _received in decoded(
                msg.Command, samples, self._expect_cmd[i], self.drops, "cmd", plausible
            ):
                self.accept_command(i, command.header.seq, command.u, t, wall)

    def accept_command(self, robot: int, seq: int, u: np.ndarray, t: float, wall: float) -> None:
        """Robot ``robot``'s command u (2,) m/s received at run time t: held if newer than the one held."""
        row = robot - 1
        if seq <= self._command_seq[row]:
            return
        self._command_seq[row] = seq
        self.commands[row] = u
        self._last_command_t[row] = t
        if self.timed_out[row]:
            self.timed_out[row] = False
            self._event(t, wall, "command_resumed", robot)

    def _check_timeouts(self, t: float, wall: float) -> None:
        """Stop every robot whose commands stopped ``command_timeout`` s ago (once)."""
        silent = (t - self._last_command_t > self.scenario.plant.command_timeout) & ~self.timed_out
        for row in np.flatnonzero(silent):
            self.timed_out[row] = True
            self.commands[row] = 0.0
            self._event(t, wall, "command_timeout", int(row) + 1)

    def _times_out_within(self, times: np.ndarray) -> int | None:
        """The first of ``times`` (S,) s at which a held command times out, if any."""
        timeout = self.scenario.plant.command_timeout
        if not len(times) or float(times[-1]) - float(self._last_command_t.min()) <= timeout:  # the common case
            return None
        due = (times[:, None] - self._last_command_t[None] > timeout) & ~self.timed_out
        hits = np.flatnonzero(due.any(axis=1))
        return int(hits[0]) if len(hits) else None

    def _event(self, t: float, wall: float, what: str, robot: int) -> None:
        self.events.append(PlantEventRecord(t=t, what=what, robot=robot))
        event = msg.PlantEvent(self._header(t, wall, seq=len(self.events)), what=what, robot=robot)
        self.bus.publish(self.keys.plant_events, msg.encode(event))

    def step(self, step: int, wall: float, dt: float | None = None, publish: bool = True) -> None:
        """Receive commands, integrate from t_step over ``dt`` (default one plant period) and publish
        the new poses (``publish=False``: no poses, nobody would read them)."""
        dt = self.dt if dt is None else dt
        self._receive(step * self.dt, wall)
        self.advance(step, 1, wall, dt)
        if publish:
            self.publish_poses(step * self.dt + dt, wall)
        self.flush_telemetry_if_due(wall)

    def advance(self, first: int, steps: int, wall: float, dt: float | None = None) -> None:
        """Integrate ``steps`` steps of ``dt`` s (default one plant period) from step ``first`` with the
        commands held (those received before), as batches between the moments a held command times out
        (checked at the start of every step)."""
        dt = self.dt if dt is None else dt
        times = (first + np.arange(steps)) * self.dt
        done = 0
        while done < steps:
            due = self._times_out_within(times[done:])
            if due == 0:
                self._check_timeouts(float(times[done]), wall)
                due = self._times_out_within(times[done + 1 :])
                due = None if due is None else due + 1
            upto = steps if due is None else done + due
            self._integrate(times[done:upto], wall, dt)
            done = upto

    def _integrate(self, times: np.ndarray, wall: float, dt: float) -> None:
        uncertainty = self._model_uncertainty.draw_many(len(times))  # eta (1)
        trajectory = plant_steps(self.state, self.model, self.commands, self.actuator_faults, uncertainty, times, dt)
        held = np.repeat(self.commands[None], len(times), axis=0)
        self._telemetry.add(times, trajectory.points[:-1], trajectory.heading[:-1], held, self._faulty(times))
        self.state = trajectory.state(len(times))
        moves = np.concatenate([self.applied[None], dt * held])
        self.applied = np.cumsum(moves, axis=0)[-1]  # the steps added in order, as one after the other
        self.steps += len(times)

    def _faulty(self, times: np.ndarray) -> np.ndarray:
        """(S, N) 1 for every robot with an actuator or measurement fault acting at each of ``times``."""
        mask = np.zeros((len(times), self.count))
        for fault in (*self.actuator_faults, *self.measurement_faults):
            steps = acting(fault, times)
            if steps is not None:
                mask[steps, fault.robot - 1] = 1.0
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

    def flush_telemetry_if_due(self, wall: float) -> None:
        if len(self._telemetry) >= TELEMETRY_EVERY:
            self.flush_telemetry(wall)

    def flush_telemetry(self, wall: float) -> None:
        rows = self._telemetry
        if not rows:
            return
        self._telemetry = PlantRows()
        batch = msg.PlantTelemetry(
            self._header(float(rows.time[-1][-1]), wall),
            time=np.concatenate(rows.time),
            points=np.concatenate(rows.points),
            heading=np.concatenate(rows.heading),
            command=np.concatenate(rows.command),
            faulty=np.concatenate(rows.faulty),
        )
        self.telemetry_sink(batch)

    def _publish_telemetry(self, batch: msg.PlantTelemetry) -> None:
        self.bus.publish(self.keys.plant_telemetry, msg.encode(batch))

    def finish(self, wall: float, loop: LoopTiming | None = None) -> PlantStats:
        self.flush_telemetry(wall)
        stats = PlantStats(steps=self.steps, dropped=self.drops.summary(), events=list(self.events), loop=loop)
        self.bus.publish(self.keys.plant_stats, msg.encode(msg.PlantFinal(self._header(0.0, wall), stats)))
        return stats
