"""The scenario's ROS 2 settings: the adapter (``ros2:``) and a real team instead of the plant
(``plant: {kind: ros2, team: ...}``); docs/ros2.md.

    ros2: {enabled: true, domain: 0, namespace: /zenfdi}
    plant:
      kind: ros2
      model: unicycle
      team: {pose: /robot{i}/pose, pose_type: PoseStamped, cmd_vel: /robot{i}/cmd_vel}

Topic names are templates in which ``{i}`` is the robot number; ``team.robots`` overrides them per robot.
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import Field

from zenfdi.errors import ScenarioError
from zenfdi.scenario.base import MAX_DELAY, MAX_PLANT_RATE, Strict

NAME_PART = r"[A-Za-z_][A-Za-z0-9_]*"  # one token of a ROS 2 name
_FULLY_QUALIFIED = re.compile(rf"^(/{NAME_PART})+$")


def check_topic(name: str, what: str = "topic") -> str:
    """A fully qualified ROS 2 name: ``/`` then tokens of letters, digits and ``_`` (not starting with a
    digit) separated by single ``/``, no trailing ``/``."""
    if not _FULLY_QUALIFIED.match(name):
        raise ScenarioError(
            f"{what}: expected a fully qualified ROS 2 name such as /robot1/pose (tokens of letters, digits and '_', "
            f"not starting with a digit) but found {name!r}"
        )
    return name


def check_namespace(namespace: str) -> str:
    """``/`` (the root) or a fully qualified name."""
    return namespace if namespace == "/" else check_topic(namespace, "namespace")


class Ros2Robot(Strict):
    """One robot's own topics, where the templates of :class:`Ros2Team` do not fit it."""

    pose: str | None = None
    cmd_vel: str | None = None


class Ros2Team(Strict):
    """A team of ROS 2 robots: where each publishes its pose and reads its velocity command."""

    pose: str = "/robot{i}/pose"
    pose_type: Literal["PoseStamped", "Odometry"] = "PoseStamped"
    cmd_vel: str = "/robot{i}/cmd_vel"
    robots: dict[int, Ros2Robot] = {}
    # which time a pose is of: "header", its header stamp (the robots' clocks must be the run's, e.g. NTP);
    # "publish", the source timestamp of its rmw_zenoh attachment; "receipt", when the adapter got it
    # (robots on simulated time)
    stamp: Literal["header", "publish", "receipt"] = "header"
    pose_rate: float = Field(default=50.0, gt=0.0, le=MAX_PLANT_RATE)  # Hz the robots publish their poses at
    pose_latency: float = Field(default=0.02, ge=0.0, le=MAX_DELAY)  # s, bound on a pose's way to its agent
    command_rate: float = Field(default=50.0, gt=0.0, le=MAX_PLANT_RATE)  # Hz cmd_vel is sent at
    frame: str = "map"  # the frame the poses are in (and the estimates are published in)


class Ros2(Strict):
    """The adapter (``zenfdi ros2``): ``enabled`` launches it with ``zenfdi run`` (a ``ros2`` plant
    implies it); what the team knows is published under ``namespace`` unless ``publish`` is off."""

    enabled: bool = False
    domain: int = Field(default=0, ge=0, le=232)  # ROS_DOMAIN_ID
    namespace: str = "/zenfdi"
    node: str = Field(default="adapter", pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")
    publish: bool = True
    # the ROS 2 side's router (rmw_zenohd), e.g. [tcp/127.0.0.1:7447]: the adapter opens a second session,
    # a client of it; empty: the ROS 2 nodes share the run's router
    connect: list[str] = []


def robot_topics(team: Ros2Team, count: int) -> list[tuple[str, str]]:
    """(pose topic, cmd_vel topic) of robots 1..count, checked as fully qualified ROS 2 names."""

    def checked(name: str, what: str) -> str:
        try:
            return check_topic(name, what)
        except ScenarioError as exc:  # a ValueError, for pydantic to say where
            raise ValueError(str(exc)) from None

    for robot in team.robots:
        if not 1 <= robot <= count:
            raise ValueError(f"plant.team.robots: expected robot numbers 1..{count} but found {robot}")
    out = []
    for i in range(1, count + 1):
        own = team.robots.get(i, Ros2Robot())
        pose = own.pose or team.pose.replace("{i}", str(i))
        cmd_vel = own.cmd_vel or team.cmd_vel.replace("{i}", str(i))
        out.append((checked(pose, f"robot {i}'s pose topic"), checked(cmd_vel, f"robot {i}'s cmd_vel topic")))
    return out


def check_ros2(ros2: Ros2) -> None:
    try:
        check_namespace(ros2.namespace)
    except ScenarioError as exc:
        raise ValueError(f"ros2.{exc}") from None
