"""The ROS 2 side of the adapter's access, from the scenario's topic map: the data keys of its
publishers and subscriptions and the key expressions of its liveliness tokens, whatever its session id
and entity ids (``zenfdi.access`` makes the adapter's grants of them; docs/ros2.md, "Security")."""

from __future__ import annotations

from dataclasses import dataclass

from zenfdi.ros2.graph import ADMIN_SPACE, Kind, mangle
from zenfdi.ros2.messages import DIAGNOSTIC_ARRAY, POSE_ARRAY, POSE_TYPES, TWIST
from zenfdi.ros2.topics import data_key, dds_type_name, out_topics, type_hash
from zenfdi.scenario import Scenario
from zenfdi.scenario.ros2 import robot_topics


def ros_endpoints(scenario: Scenario) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """(topic, type) of the adapter's publishers and of its subscriptions."""
    publishes: list[tuple[str, str]] = []
    subscribes: list[tuple[str, str]] = []
    count = scenario.robots.count
    if scenario.plant.kind == "ros2":
        pose_type = POSE_TYPES[scenario.plant.team.pose_type]
        for pose, cmd_vel in robot_topics(scenario.plant.team, count):
            publishes.append((cmd_vel, TWIST))
            subscribes.append((pose, pose_type))
    if scenario.ros2.publish:
        for i in range(1, count + 1):
            topics = out_topics(scenario.ros2.namespace, i)
            publishes += [(topics["estimate"], POSE_ARRAY), (topics["diagnostics"], DIAGNOSTIC_ARRAY)]
            publishes.append((topics["alarms"], DIAGNOSTIC_ARRAY))
    return publishes, subscribes


def endpoint_token_expr(scenario: Scenario, kind: Kind, topic: str | None = None, type_name: str | None = None) -> str:
    """The key expression of the adapter's token of one entity, whatever its session id and entity ids."""
    ros2 = scenario.ros2
    head = f"{ADMIN_SPACE}/{ros2.domain}/*/*/*/{kind.value}/%/{mangle(ros2.namespace)}/{ros2.node}"
    if topic is None or type_name is None:
        return head
    return f"{head}/{mangle(topic)}/{dds_type_name(type_name)}/{type_hash(type_name)}/*"


@dataclass(frozen=True)
class RosKeys:
    """What the adapter does on the ROS 2 side, as key expressions."""

    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()


def ros_keys(scenario: Scenario) -> RosKeys:
    """The adapter's ROS 2 keys when the ROS 2 side shares the run's router; none when it is on the
    robots' own router (``ros2.connect``): then nothing of it crosses the run's."""
    if scenario.ros2.connect:
        return RosKeys()
    domain = scenario.ros2.domain
    publishes, subscribes = ros_endpoints(scenario)
    tokens = [endpoint_token_expr(scenario, Kind.NODE)]
    tokens += [endpoint_token_expr(scenario, Kind.PUBLISHER, t, n) for t, n in publishes]
    tokens += [endpoint_token_expr(scenario, Kind.SUBSCRIPTION, t, n) for t, n in subscribes]
    return RosKeys(
        publishes=tuple(data_key(domain, t, n) for t, n in publishes),
        subscribes=tuple(data_key(domain, t, n) for t, n in subscribes),
        tokens=tuple(tokens),
    )
