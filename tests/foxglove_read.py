"""Reading a run's Foxglove channels back, independently of the code that wrote them: MCAP files
with ``mcap``'s reader, and protobuf messages with a decoder driven by the channel's own schema (the
``FileDescriptorSet`` the file or the live server carries), written from the protobuf wire format."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

# FieldDescriptorProto.Type
DOUBLE, FLOAT, FIXED64, FIXED32, BOOL, STRING, MESSAGE, BYTES = 1, 2, 6, 7, 8, 9, 11, 12
REPEATED = 3
PACKED_FORMAT = {DOUBLE: "<d", FLOAT: "<f", FIXED64: "<Q", FIXED32: "<I"}


def _varint(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[at]
        at += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, at
        shift += 7


def wire_fields(data: bytes) -> list[tuple[int, int, Any]]:
    """(field number, wire type, raw value) of every field of a protobuf message."""
    out, at = [], 0
    while at < len(data):
        key, at = _varint(data, at)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, at = _varint(data, at)
        elif wire == 1:
            value, at = data[at : at + 8], at + 8
        elif wire == 2:
            size, at = _varint(data, at)
            value, at = data[at : at + size], at + size
        elif wire == 5:
            value, at = data[at : at + 4], at + 4
        else:
            raise ValueError(f"wire type {wire} of field {number}")
        out.append((number, wire, value))
    return out


@dataclass
class Field:
    name: str
    number: int
    type: int
    repeated: bool
    type_name: str = ""


@dataclass
class Schemas:
    """The message types of a ``FileDescriptorSet``, by full name."""

    messages: dict[str, dict[int, Field]] = field(default_factory=dict)

    @classmethod
    def parse(cls, descriptor_set: bytes) -> Schemas:
        schemas = cls()
        for number, _, file in wire_fields(descriptor_set):
            assert number == 1
            package = ""
            types = []
            for n, _, value in wire_fields(file):
                if n == 2:
                    package = value.decode()
                elif n == 4:
                    types.append(value)
            for descriptor in types:
                schemas._message(package, descriptor)
        return schemas

    def _message(self, scope: str, descriptor: bytes) -> None:
        name, fields, nested = "", {}, []
        for n, _, value in wire_fields(descriptor):
            if n == 1:
                name = value.decode()
            elif n == 2:
                f = Field("", 0, 0, False)
                for m, _, v in wire_fields(value):
                    if m == 1:
                        f.name = v.decode()
                    elif m == 3:
                        f.number = v
                    elif m == 4:
                        f.repeated = v == REPEATED
                    elif m == 5:
                        f.type = v
                    elif m == 6:
                        f.type_name = v.decode().lstrip(".")
                fields[f.number] = f
            elif n == 3:
                nested.append(value)
        full = f"{scope}.{name}" if scope else name
        self.messages[full] = fields
        for inner in nested:
            self._message(full, inner)

    def decode(self, name: str, data: bytes) -> dict[str, Any]:
        fields = self.messages[name]
        out: dict[str, Any] = {f.name: [] for f in fields.values() if f.repeated}
        for number, wire, raw in wire_fields(data):
            f = fields.get(number)
            if f is None:
                continue
            if f.repeated and wire == 2 and f.type not in (STRING, BYTES, MESSAGE):
                values = self._packed(f.type, raw)
            else:
                values = [self._scalar(f, wire, raw)]
            if f.repeated:
                out[f.name].extend(values)
            else:
                out[f.name] = values[0]
        return out

    def _packed(self, kind: int, raw: bytes) -> list[Any]:
        if kind in PACKED_FORMAT:
            fmt = PACKED_FORMAT[kind]
            return [v[0] for v in struct.iter_unpack(fmt, raw)]
        values, at = [], 0
        while at < len(raw):
            value, at = _varint(raw, at)
            values.append(value)
        return values

    def _scalar(self, f: Field, wire: int, raw: Any) -> Any:
        if f.type == MESSAGE:
            return self.decode(f.type_name, raw)
        if f.type == STRING:
            return raw.decode()
        if f.type == BYTES:
            return bytes(raw)
        if f.type in PACKED_FORMAT:
            return struct.unpack(PACKED_FORMAT[f.type], raw)[0]
        if f.type == BOOL:
            return bool(raw)
        return raw


def ns_of(stamp: dict[str, Any]) -> int:
    """A google.protobuf.Timestamp (or foxglove's) as ns."""
    return int(stamp.get("seconds", 0)) * 1_000_000_000 + int(stamp.get("nanos", 0))


@dataclass
class Recording:
    """A run.mcap read whole: per topic its schema name and messages (log time, decoded), in file order."""

    schemas: dict[str, str]  # topic -> schema name
    encodings: dict[str, tuple[str, str]]  # topic -> (message encoding, schema encoding)
    messages: dict[str, list[tuple[int, dict[str, Any]]]]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    counts: dict[str, int]

    @classmethod
    def read(cls, path: Path) -> Recording:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None
            parsed: dict[int, Schemas] = {}
            schemas, encodings, messages = {}, {}, {}
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                topic = channel.topic
                if topic not in schemas:
                    schemas[topic] = schema.name
                    encodings[topic] = (channel.message_encoding, schema.encoding)
                    messages[topic] = []
                if schema.id not in parsed:
                    parsed[schema.id] = Schemas.parse(schema.data)
                messages[topic].append((message.log_time, parsed[schema.id].decode(schema.name, message.data)))
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
            by_id = {c.id: c.topic for c in summary.channels.values()}
            counts = {by_id[i]: n for i, n in summary.statistics.channel_message_counts.items()}
        return cls(schemas, encodings, messages, metadata, attachments, counts)

    def array(self, topic: str, name: str) -> np.ndarray:
        return np.array([m[name] for _, m in self.messages[topic]], dtype=np.float32)
