"""ROS 2 names as rmw_zenoh puts them on Zenoh: topic names, DDS type names, RIHS01 type hashes and
the data key of a topic.

A publisher of topic ``/chatter`` with type ``std_msgs/msg/String`` in domain 0 puts its samples on
``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c74...`` (rmw_zenoh's ``TopicInfo``: the
domain, the topic without its leading and trailing slash, the DDS type name, the type hash), and a
subscription declares exactly that key: a wrong hash is a different topic.
"""

from __future__ import annotations

import re
from functools import cache

from zenfdi.errors import ScenarioError
from zenfdi.scenario.ros2 import NAME_PART, check_namespace, check_topic

__all__ = ["check_namespace", "check_topic", "data_key", "dds_type_name", "join", "out_topics", "type_hash"]

MAX_DOMAIN = 232  # ROS_DOMAIN_ID: 0..232 (what rmw implementations accept)
_TYPE = re.compile(rf"^({NAME_PART})/(msg|srv|action)/([A-Z][A-Za-z0-9]*)$")


def join(namespace: str, relative: str) -> str:
    """``namespace`` + ``/`` + ``relative`` (a relative name of one or more tokens)."""
    base = "" if namespace == "/" else namespace
    return check_topic(f"{base}/{relative}")


def check_domain(domain: int) -> int:
    if not 0 <= domain <= MAX_DOMAIN:
        raise ScenarioError(f"ROS domain id: expected 0..{MAX_DOMAIN} but found {domain}")
    return domain


def dds_type_name(type_name: str) -> str:
    """``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``, the name rosidl's
    typesupport gives the type (and rmw_zenoh puts in keys and tokens)."""
    match = _TYPE.match(type_name)
    if not match:
        raise ScenarioError(f"ROS type: expected package/msg/Name but found {type_name!r}")
    package, kind, name = match.groups()
    return f"{package}::{kind}::dds_::{name}_"


@cache
def type_hash(type_name: str) -> str:
    """The type's RIHS01 hash (REP 2016) for the pinned distribution, as rosidl stringifies it:
    ``RIHS01_`` and 64 lowercase hex digits; computed by rosbags from the distribution's definitions."""
    from zenfdi.ros2.messages import store

    try:
        return str(store().hash_rihs01(type_name))
    except KeyError:
        raise ScenarioError(f"ROS type: expected a message type of ROS 2 Jazzy but found {type_name!r}") from None


def data_key(domain: int, topic: str, type_name: str) -> str:
    """The Zenoh key of a topic's samples: ``<domain>/<topic>/<DDS type name>/<type hash>``."""
    return f"{check_domain(domain)}/{check_topic(topic).strip('/')}/{dds_type_name(type_name)}/{type_hash(type_name)}"


def out_topics(namespace: str, robot: int) -> dict[str, str]:
    """zenfdi's own topics of robot ``robot`` under ``namespace``: ``estimate``, ``diagnostics`` and
    ``alarms`` (``<namespace>/robot_<i>/...``), fully qualified."""
    return {what: join(namespace, f"robot_{robot}/{what}") for what in ("estimate", "diagnostics", "alarms")}
