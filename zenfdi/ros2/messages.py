"""CDR codecs of the message types zenfdi exchanges with ROS 2, on rosbags' Jazzy type store.

A payload is what rmw_zenoh sends: the CDR encapsulation header (``00 01 00 00``, little-endian
CDR) and the message in CDR. A payload that does not decode raises :class:`WireError`.

In: ``geometry_msgs/msg/PoseStamped`` and ``nav_msgs/msg/Odometry`` (a robot's pose, stamped);
out: ``geometry_msgs/msg/Twist`` (cmd_vel), ``geometry_msgs/msg/PoseArray`` (a robot's estimate of
the team) and ``diagnostic_msgs/msg/DiagnosticArray`` (its FDI state, and alarm changes).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from zenfdi.errors import WireError

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
POSE_TYPES = {"PoseStamped": POSE_STAMPED, "Odometry": ODOMETRY}

CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header: CDR, little-endian
_TWIST_CDR = struct.Struct("<4s6d")

# diagnostic_msgs/msg/DiagnosticStatus levels
OK, WARN, ERROR, STALE = 0, 1, 2, 3


@cache
def store() -> Any:
    """rosbags' type store of ROS 2 Jazzy (message definitions, CDR, RIHS01 hashes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _types() -> Any:
    return store().types


def _stamp(ns: int) -> Any:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return _types()["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _header(ns: int, frame: str) -> Any:
    return _types()["std_msgs/msg/Header"](stamp=_stamp(ns), frame_id=frame)


def _pose(x: float, y: float, yaw: float) -> Any:
    t = _types()
    point = t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0)
    half = 0.5 * float(yaw)
    quaternion = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))
    return t["geometry_msgs/msg/Pose"](position=point, orientation=quaternion)


def _decode(payload: bytes, type_name: str) -> Any:
    try:
        return store().deserialize_cdr(payload, type_name)
    except Exception as exc:  # noqa: BLE001 - rosbags raises struct, index, value and its own errors on junk
        raise WireError(f"{type_name}: expected a CDR payload but {type(exc).__name__}: {str(exc)[:120]}") from None


def _encode(message: Any, type_name: str) -> bytes:
    return bytes(store().serialize_cdr(message, type_name))


def yaw_of(x: float, y: float, z: float, w: float) -> float:
    """The heading (rotation about z) of a quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class StampedPose:
    """A robot's planar pose: header stamp (ns since the epoch), frame, position (m) and heading (rad)."""

    stamp_ns: int
    frame: str
    x: float
    y: float
    yaw: float


def _planar(header: Any, pose: Any) -> StampedPose:
    p, q = pose.position, pose.orientation
    values = (p.x, p.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise WireError(f"pose: expected finite position and orientation but found {values}")
    stamp = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return StampedPose(stamp, header.frame_id, float(p.x), float(p.y), yaw_of(q.x, q.y, q.z, q.w))


_STAMP = struct.Struct("<iII")  # sec, nanosec, frame_id length (with its NUL)
_POSE = struct.Struct("<7d")  # position x y z, orientation x y z w


def _fast_pose_stamped(payload: bytes) -> StampedPose | None:
    """A little-endian PoseStamped read directly (it comes at the pose rate from every robot), or None
    for anything else (which rosbags then reads, or refuses): the header, the frame id, padding to 8
    bytes (CDR aligns from the end of the encapsulation header), seven doubles, nothing after."""
    if payload[:4] != CDR_LE or len(payload) < 4 + _STAMP.size:
        return None
    sec, nanosec, length = _STAMP.unpack_from(payload, 4)
    end = 4 + _STAMP.size + length
    start = 4 + (end - 4 + 7) // 8 * 8
    if length < 1 or start + _POSE.size != len(payload) or payload[end - 1] != 0:
        return None
    try:
        frame = payload[4 + _STAMP.size : end - 1].decode()
    except UnicodeDecodeError:
        return None
    x, y, _z, qx, qy, qz, qw = _POSE.unpack_from(payload, start)
    if not all(math.isfinite(v) for v in (x, y, qx, qy, qz, qw)):
        return None
    return StampedPose(sec * 1_000_000_000 + nanosec, frame, x, y, yaw_of(qx, qy, qz, qw))


def decode_pose(payload: bytes, type_name: str) -> StampedPose:
    """A PoseStamped's or an Odometry's planar pose."""
    if type_name == POSE_STAMPED and (fast := _fast_pose_stamped(payload)) is not None:
        return fast
    message = _decode(payload, type_name)
    if type_name == ODOMETRY:
        return _planar(message.header, message.pose.pose)
    return _planar(message.header, message.pose)


def encode_pose_stamped(pose: StampedPose) -> bytes:
    message = _types()[POSE_STAMPED](header=_header(pose.stamp_ns, pose.frame), pose=_pose(pose.x, pose.y, pose.yaw))
    return _encode(message, POSE_STAMPED)


def encode_odometry(pose: StampedPose, child_frame: str = "base_link") -> bytes:
    t = _types()
    covariance = np.zeros(36)
    with_cov = t["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(pose.x, pose.y, pose.yaw), covariance=covariance)
    zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    twist = t["geometry_msgs/msg/TwistWithCovariance"](twist=t[TWIST](linear=zero, angular=zero), covariance=covariance)
    header = _header(pose.stamp_ns, pose.frame)
    message = t[ODOMETRY](header=header, child_frame_id=child_frame, pose=with_cov, twist=twist)
    return _encode(message, ODOMETRY)


def encode_twist(vx: float, vy: float, wz: float) -> bytes:
    """cmd_vel: linear (vx, vy, 0) m/s, angular (0, 0, wz) rad/s. Six doubles after the encapsulation
    header, packed directly (a Twist is sent to every robot at the command rate; rosbags' encoder of the
    same message writes the same bytes: tests/unit/zenfdi/ros2/test_ros2_conventions.py)."""
    return _TWIST_CDR.pack(CDR_LE, float(vx), float(vy), 0.0, 0.0, 0.0, float(wz))


def decode_twist(payload: bytes) -> tuple[float, float, float]:
    """(vx, vy, wz) of a Twist."""
    message = _decode(payload, TWIST)
    return float(message.linear.x), float(message.linear.y), float(message.angular.z)


def encode_pose_array(stamp_ns: int, frame: str, points: np.ndarray) -> bytes:
    """Positions (N, 2) m as a PoseArray (identity orientations)."""
    poses = [_pose(x, y, 0.0) for x, y in np.asarray(points, float)]
    return _encode(_types()[POSE_ARRAY](header=_header(stamp_ns, frame), poses=poses), POSE_ARRAY)


def decode_pose_array(payload: bytes) -> tuple[int, str, np.ndarray]:
    """(stamp ns, frame, positions (N, 2) m)."""
    message = _decode(payload, POSE_ARRAY)
    stamp = int(message.header.stamp.sec) * 1_000_000_000 + int(message.header.stamp.nanosec)
    points = np.array([[p.position.x, p.position.y] for p in message.poses], float).reshape(-1, 2)
    return stamp, message.header.frame_id, points


@dataclass(frozen=True)
class Status:
    """One diagnostic_msgs/msg/DiagnosticStatus: level OK / WARN / ERROR, name, message, hardware id and
    key/value pairs."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...] = ()


def encode_diagnostics(stamp_ns: int, statuses: list[Status]) -> bytes:
    t = _types()
    pair, status = t["diagnostic_msgs/msg/KeyValue"], t["diagnostic_msgs/msg/DiagnosticStatus"]
    out = [
        status(
            level=s.level,
            name=s.name,
            message=s.message,
            hardware_id=s.hardware_id,
            values=[pair(key=k, value=v) for k, v in s.values],
        )
        for s in statuses
    ]
    return _encode(t[DIAGNOSTIC_ARRAY](header=_header(stamp_ns, ""), status=out), DIAGNOSTIC_ARRAY)


def decode_diagnostics(payload: bytes) -> tuple[int, list[Status]]:
    message = _decode(payload, DIAGNOSTIC_ARRAY)
    stamp = int(message.header.stamp.sec) * 1_000_000_000 + int(message.header.stamp.nanosec)
    statuses = [
        Status(int(s.level), s.name, s.message, s.hardware_id, tuple((v.key, v.value) for v in s.values))
        for s in message.status
    ]
    return stamp, statuses
