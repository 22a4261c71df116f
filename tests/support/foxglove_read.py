"""Reading a run's Foxglove channels back, independently of the code that wrote them: MCAP files
with ``mcap``'s reader, and protobuf messages with a decoder driven by the channel's own schema (the
``FileDescriptorSet`` the file or the live server carries), written from the protobuf wire format;
and :func:`check_recording`, everything a results folder's run.mcap must be against its other files."""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from zenfdi.orchestrator.results.alarm_log import read_alarm_log
from zenfdi.orchestrator.results.summary import AlarmRecord, LinkAlarmRecord, Summary
from zenfdi.orchestrator.results.traces import load_trace
from zenfdi.scenario import scenario_from_yaml

SECOND = 1_000_000_000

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


def well_known(topic: str) -> str:
    if topic.endswith("/residual"):
        return "zenfdi.Residuals"
    if topic.endswith("/links"):
        return "zenfdi.LinkTimes"
    if topic.endswith("/estimate"):
        return "foxglove.PointCloud"
    return {
        "/team/poses": "foxglove.PosesInFrame",
        "/team/robots": "foxglove.PointCloud",
        "/team/labels": "foxglove.SceneUpdate",
        "/team/paths": "foxglove.SceneUpdate",
        "/alarms": "foxglove.Log",
        "/alarms/spans": "foxglove.Event",
        "/link_alarms": "foxglove.Log",
        "/link_alarms/spans": "foxglove.Event",
        "/injected": "foxglove.Event",
        "/plant/events": "foxglove.Log",
    }[topic]


def check_recording(folder: Path, runner: str) -> Recording:
    """Everything the issue asks of a results folder's run.mcap, against the folder's other files."""
    recording = Recording.read(folder / "run.mcap")
    summary = Summary.model_validate_json((folder / "summary.json").read_text())
    count = summary.robots
    # channels and schemas
    named = {"/team/poses", "/team/robots", "/team/labels", "/team/paths", "/alarms", "/alarms/spans", "/injected"}
    for i in range(1, count + 1):
        named |= {f"/observer/{i}/estimate", f"/observer/{i}/residual", f"/observer/{i}/links"}
    assert named <= set(recording.schemas)
    for topic, schema in recording.schemas.items():
        assert schema == well_known(topic), topic
        assert recording.encodings[topic] == ("protobuf", "protobuf"), topic
    # metadata, attachment
    run = recording.metadata["run"]
    assert run["runner"] == runner and run["seed"] == str(summary.seed)
    assert run["threshold_mode"] == summary.threshold
    assert summary.age_bound is not None and run["age_bound_max_age_s"] == f"{summary.age_bound.max_age:g}"
    assert Summary.model_validate_json(recording.metadata["summary"]["json"]) == summary
    assert recording.attachments["scenario.yaml"] == (folder / "scenario.yaml").read_bytes()
    start = int(run["start_wall_ns"])
    # times: absolute (now-ish epoch ns), rising per channel, start + run time
    assert abs(start / SECOND - time.time()) < 24 * 3600
    for topic, messages in recording.messages.items():
        times = np.array([ns for ns, _ in messages], dtype=np.int64)
        assert (times >= start - SECOND).all() and (times <= start + int((summary.duration + 5) * SECOND)).all()
        if topic.startswith(("/team/", "/observer/")):  # one source each (logs: several, in arrival order)
            assert (np.diff(times) >= 0).all(), topic
    # counts against the traces, values against the traces
    plant = load_trace(folder / "traces" / "plant.npz")
    assert recording.counts["/team/poses"] == len(plant["t"])
    poses = recording.messages["/team/poses"]
    assert [ns for ns, _ in poses] == [start + round(t * SECOND) for t in plant["t"]]
    last = poses[-1][1]["poses"]
    assert np.allclose([[p["position"].get("x", 0.0), p["position"].get("y", 0.0)] for p in last], plant["points"][-1])
    for i in range(1, count + 1):
        trace = load_trace(folder / "traces" / f"observer-{i}.npz")
        rows = len(trace["t"])
        for kind in ("estimate", "residual", "links"):
            assert recording.counts[f"/observer/{i}/{kind}"] == rows, (i, kind)
        topic = f"/observer/{i}/residual"
        assert [ns for ns, _ in recording.messages[topic]] == [start + round(t * SECOND) for t in trace["t"]]
        assert np.array_equal(recording.array(topic, "t"), trace["t"].astype(np.float32))
        assert np.array_equal(recording.array(topic, "residual"), trace["residual"].astype(np.float32))
        assert np.array_equal(recording.array(topic, "threshold"), trace["threshold"].astype(np.float32))
        links = recording.messages[f"/observer/{i}/links"]
        ages = np.array([m["age"] for _, m in links], dtype=np.float32).reshape(rows, -1)
        expected = np.where(trace["link_age"] < 0, np.nan, trace["link_age"]).astype(np.float32)
        assert np.array_equal(ages, expected, equal_nan=True)
        estimate = recording.messages[f"/observer/{i}/estimate"][-1][1]
        cloud = np.frombuffer(estimate["data"], dtype="<f4").reshape(count, 3)
        assert np.array_equal(cloud[:, :2], trace["x_hat"][-1].astype(np.float32))
    # alarms: raise and clear times equal alarms.jsonl, as log entries and as spans
    alarms = [r for r in read_alarm_log(folder / "alarms.jsonl") if isinstance(r, AlarmRecord)]
    assert alarms, "the run raised no alarm to compare"
    logged = recording.messages["/alarms"]
    assert [ns for ns, _ in logged] == [start + round(r.t * SECOND) for r in alarms]
    assert [ns_of(m["timestamp"]) for _, m in logged] == [ns for ns, _ in logged]
    assert [m["level"] for _, m in logged] == [3 if r.raised else 2 for r in alarms]  # warning, info
    expected_spans, up = set(), {}
    for r in alarms:
        key = (r.observer, r.target)
        if r.raised:
            up.setdefault(key, start + round(r.t * SECOND))
        elif key in up:
            expected_spans.add((*key, up.pop(key), start + round(r.t * SECOND)))
    expected_spans |= {(*key, begin, None) for key, begin in up.items()}
    spans = set()
    for _, m in recording.messages["/alarms/spans"]:
        meta = {kv["key"]: kv["value"] for kv in m["metadata"]}
        end = ns_of(m["end_time"]) if "end_time" in m else None
        spans.add((int(meta["observer"]), int(meta["target"]), ns_of(m["start_time"]), end))
    assert spans == expected_spans
    link_alarms = [r for r in read_alarm_log(folder / "alarms.jsonl") if isinstance(r, LinkAlarmRecord)]
    assert recording.counts.get("/link_alarms", 0) == len(link_alarms)
    # the scenario's faults as spans
    faults = [
        {kv["key"]: kv["value"] for kv in m["metadata"]}
        | {"start": ns_of(m["start_time"])}
        | ({"end": ns_of(m["end_time"])} if "end_time" in m else {})
        for _, m in recording.messages["/injected"]
    ]
    scenario = scenario_from_yaml((folder / "scenario.yaml").read_text())
    assert [(f["robot"], f["kind"], f["start"], f.get("end")) for f in faults if f["what"] == "fault"] == [
        (str(f.robot), f.kind, start + round(f.start * SECOND), f.end and start + round(f.end * SECOND))
        for f in sorted(scenario.faults, key=lambda f: f.start)
    ]
    assert [ns for ns, _ in recording.messages["/injected"]] == [f["start"] for f in faults]  # logged as they start
    return recording
