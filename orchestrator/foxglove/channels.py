"""The channels of a run as Foxglove, Lichtblick and Rerun see it, and the messages on them.

Topics (frame ``world``; times absolute: the run's wall-clock start plus run time):

    /team/poses                foxglove.PosesInFrame  every plant step: true positions, heading about z
    /team/robots               foxglove.PointCloud    10 Hz: a point per robot, red while its fault acts
    /team/labels               foxglove.SceneUpdate   1 Hz: each robot's number beside it
    /team/paths                foxglove.SceneUpdate   each second: a line strip per robot (20 points/s), red if faulty
    /observer/<i>/estimate     foxglove.PointCloud    every tick: observer i's estimate of the team (point k-1: robot k)
    /observer/<i>/residual     zenfdi.Residuals       every tick: residual norm and threshold mu_ik (index k-1: robot k)
    /observer/<i>/links        zenfdi.LinkTimes       every tick: age and latency of the Y used, per in-neighbour
    /alarms                    foxglove.Log           every alarm raised (warning) or cleared (info)
    /alarms/spans              foxglove.Event         every alarm as a span, logged when it clears (or at the end)
    /link_alarms               foxglove.Log           every communication alarm raised or cleared
    /link_alarms/spans         foxglove.Event         communication alarms as spans
    /injected                  foxglove.Event         faults and link changes (scenario cuts, runtime changes) as spans
    /plant/events              foxglove.Log           what the plant reports (a command timed out, ...)

The message builders here take the arrays the runners already record and return encoded bytes (the
well-known messages encoded by the Foxglove SDK, zenfdi's own by :mod:`.proto`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import foxglove.messages as fm
import numpy as np
from foxglove import Schema

from zenfdi.orchestrator.foxglove import proto

FRAME = "world"
POSES = "/team/poses"
ROBOTS = "/team/robots"
LABELS = "/team/labels"
PATHS = "/team/paths"
ALARMS = "/alarms"
ALARM_SPANS = "/alarms/spans"
LINK_ALARMS = "/link_alarms"
LINK_ALARM_SPANS = "/link_alarms/spans"
INJECTED = "/injected"
PLANT_EVENTS = "/plant/events"

ROBOTS_RATE = 10.0  # Hz of /team/robots
LABELS_RATE = 1.0  # Hz of /team/labels
PATH_RATE = 20.0  # Hz: points per second of a path
PATH_SEGMENT = 1.0  # s of path per /team/paths message
HEALTHY = fm.Color(r=0.25, g=0.55, b=1.0, a=1.0)
FAULTY = fm.Color(r=1.0, g=0.15, b=0.1, a=1.0)
LABEL = fm.Color(r=1.0, g=1.0, b=1.0, a=1.0)
LEVEL = {True: fm.LogLevel.Warning, False: fm.LogLevel.Info}


def estimate_topic(observer: int) -> str:
    return f"/observer/{observer}/estimate"


def residual_topic(observer: int) -> str:
    return f"/observer/{observer}/residual"


def links_topic(observer: int) -> str:
    return f"/observer/{observer}/links"


@dataclass(frozen=True)
class ChannelSpec:
    """A channel: topic, schema (name, encoding, data) and message encoding."""

    topic: str
    schema: Schema
    encoding: str = "protobuf"


def _well_known(kind: type) -> Schema:
    return kind.get_schema()  # type: ignore[attr-defined]


def _own(message: str) -> Schema:
    return Schema(name=proto.schema_name(message), encoding="protobuf", data=proto.file_descriptor_set(message))


def channel_specs(count: int) -> list[ChannelSpec]:
    """Every channel of a run of ``count`` robots, in a fixed order."""
    poses, scene, cloud = _well_known(fm.PosesInFrame), _well_known(fm.SceneUpdate), _well_known(fm.PointCloud)
    log, event = _well_known(fm.Log), _well_known(fm.Event)
    residuals, links = _own("Residuals"), _own("LinkTimes")
    specs = [
        ChannelSpec(POSES, poses),
        ChannelSpec(ROBOTS, cloud),
        ChannelSpec(LABELS, scene),
        ChannelSpec(PATHS, scene),
    ]
    for i in range(1, count + 1):
        specs += [
            ChannelSpec(estimate_topic(i), cloud),
            ChannelSpec(residual_topic(i), residuals),
            ChannelSpec(links_topic(i), links),
        ]
    specs += [
        ChannelSpec(ALARMS, log),
        ChannelSpec(ALARM_SPANS, event),
        ChannelSpec(LINK_ALARMS, log),
        ChannelSpec(LINK_ALARM_SPANS, event),
        ChannelSpec(INJECTED, event),
        ChannelSpec(PLANT_EVENTS, log),
    ]
    return specs


# --- message builders --------------------------------------------------------------------------


def timestamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _pose(x: float, y: float, heading: float) -> fm.Pose:
    half = 0.5 * heading
    return fm.Pose(
        position=fm.Vector3(x=x, y=y, z=0.0), orientation=fm.Quaternion(x=0.0, y=0.0, z=np.sin(half), w=np.cos(half))
    )


_POSES_FRAME = fm.PosesInFrame(frame_id=FRAME).encode()  # the constant fields, as the SDK encodes them


def poses(times: Sequence[int], points: np.ndarray, heading: np.ndarray) -> list[bytes]:
    """The team's true poses at each of R plant steps (``foxglove.PosesInFrame``): ``times`` (R,) ns,
    ``points`` (R, N, 2) m, ``heading`` (R, N) rad (unicycles; single integrators' stay 0)."""
    team = proto.pose_array(points, heading)
    return [proto.timestamp_field(1, ns) + _POSES_FRAME + team[r].tobytes() for r, ns in enumerate(times)]


def poses_sdk(ns: int, points: np.ndarray, heading: np.ndarray) -> bytes:
    """What :func:`poses` writes, built with the SDK's classes (slower; the tests compare the two)."""
    half = 0.5 * heading
    return fm.PosesInFrame(
        timestamp=timestamp(ns),
        frame_id=FRAME,
        poses=[
            fm.Pose(position=fm.Vector3(x=p[0], y=p[1], z=0.0), orientation=fm.Quaternion(x=0.0, y=0.0, z=s, w=c))
            for p, s, c in zip(points.tolist(), np.sin(half).tolist(), np.cos(half).tolist(), strict=True)
        ],
    ).encode()


_U8, _U16, _F32 = (
    fm.PackedElementFieldNumericType.Uint8,
    fm.PackedElementFieldNumericType.Uint16,
    fm.PackedElementFieldNumericType.Float32,
)
_ROBOT_LAYOUT = [
    ("x", "<f4", _F32),
    ("y", "<f4", _F32),
    ("z", "<f4", _F32),
    ("red", "u1", _U8),
    ("green", "u1", _U8),
    ("blue", "u1", _U8),
    ("alpha", "u1", _U8),
    ("faulty", "u1", _U8),
    ("pad", "u1", None),
    ("robot", "<u2", _U16),
]
_ROBOT = np.dtype([(name, kind) for name, kind, _ in _ROBOT_LAYOUT])
_ROBOT_FIELDS = [
    fm.PackedElementField(name=name, offset=int(_ROBOT.fields[name][1]), type=numeric)  # type: ignore[index]
    for name, _, numeric in _ROBOT_LAYOUT
    if numeric is not None
]
_ROBOTS = fm.PointCloud(frame_id=FRAME, point_stride=_ROBOT.itemsize, fields=_ROBOT_FIELDS).encode()
_RGBA = {False: (64, 140, 255, 255), True: (255, 38, 26, 255)}


def robots(times: Sequence[int], points: np.ndarray, faulty: np.ndarray) -> list[bytes]:
    """The robots at each of R plant steps (``foxglove.PointCloud``): a point per robot, red while its
    fault acts (fields red, green, blue, alpha; ``faulty`` 0/1; ``robot`` its number)."""
    cloud = np.zeros(points.shape[:-1], dtype=_ROBOT)
    cloud["x"], cloud["y"] = points[..., 0], points[..., 1]
    bad = np.asarray(faulty) > 0
    for channel, (healthy, sick) in zip(
        ("red", "green", "blue", "alpha"), zip(_RGBA[False], _RGBA[True], strict=True), strict=True
    ):
        cloud[channel] = np.where(bad, sick, healthy)
    cloud["faulty"] = bad
    cloud["robot"] = np.arange(1, points.shape[-2] + 1)
    return [
        proto.timestamp_field(1, ns) + _ROBOTS + proto.length_delimited(6, cloud[r].tobytes())
        for r, ns in enumerate(times)
    ]


def labels(ns: int, points: np.ndarray) -> bytes:
    """Each robot's number beside it (``label/<k>``, replaced by the next update)."""
    timestamp_ = timestamp(ns)
    entities = [
        fm.SceneEntity(
            timestamp=timestamp_,
            frame_id=FRAME,
            id=f"label/{k}",
            texts=[
                fm.TextPrimitive(
                    pose=_pose(p[0] + 0.08, p[1] + 0.08, 0.0),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=LABEL,
                    text=str(k),
                )
            ],
        )
        for k, p in enumerate(points.tolist(), start=1)
    ]
    return fm.SceneUpdate(entities=entities).encode()


def path_segment(ns: int, segment: int, points: np.ndarray, faulty: np.ndarray) -> bytes:
    """One piece of every robot's path (``path/<k>/<segment>``, kept for good): ``points`` (R, N, 2) m,
    ``faulty`` (R, N), each point red while the robot's fault acts."""
    timestamp_ = timestamp(ns)
    entities = []
    for k in range(points.shape[1]):
        xy, bad = points[:, k].tolist(), faulty[:, k].tolist()
        entities.append(
            fm.SceneEntity(
                timestamp=timestamp_,
                frame_id=FRAME,
                id=f"path/{k + 1}/{segment}",
                lines=[
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineStrip,
                        thickness=3.0,
                        scale_invariant=True,
                        points=[fm.Point3(x=p[0], y=p[1], z=0.0) for p in xy],
                        colors=[FAULTY if b else HEALTHY for b in bad],
                    )
                ],
            )
        )
    return fm.SceneUpdate(entities=entities).encode()


_CLOUD_FIELDS = [
    fm.PackedElementField(name=name, offset=4 * n, type=fm.PackedElementFieldNumericType.Float32)
    for n, name in enumerate("xyz")
]


_CLOUD = fm.PointCloud(frame_id=FRAME, point_stride=12, fields=_CLOUD_FIELDS).encode()  # constant fields


def estimates(times: Sequence[int], x_hat: np.ndarray) -> list[bytes]:
    """Observer i's estimate of the team at each of R ticks, ``x_hat`` (R, N, 2) m, as point clouds
    (``foxglove.PointCloud``, float32 x, y, z = 0; point k - 1 is robot k)."""
    packed = np.zeros((*x_hat.shape[:-1], 3), dtype="<f4")
    packed[..., :2] = x_hat
    return [
        proto.timestamp_field(1, ns) + _CLOUD + proto.length_delimited(6, packed[r].tobytes())
        for r, ns in enumerate(times)
    ]


def estimate_sdk(ns: int, x_hat: np.ndarray) -> bytes:
    """What :func:`estimates` writes, built with the SDK's classes (the tests compare the two)."""
    packed = np.zeros((len(x_hat), 3), dtype="<f4")
    packed[:, :2] = x_hat
    return fm.PointCloud(
        timestamp=timestamp(ns), frame_id=FRAME, point_stride=12, fields=_CLOUD_FIELDS, data=packed.tobytes()
    ).encode()


def log(ns: int, level: fm.LogLevel, name: str, text: str) -> bytes:
    return fm.Log(timestamp=timestamp(ns), level=level, message=text, name=name).encode()


def span(start_ns: int, end_ns: int | None, metadata: dict[str, str]) -> bytes:
    """A span from ``start_ns`` to ``end_ns`` (None: still open at the end of the run: no end time)."""
    return fm.Event(
        start_time=timestamp(start_ns),
        end_time=timestamp(end_ns) if end_ns is not None else None,
        metadata=[fm.KeyValuePair(key=k, value=v) for k, v in metadata.items()],
    ).encode()


def sample_rows(times: np.ndarray, rate: float, last_bin: int) -> tuple[np.ndarray, int]:
    """Rows of ``times`` (s, rising) that open a new 1/``rate`` s bin after ``last_bin``: the indices,
    and the last bin seen."""
    bins = np.floor(np.asarray(times) * rate + 1e-9).astype(np.int64)
    if not len(bins):
        return np.zeros(0, dtype=np.intp), last_bin
    previous = np.concatenate(([last_bin], bins[:-1]))
    return np.flatnonzero(bins > previous), int(max(last_bin, bins.max()))


def fault_metadata(kind: str, robot: int, extra: Sequence[tuple[str, str]] = ()) -> dict[str, str]:
    return {"what": kind, "robot": str(robot), **dict(extra)}
