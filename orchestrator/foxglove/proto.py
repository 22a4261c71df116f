"""zenfdi's own protobuf messages, for what no Foxglove well-known schema fits: their schema (a
``FileDescriptorSet``, as an MCAP protobuf channel carries it) and their encoding, written by hand
from the protobuf wire format so that no protobuf runtime is needed.

    package zenfdi;
    message Residuals { double t = 1; uint32 observer = 2; repeated float residual = 3; repeated float threshold = 4; }
    message LinkTimes { double t = 1; uint32 observer = 2; repeated uint32 source = 3;
                        repeated float age = 4; repeated float latency = 5; }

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


def varint(value: int) -> bytes:
    out = bytearray()
    while True:
        low = value & 0x7F
        value >>= 7
        if value:
            out.append(low | 0x80)
        else:
            out.append(low)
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


_DOUBLE_T = key(1, FIXED64)
_OBSERVER = key(2, VARINT)


def _head(t: float, observer: int) -> bytes:
    return _DOUBLE_T + struct.pack("<d", t) + _OBSERVER + varint(observer)


def _floats(number: int, values: np.ndarray) -> bytes:
    return length_delimited(number, np.asarray(values, dtype="<f4").tobytes()) if len(values) else b""


def residuals(t: float, observer: int, residual: np.ndarray, threshold: np.ndarray) -> bytes:
    """A ``zenfdi.Residuals`` message: ``residual``, ``threshold`` (N,) m, by target."""
    return _head(t, observer) + _floats(3, residual) + _floats(4, threshold)


def link_times(t: float, observer: int, sources: bytes, age: np.ndarray, latency: np.ndarray) -> bytes:
    """A ``zenfdi.LinkTimes`` message; ``sources`` is :func:`packed_sources` of the in-neighbours."""
    return _head(t, observer) + sources + _floats(4, age) + _floats(5, latency)


def packed_sources(sources: list[int]) -> bytes:
    return length_delimited(3, b"".join(varint(s) for s in sources)) if sources else b""
