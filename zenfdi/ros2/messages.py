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
from functools import cache, lru_cache
from typing import Any, NamedTuple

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


class StampedPose(NamedTuple):  # a named tuple: one is made for every pose, at a third of a frozen dataclass's cost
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


_TIME = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec
_LENGTH = struct.Struct("<I")  # of a string (with its NUL) or a sequence
_POSE = struct.Struct("<7d")  # position x y z, orientation x y z w
_ODOMETRY_REST = 8 * (7 + 36 + 6 + 36)  # pose, its covariance, twist, its covariance: doubles after the frames


def _string_at(payload: bytes, at: int) -> tuple[str, int] | None:
    """The CDR string whose length (with its NUL) is at ``at`` (aligned to 4 already), and the offset after
    it; None if it runs past the payload, lacks its NUL, is empty of even that, or is not UTF-8."""
    if at + 4 > len(payload):
        return None
    (length,) = _LENGTH.unpack_from(payload, at)
    end = at + 4 + length
    if length < 1 or end > len(payload) or payload[end - 1] != 0:
        return None
    try:
        return payload[at + 4 : end - 1].decode(), end
    except UnicodeDecodeError:
        return None


def _aligned(at: int, size: int) -> int:
    """``at`` moved up to a multiple of ``size`` counted from the end of the encapsulation header (CDR's rule)."""
    return 4 + (at - 4 + size - 1) // size * size


def _fast_pose(payload: bytes, odometry: bool) -> StampedPose | None:
    """A little-endian PoseStamped or Odometry read directly (it comes at the pose rate from every robot),
    or None for anything else (which rosbags then reads, or refuses): the header, the frame id, for an
    Odometry the child frame id, padding to 8 bytes, the seven doubles of the pose, for an Odometry its
    covariance, the twist and its covariance, nothing after. Field for field what rosbags makes of the
    same bytes (tests/unit/zenfdi/ros2/test_ros2_conventions.py)."""
    if payload[:4] != CDR_LE or len(payload) < 4 + _TIME.size:
        return None
    sec, nanosec = _TIME.unpack_from(payload, 4)
    frame = _string_at(payload, 12)
    if frame is None:
        return None
    frame_id, end = frame
    if odometry:
        child = _string_at(payload, _aligned(end, 4))
        if child is None:
            return None
        end = child[1]
    start = _aligned(end, 8)
    if start + (_ODOMETRY_REST if odometry else _POSE.size) != len(payload):
        return None
    x, y, _z, qx, qy, qz, qw = _POSE.unpack_from(payload, start)
    if not (
        math.isfinite(x)
        and math.isfinite(y)
        and math.isfinite(qx)
        and math.isfinite(qy)
        and math.isfinite(qz)
        and math.isfinite(qw)
    ):
        return None
    return StampedPose(sec * 1_000_000_000 + nanosec, frame_id, x, y, yaw_of(qx, qy, qz, qw))


def _fast_pose_stamped(payload: bytes) -> StampedPose | None:
    """A little-endian PoseStamped read directly, or None (:func:`_fast_pose`)."""
    return _fast_pose(payload, odometry=False)


_FAST = {POSE_STAMPED: False, ODOMETRY: True}  # type -> read as an Odometry


def decode_pose(payload: bytes, type_name: str) -> StampedPose:
    """A PoseStamped's or an Odometry's planar pose."""
    if type_name in _FAST and (fast := _fast_pose(payload, _FAST[type_name])) is not None:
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


class _Cdr:
    """A little-endian CDR payload being written: the encapsulation header, then each field aligned to
    its size counted from the end of that header (as rosbags and the ROS 2 middlewares write it)."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(CDR_LE)

    def align(self, size: int) -> None:
        pad = -(len(self.buf) - 4) % size
        if pad:
            self.buf += bytes(pad)

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf += _LENGTH.pack(value)

    def string(self, text: bytes) -> None:
        """``text``: a string's CDR form from :func:`_cdr_string` (length with the NUL, bytes, NUL)."""
        self.align(4)
        self.buf += text

    def header(self, ns: int, frame: bytes) -> None:
        """std_msgs/Header, first in the message: the stamp (int32 s, uint32 ns), the frame id."""
        self.buf += _TIME.pack(*divmod(int(ns), 1_000_000_000))
        self.buf += frame


def _cdr_string(text: str) -> bytes:
    """A string as CDR writes it: uint32 length counting the NUL, the UTF-8 bytes, the NUL."""
    data = text.encode()
    return _LENGTH.pack(len(data) + 1) + data + b"\x00"


_cdr_label = lru_cache(maxsize=1024)(_cdr_string)  # frames, names, labels: the same every batch


_IDENTITY_TAIL = struct.pack("<5d", 0.0, 0.0, 0.0, 0.0, 1.0)  # z, then the identity quaternion x y z w
_XY = struct.Struct("<2d")


def encode_pose_array(stamp_ns: int, frame: str, points: np.ndarray) -> bytes:
    """Positions (N, 2) m as a PoseArray (identity orientations), written directly: the bytes rosbags
    writes for the same message (tests/unit/zenfdi/ros2/test_ros2_conventions.py)."""
    rows = np.asarray(points, float).reshape(-1, 2).tolist()
    out = _Cdr()
    out.header(stamp_ns, _cdr_label(frame))
    out.u32(len(rows))
    if rows:
        out.align(8)
    buf, pack, tail = out.buf, _XY.pack, _IDENTITY_TAIL
    for x, y in rows:
        buf += pack(x, y)
        buf += tail
    return bytes(buf)


def decode_pose_array(payload: bytes) -> tuple[int, str, np.ndarray]:
    """(stamp ns, frame, positions (N, 2) m)."""
    message = _decode(payload, POSE_ARRAY)
    stamp = int(message.header.stamp.sec) * 1_000_000_000 + int(message.header.stamp.nanosec)
    points = np.array([[p.position.x, p.position.y] for p in message.poses], float).reshape(-1, 2)
    return stamp, message.header.frame_id, points


class Status(NamedTuple):  # a named tuple, as StampedPose: the outlet makes one per robot per telemetry batch
    """One diagnostic_msgs/msg/DiagnosticStatus: level OK / WARN / ERROR, name, message, hardware id and
    key/value pairs."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...] = ()


_PADS = tuple(bytes(n) for n in range(4))  # zeros to align to 4: _PADS[-len(buf) % 4] (the header is 4 long)


def encode_diagnostics(stamp_ns: int, statuses: list[Status]) -> bytes:
    """A DiagnosticArray (empty frame id) of ``statuses``, written directly: the bytes rosbags writes for
    the same message (tests/unit/zenfdi/ros2/test_ros2_conventions.py)."""
    out = _Cdr()
    out.header(stamp_ns, _cdr_label(""))
    out.u32(len(statuses))
    buf, label, length, pads = out.buf, _cdr_label, _LENGTH.pack, _PADS
    for status in statuses:
        if not 0 <= status.level <= 255:
            raise WireError(f"diagnostic level: expected a byte 0..255 but found {status.level}")
        buf.append(status.level)  # a byte, then strings and a sequence, each aligned to 4
        buf += pads[-len(buf) % 4]
        buf += label(status.name)
        buf += pads[-len(buf) % 4]
        buf += label(status.message)
        buf += pads[-len(buf) % 4]
        buf += label(status.hardware_id)
        buf += pads[-len(buf) % 4]
        buf += length(len(status.values))
        for key, value in status.values:
            buf += pads[-len(buf) % 4]
            buf += label(key)
            buf += pads[-len(buf) % 4]
            buf += _cdr_string(value)
    return bytes(buf)


def decode_diagnostics(payload: bytes) -> tuple[int, list[Status]]:
    message = _decode(payload, DIAGNOSTIC_ARRAY)
    stamp = int(message.header.stamp.sec) * 1_000_000_000 + int(message.header.stamp.nanosec)
    statuses = [
        Status(int(s.level), s.name, s.message, s.hardware_id, tuple((v.key, v.value) for v in s.values))
        for s in message.status
    ]
    return stamp, statuses
