"""The adapter's team and outlet on the memory bus: a measurement fault acts on the incoming pose, an
actuator fault on the outgoing command, through the plant's own low-level controller; ``applied`` is
the integral of what was sent; junk is counted, never fatal; the outlet's diagnostics follow the alarms."""

from __future__ import annotations

import math
import threading
import time
from collections import defaultdict

import numpy as np
import pytest

from tests.conftest import CONFIGS
from tests.support.acl_model import matching_rule, needs
from tests.support.threads import Role, ThreadLauncher
from tests.unit.zenfdi.test_access import AuditedBus, user_of
from zenfdi.access import ORCHESTRATOR, ROS2, Mesh, router_access
from zenfdi.bus.memory import MemoryBus
from zenfdi.orchestrator.run.orchestrator import Orchestrator
from zenfdi.placement import initial_positions
from zenfdi.plant.dynamics import PlantState, unicycle_step
from zenfdi.ros2 import attachment
from zenfdi.ros2.adapter.outlet import Outlet
from zenfdi.ros2.adapter.process import run_adapter
from zenfdi.ros2.adapter.ros import RosNode
from zenfdi.ros2.adapter.team import TELEMETRY_EVERY, Applied, TeamNode, encode_pose
from zenfdi.ros2.graph import parse_token
from zenfdi.ros2.messages import (
    DIAGNOSTIC_ARRAY,
    ERROR,
    OK,
    POSE_ARRAY,
    WARN,
    StampedPose,
    decode_diagnostics,
    decode_twist,
    encode_odometry,
    encode_pose_stamped,
)
from zenfdi.ros2.topics import data_key, out_topics
from zenfdi.scenario import load_scenario, scenario_from_dict
from zenfdi.shell import StopFlag
from zenfdi.stats import DropCounter
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys

START = 1_000.0  # wall s of t = 0


def scenario_with(**changes):
    data = load_scenario(CONFIGS / "paper-experiment-ros2.yaml").model_dump(mode="json")
    data.update(changes)
    return scenario_from_dict(data)


class Rig:
    """A team node on a memory bus, with what it publishes on either side collected."""

    def __init__(self, scenario) -> None:
        self.bus, self.keys = MemoryBus(), Keys("unit")
        self.scenario, self.drops = scenario, DropCounter()
        self.ros = RosNode(self.bus, 0, "/zenfdi", "adapter")
        self.team = TeamNode(self.bus, self.ros, scenario, self.keys, self.drops)
        self.poses = {i: self.bus.subscribe(self.keys.pose(i)) for i in range(1, scenario.robots.count + 1)}
        self.twists: dict[int, list[tuple[bytes | None, bytes]]] = {}
        for i in range(1, scenario.robots.count + 1):
            key = data_key(0, f"/robot{i}/cmd_vel", "geometry_msgs/msg/Twist")
            self.bus.listen(key, lambda _k, p, a, _r, i=i: self.twists.setdefault(i, []).append((a, p)))

    def send_pose(self, robot: int, x: float, y: float, yaw: float, stamp: float) -> None:
        key = data_key(0, f"/robot{robot}/pose", "geometry_msgs/msg/PoseStamped")
        payload = encode_pose_stamped(StampedPose(round(stamp * 1e9), "map", x, y, yaw))
        self.bus.publish_attached(key, payload, attachment.encode(1, round(stamp * 1e9), bytes(16)))

    def command(self, robot: int, seq: int, u) -> None:
        command = msg.Command(Header(robot, seq, 0.0, 0.0), np.asarray(u, float))
        self.bus.publish(self.keys.cmd(robot), msg.encode(command))

    def last_pose(self, robot: int) -> msg.Pose:
        samples = self.poses[robot].drain()
        return msg.decode(msg.Pose, samples[-1][1], msg.Expect.process(self.scenario.robots.count))


def started(rig: Rig) -> Rig:
    for i in range(1, rig.scenario.robots.count + 1):
        rig.send_pose(i, float(i), 0.0, 0.0, START - 1.0)
    assert rig.team.all_heard()
    rig.team.publish_initial_poses(START - 0.5)
    rig.team.start(START)
    return rig


def test_a_measurement_fault_acts_on_the_incoming_pose_from_its_start_time():
    bias = {"robot": 1, "kind": "pose_bias", "vector": [0.5, -0.25], "start": 2.0}
    rig = started(Rig(scenario_with(faults=[bias])))
    offset = rig.scenario.plant.offset
    rig.send_pose(1, 1.0, 2.0, math.pi / 2, START + 1.0)
    before = rig.last_pose(1)
    assert before.header.t == pytest.approx(1.0)
    assert np.allclose(before.x, [1.0, 2.0 + offset])  # the near-identity point ahead of the axle
    rig.send_pose(1, 1.0, 2.0, math.pi / 2, START + 2.5)
    assert np.allclose(rig.last_pose(1).x, [1.5, 1.75 + offset])
    rig.send_pose(1, 1.0, 2.0, math.pi / 2, START + 2.4)  # older than the one sent: not forwarded
    assert rig.poses[1].drain() == []


def test_the_handshake_sends_the_pose_of_t_0_and_the_agents_keep_it():
    rig = started(Rig(scenario_with(faults=[])))
    first = rig.last_pose(2)
    assert (first.header.seq, first.header.t) == (1, 0.0) and np.allclose(first.applied, 0.0)
    rig.send_pose(2, 2.0, 0.0, 0.0, START + 0.02)
    assert rig.last_pose(2).header.seq == 2


def test_an_actuator_fault_acts_on_the_outgoing_command_through_the_plants_low_level_controller():
    stop = {"robot": 2, "kind": "stop", "start": 1.0}
    rig = started(Rig(scenario_with(faults=[stop])))
    u = np.array([0.1, 0.05])
    for robot in (1, 2):
        rig.command(robot, 1, u)
    rig.team.step(START + 0.5)
    period, offset = rig.team.period, rig.scenario.plant.offset
    vx, _, wz = decode_twist(rig.twists[1][-1][1])
    # a unicycle holding (v, w) for one command period moves its near-identity point by u * period
    state = unicycle_step(PlantState(np.array([[1.0 + offset, 0.0]]), np.zeros(1)), u[None], offset, period)
    held = PlantState(np.array([[1.0 + offset, 0.0]]), np.zeros(1))
    th = wz * period
    centre = np.array([1.0, 0.0]) + vx / wz * np.array([math.sin(th), 1.0 - math.cos(th)])
    point = centre + offset * np.array([math.cos(th), math.sin(th)])
    assert np.allclose(point, held.points[0] + u * period) and np.allclose(point, state.points[0])
    assert decode_twist(rig.twists[2][-1][1]) != (0.0, 0.0, 0.0)  # the fault is not on yet
    for robot in (1, 2):
        rig.command(robot, 2, u)  # within the command timeout
    rig.team.step(START + 1.5)
    assert decode_twist(rig.twists[2][-1][1]) == (0.0, 0.0, 0.0)
    assert decode_twist(rig.twists[1][-1][1]) != (0.0, 0.0, 0.0)
    # applied is the nominal command's integral whatever the fault: y = x - applied shows the fault
    rig.send_pose(2, 2.0, 0.0, 0.0, START + 2.0)
    assert np.allclose(rig.last_pose(2).applied, u * 1.5)
    sequences = [attachment.decode(a).sequence for a, _ in rig.twists[2]]
    assert sequences == list(range(1, len(sequences) + 1))


def test_the_plant_telemetry_holds_each_command_periods_points_heading_commands_and_faults():
    stop = {"robot": 2, "kind": "stop", "start": 1.0}
    rig = started(Rig(scenario_with(faults=[stop])))
    telemetry = rig.bus.subscribe(rig.keys.plant_telemetry)
    count, offset = rig.scenario.robots.count, rig.scenario.plant.offset
    rig.send_pose(3, 1.0, 2.0, math.pi / 2, START + 0.2)
    walls = [START + 0.5 + 0.1 * k for k in range(TELEMETRY_EVERY)]
    for k, wall in enumerate(walls):
        for robot in range(1, count + 1):
            rig.command(robot, k + 1, [0.01 * robot, -0.02 * k])
        rig.team.step(wall)
    [(_, payload, _)] = telemetry.drain()
    batch = msg.decode(msg.PlantTelemetry, payload, msg.Expect.process(count))
    assert np.allclose(batch.time, np.array(walls) - START)
    assert np.allclose(batch.points[:, 2], [1.0, 2.0 + offset]) and np.allclose(batch.heading[:, 2], math.pi / 2)
    assert np.allclose(batch.points[:, 0], [1.0 + offset, 0.0]) and np.allclose(batch.heading[:, 0], 0.0)
    expected = np.array([[[0.01 * robot, -0.02 * k] for robot in range(1, count + 1)] for k in range(len(walls))])
    assert np.allclose(batch.command, expected)  # the nominal commands, the fault acts on the Twist only
    assert np.array_equal(batch.faulty[:, 1], (batch.time >= 1.0).astype(float))
    assert not batch.faulty[:, [0, 2, 3, 4]].any()


def test_commands_stop_after_the_timeout_and_the_robots_are_halted_at_the_end():
    rig = started(Rig(scenario_with(faults=[])))
    rig.command(1, 1, [0.2, 0.0])
    rig.team.step(START + 0.1)
    assert decode_twist(rig.twists[1][-1][1])[0] > 0.0
    rig.team.step(START + 0.1 + rig.scenario.plant.command_timeout + 0.05)
    assert decode_twist(rig.twists[1][-1][1]) == (0.0, 0.0, 0.0)
    assert [e.what for e in rig.team.events if e.robot == 1] == ["command_timeout"]
    rig.command(1, 2, [0.2, 0.0])
    rig.team.halt()
    assert all(decode_twist(twists[-1][1]) == (0.0, 0.0, 0.0) for twists in rig.twists.values())


def test_applied_is_the_integral_of_the_held_commands_at_any_past_time():
    applied = Applied()
    applied.hold(1.0, (1.0, 0.0))
    applied.hold(3.0, (0.0, 2.0))
    assert np.allclose(applied.at(-1.0), 0.0) and np.allclose(applied.at(0.5), 0.0)
    assert np.allclose(applied.at(2.0), [1.0, 0.0]) and np.allclose(applied.at(4.0), [2.0, 2.0])


@pytest.mark.parametrize(
    ("seq", "t", "point", "applied"),
    [
        (1, 0.0, (0.0, 0.0), (0.0, 0.0)),
        (2, 0.02, (1.5, -2.25), (0.1, 1e-9)),
        (2**40, 1e4, (-1e300, 5e-324), (7.0, -0.0)),
    ],
)
def test_the_adapters_pose_bytes_are_the_wire_codecs(seq, t, point, applied):
    header = Header(msg.PROCESS, seq, t, START + t)
    expected = msg.encode(msg.Pose(header, np.array(point), np.array(applied)))
    assert encode_pose(header, point, applied) == expected
    back = msg.decode(msg.Pose, expected, msg.Expect.process(5))
    assert back.header == header and back.x.tolist() == list(point) and back.applied.tolist() == list(applied)


def test_junk_on_a_pose_topic_is_counted_and_harmless():
    rig = started(Rig(scenario_with(faults=[])))
    key = data_key(0, "/robot3/pose", "geometry_msgs/msg/PoseStamped")
    for junk in (b"", b"\x00\x01\x00\x00\x01", b"\xff" * 90):
        rig.bus.publish_attached(key, junk, b"")
    assert rig.drops.counts["ros2_pose"] == 3
    rig.send_pose(3, 3.0, 0.0, 0.0, START + 0.1)
    assert rig.last_pose(3).header.t == pytest.approx(0.1)


def test_the_tokens_name_the_node_and_its_endpoints():
    rig = Rig(scenario_with(faults=[]))
    tokens = [parse_token(t) for t in rig.bus._alive]
    kinds = sorted(t.kind.value for t in tokens)
    count = rig.scenario.robots.count
    assert kinds == ["MP"] * count + ["MS"] * count + ["NN"]
    assert len({(t.nid, t.id) for t in tokens}) == len(tokens)
    rig.ros.close()
    assert not rig.bus._alive


def test_the_outlet_publishes_estimates_and_a_diagnostic_per_monitored_robot():
    scenario = scenario_with(faults=[])
    bus, keys, count = MemoryBus(), Keys("unit"), scenario.robots.count
    ros = RosNode(bus, 0, "/zenfdi", "adapter")
    outlet = Outlet(bus, ros, scenario, keys, DropCounter(), start_wall=START)
    heard: dict[str, list[bytes]] = {}
    bus.listen("0/zenfdi/**", lambda k, p, _a, _r: heard.setdefault(k.split("/")[3], []).append(p))
    residual = np.zeros((1, count))
    residual[0, 2] = 0.4  # above the threshold on robot 3, no alarm yet: WARN
    threshold = np.full((1, count), 0.3)
    batch = msg.AgentTelemetry(Header(1, 1, 2.0, 0.0), np.array([2.0]), residual, threshold, np.zeros((1, count, 2)))
    bus.publish(keys.telemetry(1), msg.encode(batch))
    outlet.drain()
    _, statuses = decode_diagnostics(heard["diagnostics"][-1])
    assert [s.level for s in statuses] == [OK, OK, WARN, OK, OK]
    change = msg.AlarmChange(Header(1, 2, 2.1, 0.0), target=3, raised=True, residual=0.45, threshold=0.3)
    bus.publish(keys.alarm(1), msg.encode(change))
    bus.publish(keys.telemetry(1), msg.encode(batch))
    outlet.drain()
    stamp, [alarm] = decode_diagnostics(heard["alarms"][-1])
    assert alarm.level == ERROR and alarm.hardware_id == "robot_3" and stamp == round((START + 2.1) * 1e9)
    _, statuses = decode_diagnostics(heard["diagnostics"][-1])
    assert statuses[2].level == ERROR and dict(statuses[2].values)["residual"] == "0.4"


# --- grants: the adapter's rules let through exactly what it does ------------------------------------


class AuditedAdapterBus(AuditedBus):
    """tests/test_access.py's audited view, with what only the adapter uses."""

    def publish_attached(self, key: str, payload: bytes, attached: bytes) -> None:
        self._note("publish", key)
        self.inner.publish_attached(key, payload, attached)

    def listen(self, key_expr: str, handler):
        self._note("subscribe", key_expr)
        return self.inner.listen(key_expr, handler)

    def session_id(self) -> str:
        return self.inner.session_id()


class AdapterLauncher(ThreadLauncher):
    """The agents as threads, and the adapter in the plant's place."""

    def launch(self, run_id: str, robots: int) -> dict[str, int]:
        self.skip = ("plant",)
        started = super().launch(run_id, robots)
        keys, stop = Keys(run_id), StopFlag()
        body = lambda flag: run_adapter(self.bus_for(ROS2), keys, flag, self.wait)  # noqa: E731
        role = Role(ROS2, stop, threading.Thread(target=self._run, args=(ROS2, body), daemon=True))
        self.roles[ROS2] = role
        role.thread.start()
        return {**started, ROS2: 0}


def static_team(bus: MemoryBus, scenario, log, stop: threading.Event) -> threading.Thread:
    """Robots standing still at the placement, publishing their PoseStamped at 50 Hz on the memory bus."""
    points = initial_positions(scenario.robots, scenario.seed) - np.array([scenario.plant.offset, 0.0])
    for i in range(1, scenario.robots.count + 1):
        log["ros-team"].add(("subscribe", data_key(0, f"/robot{i}/cmd_vel", "geometry_msgs/msg/Twist")))
        log["ros-team"].add(("publish", data_key(0, f"/robot{i}/pose", "geometry_msgs/msg/PoseStamped")))

    def run() -> None:
        while not stop.wait(0.02):
            for i, (x, y) in enumerate(points, start=1):
                stamp = time.time_ns()
                payload = encode_pose_stamped(StampedPose(stamp, "map", float(x), float(y), 0.0))
                key = data_key(0, f"/robot{i}/pose", "geometry_msgs/msg/PoseStamped")
                bus.publish_attached(key, payload, attachment.encode(1, stamp, bytes(16)))

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


@pytest.mark.timeout(60)
def test_the_adapters_grants_let_through_all_it_does_and_nothing_more(tmp_path):
    log: dict[str, set[tuple[str, str]]] = defaultdict(set)
    bus = MemoryBus(clock=time.time)
    scenario = scenario_with(
        duration=2.0,
        faults=[],
        robots={
            **load_scenario(CONFIGS / "paper-experiment-ros2.yaml").robots.model_dump(mode="json"),
            "placement": {"kind": "uniform_box", "center": [1.5, 2.0], "size": [0.1, 0.1]},
        },
    )
    keys = Keys("audit")
    stop = threading.Event()
    team = static_team(bus, scenario, log, stop)
    launcher = AdapterLauncher(bus, bus_for=lambda role: AuditedAdapterBus(bus, user_of(role), log))
    orchestrator = Orchestrator(
        scenario,
        tmp_path,
        AuditedAdapterBus(bus, ORCHESTRATOR, log),
        launcher,
        keys.run,
        StopFlag(),
        wait=10.0,
        figures=False,
    )
    try:
        summary = orchestrator.run()
    finally:
        stop.set()
        team.join(timeout=5)
    # robots that stand still whatever they are told are faulty robots: alarms are the right answer here
    assert summary.interrupted is None and ("publish", keys.pose(1)) in log[ROS2]
    for i in range(1, scenario.robots.count + 1):  # what ros2 topic echo would declare
        for topic, kind in zip(
            out_topics("/zenfdi", i).values(), (POSE_ARRAY, DIAGNOSTIC_ARRAY, DIAGNOSTIC_ARRAY), strict=True
        ):
            log["ros-team"].add(("subscribe", data_key(0, topic, kind)))
    acl = router_access(scenario, keys, Mesh(), "main")
    used = set()
    for user, operations in log.items():
        for op, key in sorted(operations):
            for check in needs(log, user, op, key):
                if check.user == "ros-team":
                    continue  # the ROS 2 nodes' own side: docs/ros2.md says what to allow them
                rule = matching_rule(acl, check)
                assert rule is not None, f"{user} {op} {key}: the router would deny {check}"
                used.add(rule)
    own = [rule for rule in acl["rules"] if rule["id"].startswith(f"{ROS2}:")]
    unused = {(rule["id"], expr) for rule in own for expr in rule["key_exprs"] if (rule["id"], expr) not in used}
    assert not unused, f"rules the adapter never needs: {sorted(unused)}"


@pytest.mark.parametrize("stamp", ["header", "publish", "receipt"])
def test_a_pose_is_of_the_time_the_scenario_says(stamp):
    data = load_scenario(CONFIGS / "paper-experiment-ros2.yaml").model_dump(mode="json")
    data["faults"] = []
    data["plant"]["team"].update(stamp=stamp, pose_type="Odometry")
    rig = Rig(scenario_from_dict(data))
    for i in range(1, rig.scenario.robots.count + 1):
        key = data_key(0, f"/robot{i}/pose", "nav_msgs/msg/Odometry")
        payload = encode_odometry(StampedPose(round((START - 1.0) * 1e9), "odom", float(i), 0.0, 0.0))
        rig.bus.publish_attached(key, payload, attachment.encode(1, round((START - 1.0) * 1e9), bytes(16)))
    rig.team.publish_initial_poses(START - 0.5)
    rig.team.start(START)
    rig.bus._clock = lambda: START + 0.75  # the receipt time of what follows
    key = data_key(0, "/robot1/pose", "nav_msgs/msg/Odometry")
    payload = encode_odometry(StampedPose(round((START + 0.25) * 1e9), "odom", 1.0, 0.0, 0.0))
    rig.bus.publish_attached(key, payload, attachment.encode(2, round((START + 0.5) * 1e9), bytes(16)))
    expected = {"header": 0.25, "publish": 0.5, "receipt": 0.75}[stamp]
    assert rig.last_pose(1).header.t == pytest.approx(expected)
