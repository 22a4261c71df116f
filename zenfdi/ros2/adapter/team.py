"""In: a real team instead of the plant (``plant: {kind: ros2}``).

Each robot's pose comes in as ``geometry_msgs/msg/PoseStamped`` or ``nav_msgs/msg/Odometry`` and
goes to its agent as the plant's ``robot/<i>/pose`` at once, in the thread that received it: the
measured point (the pose itself for a single integrator, the near-identity point ``c + l [cos th,
sin th]`` ahead of the axle for a unicycle), with the measurement faults acting then applied
(:func:`zenfdi.plant.measurement.measure`, no noise added: the robot's own is real), stamped with the
pose's source time (``plant.team.stamp``) as run time, which is what the agents' pose age is counted
from. ``applied``, the integral of the commands the robot was sent, is evaluated at that time.

Each robot's command (the agents' ``robot/<i>/cmd``, held newest by sequence number, stopped after
``plant.command_timeout`` s without one) goes out as ``geometry_msgs/msg/Twist`` at
``plant.team.command_rate``: the actuator faults acting then applied to it
(:func:`zenfdi.plant.dynamics.faulty_input`), then the plant's low-level controller
(:func:`zenfdi.plant.dynamics.unicycle_arc_of` over one command period, from the robot's latest heading)
for a unicycle, the velocity itself (linear x, y) for a single integrator.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections import deque
from functools import partial

import numpy as np

from zenfdi.bus import Bus
from zenfdi.errors import RunError, WireError
from zenfdi.plant.dynamics import acting, faulty_input, unicycle_arc_of
from zenfdi.plant.measurement import measure
from zenfdi.ros2 import attachment
from zenfdi.ros2.adapter.ros import RosNode, RosPublisher
from zenfdi.ros2.messages import POSE_TYPES, TWIST, decode_pose, encode_twist
from zenfdi.scenario import Fault, LinkSettings, Scenario
from zenfdi.scenario.faults import ACTUATOR_FAULT_TYPES, MEASUREMENT_FAULT_TYPES, ActuatorFault, MeasurementFault
from zenfdi.scenario.ros2 import robot_topics
from zenfdi.shell import StopFlag, handshake_every
from zenfdi.stats import DropCounter, LoopTiming, PlantEventRecord, PlantStats, Quantiles
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header, pack
from zenfdi.wire.keys import Keys

TELEMETRY_EVERY = 20  # command periods per plant telemetry batch
SEGMENTS_HELD = 256  # command changes kept per robot to evaluate ``applied`` at a past pose time


Pair = tuple[float, float]


class Applied:
    """The integral of one robot's nominal command since t = 0, piecewise linear: (t, integral, u) at
    each change (plain floats: it is evaluated for every pose)."""

    def __init__(self) -> None:
        self.segments: deque[tuple[float, Pair, Pair]] = deque(maxlen=SEGMENTS_HELD)
        self.segments.append((0.0, (0.0, 0.0), (0.0, 0.0)))

    def hold(self, t: float, u: Pair) -> None:
        """From run time t on, ``u`` (m/s, x and y) is held."""
        start, (ix, iy), held = self.segments[-1]
        if held == u:
            return
        dt = max(0.0, t - start)
        self.segments.append((t, (ix + held[0] * dt, iy + held[1] * dt), u))

    def at(self, t: float) -> Pair:
        """m at run time t (0 before t = 0)."""
        for start, (ix, iy), (ux, uy) in reversed(self.segments):
            if start <= t:
                return ix + ux * (t - start), iy + uy * (t - start)
        return 0.0, 0.0


_XY = struct.Struct("<2d")


def encode_pose(header: Header, point: Pair, applied: Pair) -> bytes:
    """``msg.encode(msg.Pose(header, np.array(point), np.array(applied)))``, byte for byte
    (tests/unit/zenfdi/ros2/adapter/test_ros2_adapter.py), without numpy: one is made for every pose, and
    numpy's first calls after a wait cost tens of microseconds (docs/performance.md)."""
    return pack(msg.Pose.KIND, header, {"x": _XY.pack(*point), "a": _XY.pack(*applied)})


class TeamNode:
    """The real team's side of the adapter: the plant's role on the run's bus, ROS 2 topics on the other."""

    def __init__(self, bus: Bus, ros: RosNode, scenario: Scenario, keys: Keys, drops: DropCounter) -> None:
        self.bus, self.keys, self.drops = bus, keys, drops
        self.scenario = scenario
        team = scenario.plant.team
        self.count = count = scenario.robots.count
        self.unicycle = scenario.plant.model == "unicycle"
        self.offset = scenario.plant.offset
        self.period = 1.0 / team.command_rate
        self.stamp = team.stamp
        self.pose_type = POSE_TYPES[team.pose_type]
        self._lock = threading.Lock()
        # per robot, as lists (a pose's path touches single entries, which numpy makes slow)
        self.points = [[math.nan, math.nan] for _ in range(count)]  # m, latest measured point (no fault)
        self.heading = [0.0] * count
        self.heard = [False] * count
        self.last_pose_t = [-math.inf] * count
        self.pose_seq = [0] * count
        self.commands = [(0.0, 0.0)] * count  # m/s, each robot's held command (u_x, u_y)
        self._command_seq = [-1] * count
        self._last_command_t = [0.0] * count
        self.timed_out = [False] * count
        self.applied = [Applied() for _ in range(count)]
        self.actuator_faults: list[ActuatorFault] = [f for f in scenario.faults if isinstance(f, ACTUATOR_FAULT_TYPES)]
        self.measurement_faults: list[MeasurementFault] = [
            f for f in scenario.faults if isinstance(f, MEASUREMENT_FAULT_TYPES)
        ]
        self._frozen: dict[int, np.ndarray] = {}
        self.start_wall: float | None = None
        self._initial: list[bytes] | None = None
        self._last_handshake = -math.inf
        self._handshake_every = handshake_every(count)
        self.events: list[PlantEventRecord] = []
        self.steps = 0
        self.forwarded = 0
        self.forward_s = Quantiles()  # s from a pose's receipt to its publication to the agent
        # per robot (row): its commands' subscription and what a command of it must be
        self._cmd_inputs = [
            (bus.subscribe(keys.cmd(i), depth=16, stamped=False), msg.Expect.robot(count, i))
            for i in range(1, count + 1)
        ]
        self._pose_keys = [keys.pose(i) for i in range(1, count + 1)]  # by row
        for key in self._pose_keys:
            bus.advertise(key)
        bus.advertise(keys.plant_telemetry)
        for key in (keys.plant_events, keys.plant_stats):
            bus.advertise(key, must_arrive=True)
        self.cmd_vel: list[RosPublisher] = []
        for i, (pose_topic, cmd_topic) in enumerate(robot_topics(team, count), start=1):
            self.cmd_vel.append(ros.publisher(cmd_topic, TWIST))
            ros.subscription(pose_topic, self.pose_type, partial(self.on_pose, i))
        # per command period until a telemetry batch: t, points, heading, commands, faulty (a 0/1 per robot)
        self._rows: list[tuple[float, list[list[float]], list[float], list[Pair], list[float]]] = []

    # --- in: poses -------------------------------------------------------------------------------

    def on_pose(self, robot: int, _key: str, payload: bytes, attached: bytes | None, received: float) -> None:
        """A pose sample of robot ``robot`` (on a bus thread): decoded, held, and after the start sent on."""
        try:
            pose = decode_pose(payload, self.pose_type)
            if self.stamp == "publish":
                if attached is None:
                    raise WireError("expected an rmw_zenoh attachment (plant.team.stamp: publish) but found none")
                source = attachment.decode(attached).timestamp_ns * 1e-9
            else:
                source = pose.stamp_ns * 1e-9 if self.stamp == "header" else received
        except WireError as exc:
            self.drops.drop("ros2_pose", str(exc))
            return
        row = robot - 1
        x, y = pose.x, pose.y
        if self.unicycle:
            x, y = x + self.offset * math.cos(pose.yaw), y + self.offset * math.sin(pose.yaw)
        with self._lock:
            self.points[row] = [x, y]
            self.heading[row], self.heard[row] = pose.yaw, True
            if self.start_wall is None:
                return
            t = source - self.start_wall
            if t < 0.0 or t <= self.last_pose_t[row]:
                return  # older than the handshake's pose, or than one already sent
            self.last_pose_t[row] = t
            faults = self.measurement_faults
            point: Pair = (x, y)
            if faults:
                points = np.array(self.points)
                measured, self._frozen = measure(points, np.zeros_like(points), faults, t, self._frozen)
                point = (float(measured[row, 0]), float(measured[row, 1]))
            self.pose_seq[row] += 1
            seq = self.pose_seq[row]
            applied = self.applied[row].at(t)
        self.bus.publish(self._pose_keys[row], encode_pose(Header(msg.PROCESS, seq, t, time.time()), point, applied))
        self.forwarded += 1
        self.forward_s.add(time.time() - received)

    def all_heard(self) -> bool:
        return all(self.heard)

    def wait_for_poses(self, wait: float, stop: StopFlag) -> None:
        """Block until every robot's pose has come once (the agents take their initial estimate from it)."""
        deadline = time.monotonic() + wait
        while not self.all_heard():
            if stop:
                raise RunError(f"stopped ({stop.reason}) while waiting for the robots' poses")
            if time.monotonic() >= deadline:
                missing = [i + 1 for i, heard in enumerate(self.heard) if not heard]
                raise RunError(f"expected a pose of every robot within {wait:.0f} s but none came from {missing}")
            stop.wait(0.02)

    def publish_initial_poses(self, wall: float) -> None:
        """Before the start: each robot's pose of t = 0 (its latest, measured once), repeated every
        :func:`zenfdi.shell.handshake_every` s as the same messages."""
        if self._initial is None:
            with self._lock:
                points = np.array(self.points)
                measured, self._frozen = measure(
                    points, np.zeros_like(points), self.measurement_faults, 0.0, self._frozen
                )
                self.pose_seq = [1] * self.count
            self._initial = [
                msg.encode(msg.Pose(Header(msg.PROCESS, 1, 0.0, wall), measured[row], np.zeros(2)))
                for row in range(self.count)
            ]
        elif wall - self._last_handshake < self._handshake_every:
            return
        self._last_handshake = wall
        for row, payload in enumerate(self._initial):
            self.bus.publish(self.keys.pose(row + 1), payload)

    def start(self, start_wall: float) -> None:
        with self._lock:
            self.start_wall = start_wall
            self.last_pose_t = [0.0] * self.count

    # --- out: commands ---------------------------------------------------------------------------

    def _receive_commands(self, t: float, wall: float) -> None:
        for row, (subscription, expect) in enumerate(self._cmd_inputs):
            samples = subscription.drain()
            if not samples:
                continue
            for _key, payload, _ in samples:
                try:
                    seq, ux, uy = msg.command_values(payload, expect)
                except WireError as exc:
                    self.drops.reject("cmd", exc)
                    continue
                if seq <= self._command_seq[row]:
                    continue
                self._command_seq[row], self.commands[row], self._last_command_t[row] = seq, (ux, uy), t
                if self.timed_out[row]:
                    self.timed_out[row] = False
                    self._event(t, wall, "command_resumed", row + 1)
        timeout = self.scenario.plant.command_timeout
        for row, last in enumerate(self._last_command_t):
            if t - last > timeout and not self.timed_out[row]:
                self.timed_out[row] = True
                self.commands[row] = (0.0, 0.0)
                self._event(t, wall, "command_timeout", row + 1)

    def twists(
        self, t: float, commands: list[Pair] | None = None, heading: list[float] | None = None
    ) -> list[tuple[float, float, float]]:
        """(vx, vy, wz) of every robot at run time t: the held commands (m/s, default the ones held now)
        with the actuator faults acting then, through the low-level controller from ``heading`` (rad,
        default the latest)."""
        if heading is None:
            with self._lock:
                heading = list(self.heading)
        velocity = list(self.commands if commands is None else commands)
        if self.actuator_faults:
            velocity = faulty_input(np.array(velocity), self.actuator_faults, np.array([t]))[0].tolist()
        if not self.unicycle:
            return [(vx, vy, 0.0) for vx, vy in velocity]
        offset, period = self.offset, self.period
        twists = []
        for th, (ux, uy) in zip(heading, velocity, strict=True):
            drive, turn = unicycle_arc_of(th, ux, uy, offset, period)
            twists.append((drive / period, 0.0, turn / period))
        return twists

    def step(self, wall: float) -> None:
        """One command period: receive the agents' commands, send every robot its Twist, record. Plain
        lists on the way (numpy's first call after a sleep costs tens of microseconds: docs/performance.md),
        arrays only for the low-level controller and when a telemetry batch is made."""
        start = self.start_wall or wall
        t = wall - start
        self._receive_commands(t, wall)
        held = list(self.commands)
        with self._lock:
            for applied, u in zip(self.applied, held, strict=True):
                applied.hold(t, u)
            points, heading = list(self.points), list(self.heading)  # a pose replaces its row's list whole
        for publisher, (vx, vy, wz) in zip(self.cmd_vel, self.twists(t, held, heading), strict=True):
            publisher.publish(encode_twist(vx, vy, wz), wall)
        self.steps += 1
        self._rows.append((t, points, heading, held, self._faulty(t)))
        if len(self._rows) >= TELEMETRY_EVERY:
            self.flush_telemetry(wall)

    def halt(self) -> None:
        """Every robot told to stop (zero Twist): at the end, and when the adapter goes."""
        for publisher in self.cmd_vel:
            publisher.publish(encode_twist(0.0, 0.0, 0.0))

    def _faulty(self, t: float) -> list[float]:
        mask = [0.0] * self.count
        for fault in (*self.actuator_faults, *self.measurement_faults):
            if acting(fault, np.array([t])) is not None:
                mask[fault.robot - 1] = 1.0
        return mask

    def _event(self, t: float, wall: float, what: str, robot: int) -> None:
        self.events.append(PlantEventRecord(t=t, what=what, robot=robot))
        event = msg.PlantEvent(Header(msg.PROCESS, len(self.events), t, wall), what=what, robot=robot)
        self.bus.publish(self.keys.plant_events, msg.encode(event))

    # --- runtime changes -------------------------------------------------------------------------

    def add_fault(self, fault: Fault) -> None:
        with self._lock:
            if isinstance(fault, ACTUATOR_FAULT_TYPES):
                self.actuator_faults = [*self.actuator_faults, fault]
            elif isinstance(fault, MEASUREMENT_FAULT_TYPES):
                self.measurement_faults = [*self.measurement_faults, fault]

    def end_fault(self, fault: Fault, end: float) -> None:
        with self._lock:
            self.actuator_faults = [
                f.model_copy(update={"end": end}) if f == fault else f for f in self.actuator_faults
            ]
            self.measurement_faults = [
                f.model_copy(update={"end": end}) if f == fault else f for f in self.measurement_faults
            ]

    def change_link(self, source: int, target: int, settings: LinkSettings) -> None:
        """Links are between agents: nothing for the team to do."""

    # --- end -------------------------------------------------------------------------------------

    def flush_telemetry(self, wall: float) -> None:
        rows, self._rows = self._rows, []
        if not rows:
            return
        time_, points, heading, command, faulty = (np.array(column, float) for column in zip(*rows, strict=True))
        batch = msg.PlantTelemetry(
            Header(msg.PROCESS, self.steps, float(time_[-1]), wall),
            time=time_,
            points=points,
            heading=heading,
            command=command,
            faulty=faulty,
        )
        self.bus.publish(self.keys.plant_telemetry, msg.encode(batch))

    def finish(self, wall: float, loop: LoopTiming | None = None) -> PlantStats:
        self.flush_telemetry(wall)
        stats = PlantStats(steps=self.steps, dropped=self.drops.summary(), events=list(self.events), loop=loop)
        self.bus.publish(self.keys.plant_stats, msg.encode(msg.PlantFinal(Header(msg.PROCESS, 0, 0.0, wall), stats)))
        return stats
