"""zenfdi's own protobuf messages, for what no Foxglove well-known schema fits: their schema (a
``FileDescriptorSet``, as an MCAP protobuf channel carries it) and their encoding, written by hand
from the protobuf wire format so that no protobuf runtime is needed.

    package zenfdi;
    message Residuals { double t = 1; uint32 observer = 2; repeated float residual = 3; repeated float threshold = 4; }
    message LinkTimes { double t = 1; uint32 observer = 2; repeated uint32 source = 3;
                        repeated float age = 4; repeated float latency = 5; }

It also writes, field by field, the two Foxglove messages logged at every step (``PosesInFrame``,
``PointCloud``), whose constant fields come from the SDK's own encoding (see :mod:`.channels`).

``residual[k - 1]`` and ``threshold[k - 1]`` are observer i's residual norm and threshold mu_ik on
target k (m); ``age[m]`` and ``latency[m]`` the age at use and publish-to-release delay (s) of the Y
of in-neighbour ``source[m]`` at run time ``t`` (NaN: none held). Why not JSON: one observer's
residual message of 100 targets costs 175 us in JSON and a few us here (docs/performance.md).
"""

from __future__ import annotations

import struct

import numpy as np

PACKAGE = "zenfdi"
# FieldDescriptorProto.Type and .Label values
DOUBLE, FLOAT, UINT32 = 1, 2, 13
OPTIONAL, REPEATED = 1, 3
# wire types
VARINT, FIXED64, LENGTH = 0, 1, 2

MESSAGES: dict[str, list[tuple[str, int, int, int]]] = {  # name -> (field, number, type, label)
    "Residuals": [
        ("t", 1, DOUBLE, OPTIONAL),
        ("observer", 2, UINT32, OPTIONAL),
        ("residual", 3, FLOAT, REPEATED),
        ("threshold", 4, FLOAT, REPEATED),
    ],
    "LinkTimes": [
        ("t", 1, DOUBLE, OPTIONAL),
        ("observer", 2, UINT32, OPTIONAL),
        ("source", 3, UINT32, REPEATED),
        ("age", 4, FLOAT, REPEATED),
        ("latency", 5, FLOAT, REPEATED),
    ],
}


_ONE_BYTE = [bytes((v,)) for v in range(128)]


def varint(value: int) -> bytes:
    """A non-negative integer as a protobuf varint (the short cases first: this runs per message)."""
    if value < 0x80:
        return _ONE_BYTE[value]
    if value < 0x4000:
        return bytes((value & 0x7F | 0x80, value >> 7))
    out = bytearray()
    while value >= 0x80:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def key(number: int, wire: int) -> bytes:
    return varint(number << 3 | wire)


def length_delimited(number: int, data: bytes) -> bytes:
    return key(number, LENGTH) + varint(len(data)) + data


def _field_descriptor(name: str, number: int, kind: int, label: int) -> bytes:
    return (
        length_delimited(1, name.encode())
        + key(3, VARINT)
        + varint(number)
        + key(4, VARINT)
        + varint(label)
        + key(5, VARINT)
        + varint(kind)
        + length_delimited(10, name.encode())  # json_name
    )


def file_descriptor_set(message: str) -> bytes:
    """The ``FileDescriptorSet`` of one message of :data:`MESSAGES` (the schema data of its channel)."""
    fields = b"".join(length_delimited(2, _field_descriptor(*f)) for f in MESSAGES[message])
    descriptor = length_delimited(1, message.encode()) + fields
    file = (
        length_delimited(1, f"zenfdi/{message}.proto".encode())
        + length_delimited(2, PACKAGE.encode())
        + length_delimited(4, descriptor)
        + length_delimited(12, b"proto3")
    )
    return length_delimited(1, file)


def schema_name(message: str) -> str:
    return f"{PACKAGE}.{message}"


_T = struct.Struct("<Bd")  # key of field 1 (fixed64) and t
_T_KEY = key(1, FIXED64)[0]
_OBSERVER = key(2, VARINT)
_PACKED = {n: key(n, LENGTH) for n in range(1, 8)}


def _head(t: float, observer: int) -> bytes:
    return _T.pack(_T_KEY, t) + _OBSERVER + varint(observer)


def _floats(number: int, values: np.ndarray) -> bytes:
    """A packed float field of float32 ``values`` (little-endian already: ``astype('<f4')``)."""
    if not len(values):
        return b""
    data = values.tobytes()
    return _PACKED[number] + varint(len(data)) + data


def residuals(t: float, observer: int, residual: np.ndarray, threshold: np.ndarray) -> bytes:
    """A ``zenfdi.Residuals`` message: ``residual``, ``threshold`` (N,) m float32, by target."""
    return _head(t, observer) + _floats(3, residual) + _floats(4, threshold)


def link_times(t: float, observer: int, sources: bytes, age: np.ndarray, latency: np.ndarray) -> bytes:
    """A ``zenfdi.LinkTimes`` message (float32 ``age``, ``latency``); ``sources`` is
    :func:`packed_sources` of the in-neighbours."""
    return _head(t, observer) + sources + _floats(4, age) + _floats(5, latency)


def packed_sources(sources: list[int]) -> bytes:
    return length_delimited(3, b"".join(varint(s) for s in sources)) if sources else b""


_SECONDS, _NANOS = key(1, VARINT), key(2, VARINT)
_seconds_cache: dict[int, bytes] = {}


def timestamp_field(number: int, ns: int) -> bytes:
    """A ``google.protobuf.Timestamp`` field (seconds, nanos) of ``ns`` since the epoch."""
    seconds, nanos = divmod(ns, 1_000_000_000)
    head = _seconds_cache.get(seconds)
    if head is None:
        if len(_seconds_cache) > 64:
            _seconds_cache.clear()
        head = _seconds_cache[seconds] = _SECONDS + varint(seconds)
    body = head + _NANOS + varint(nanos) if nanos else head
    return _PACKED[number] + _ONE_BYTE[len(body)] + body


# foxglove.Pose {Vector3 position = 1 {x, y, z = 1..3}; Quaternion orientation = 2 {x, y, z, w = 1..4}},
# every double written (69 bytes a pose, field 3 of PosesInFrame included), so a team is one array
_POSE = np.dtype(
    [("head", "u1", 4)]
    + [item for axis in "xyz" for item in ((f"p{axis}_key", "u1"), (f"p{axis}", "<f8"))]
    + [("orientation_head", "u1", 2)]
    + [item for axis in "xyzw" for item in ((f"q{axis}_key", "u1"), (f"q{axis}", "<f8"))]
)
_FIXED64_KEYS = [key(n, FIXED64)[0] for n in range(1, 5)]


def pose_array(points: np.ndarray, heading: np.ndarray, field: int = 3) -> np.ndarray:
    """``repeated foxglove.Pose`` (field ``field``) of points (..., 2) m, heading (...) rad, as a
    structured array whose rows' bytes are each team's poses."""
    poses = np.empty(points.shape[:-1], dtype=_POSE)
    position, orientation = 3 * 9, 4 * 9
    poses["head"] = (key(field, LENGTH)[0], 2 + position + 2 + orientation, key(1, LENGTH)[0], position)
    poses["orientation_head"] = (key(2, LENGTH)[0], orientation)
    for n, axis in enumerate("xyz"):
        poses[f"p{axis}_key"] = _FIXED64_KEYS[n]
    for n, axis in enumerate("xyzw"):
        poses[f"q{axis}_key"] = _FIXED64_KEYS[n]
    poses["px"], poses["py"], poses["pz"] = points[..., 0], points[..., 1], 0.0
    half = 0.5 * np.asarray(heading)
    poses["qx"], poses["qy"], poses["qz"], poses["qw"] = 0.0, 0.0, np.sin(half), np.cos(half)
    return poses
