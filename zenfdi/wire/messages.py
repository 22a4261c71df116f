"""Every message of a run, typed: what each key carries, encoded and decoded in one place.

``decode(Type, payload, ...)`` is the one way a process reads a message: it either returns a valid
message or raises :class:`WireError` (callers drop and count it). Robot numbers are 1-based;
``PROCESS`` (0) is the sender number of the plant and the orchestrator.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, Self, TypeVar

import msgpack
import numpy as np
from pydantic import TypeAdapter, ValidationError

from zenfdi.errors import ImplausibleError, WireError
from zenfdi.scenario import Fault, LinkSettings
from zenfdi.stats import AgentStats, PlantStats
from zenfdi.validation import describe_validation_error
from zenfdi.wire.codec import MAX_PAYLOAD_BYTES, Body, Header, pack, plain_header, unpack

PROCESS = 0  # sender number of the plant and the orchestrator
MAX_BATCH_ROWS = 100_000
WRONG_SENDER = "wrong sender"  # the drop cause of a sender the key does not allow


@dataclass(frozen=True)
class Expect:
    """What a receiver knows before decoding: the team size and which senders may use the key."""

    count: int  # N robots
    senders: range  # allowed sender numbers

    @classmethod
    def robot(cls, count: int, robot: int) -> Expect:
        return cls(count, range(robot, robot + 1))

    @classmethod
    def any_robot(cls, count: int) -> Expect:
        return cls(count, range(1, count + 1))

    @classmethod
    def process(cls, count: int) -> Expect:
        return cls(count, range(PROCESS, PROCESS + 1))


class Message(Protocol):
    """What every message type has: its kind on the wire, its header, its fields."""

    KIND: ClassVar[str]

    @property
    def header(self) -> Header: ...

    def fields(self) -> dict[str, Any]: ...

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> Self: ...


M = TypeVar("M", bound="Message")


def encode(message: Message) -> bytes:
    return pack(message.KIND, message.header, message.fields())


def decode(kind: type[M], payload: bytes, expect: Expect) -> M:
    header, body = unpack(payload, kind.KIND)
    if header.sender not in expect.senders:
        first, last = expect.senders.start, expect.senders.stop - 1
        allowed = f"sender {first}" if first == last else f"a sender in {first}..{last}"
        raise ImplausibleError(WRONG_SENDER, f"expected {allowed} but found {header.sender}")
    return kind.read(header, body, expect)


def _validated(adapter: TypeAdapter[Any], data: Any, what: str, model: Any = None) -> Any:
    """``model``: the type validated, for an unknown key to name the nearest known one."""
    try:
        return adapter.validate_python(data)
    except ValidationError as exc:
        raise WireError(f"{what}: {describe_validation_error(exc, model)}") from None


# --- per tick ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Estimate:
    """``robot/<i>/y``: Y_i, robot i's estimate of y for the whole team, (N, 2) m.

    With recovery (docs/recovery.md) a Y_i may also carry, on a link that exists both ways: ``asks``,
    robot i's requests to its in-neighbours, (j, sequence numbers of Y_j wanted), at most one entry per
    j; and ``resends``, earlier Y_i sent again, (asker k, that Y_i as first published, without anything
    it carried). Both are empty on every other Y, whose encoding is then unchanged (fields ``a`` and
    ``r`` absent)."""

    KIND: ClassVar[str] = "y"
    header: Header
    y: np.ndarray
    asks: tuple[tuple[int, tuple[int, ...]], ...] = ()
    resends: tuple[tuple[int, Estimate], ...] = ()

    def fields(self) -> dict[str, Any]:
        out: dict[str, Any] = {"y": self.y}
        if self.asks:
            out["a"] = [[j, list(seqs)] for j, seqs in self.asks]
        if self.resends:
            out["r"] = [
                [k, e.header.seq, float(e.header.t), float(e.header.wall), e.y.astype(np.float64, copy=False).tobytes()]
                for k, e in self.resends
            ]
        return out

    def plain(self) -> Estimate:
        """This Y without what it carries (what is kept to be sent again)."""
        return self if not (self.asks or self.resends) else Estimate(self.header, self.y)

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> Estimate:
        y = body.array("y", (expect.count, 2))
        if not (body.has("a") or body.has("r")):
            return cls(header, y)
        return cls(header, y, _asks(body, expect.count), _resends(body, header.sender, expect.count))


def _uint_bytes(value: int) -> int:
    """Bytes msgpack takes for a non-negative integer."""
    return 1 if value < 128 else 2 if value < 256 else 3 if value < 65536 else 5 if value < 2**32 else 9


def carried_bytes(entry: tuple[int, Estimate] | tuple[int, tuple[int, ...]]) -> int:
    """Bytes one entry takes inside a carrier Y (msgpack, as :meth:`Estimate.fields` writes it): an
    answer (asker, earlier Y) or a request (robot, seqs)."""
    who, what = entry
    if isinstance(what, Estimate):
        size = 16 * len(what.y)  # (N, 2) float64
        binary = 2 if size < 256 else 3 if size < 65536 else 5
        return 1 + _uint_bytes(who) + _uint_bytes(what.header.seq) + 9 + 9 + binary + size
    array = 1 if len(what) < 16 else 3
    return 1 + _uint_bytes(who) + array + sum(map(_uint_bytes, what))


MAX_CARRIED = 64  # entries of one Y's asks or resends: a robot asks each in-neighbour once a tick


def _entries(body: Body, name: str) -> list[Any]:
    value = body.get(name) if body.has(name) else []
    if type(value) is not list or len(value) > MAX_CARRIED:
        found = f"{len(value)} items" if type(value) is list else type(value).__name__
        raise WireError(f"{name}: expected a list of at most {MAX_CARRIED} entries but found {found}")
    return value


def _asks(body: Body, count: int) -> tuple[tuple[int, tuple[int, ...]], ...]:
    out: list[tuple[int, tuple[int, ...]]] = []
    for entry in _entries(body, "a"):
        if type(entry) is not list or len(entry) != 2:
            raise WireError(f"a: expected [robot, [seq, ...]] entries but found {entry!r:.40}")
        target, seqs = entry
        if type(target) is not int or not 1 <= target <= count:
            raise WireError(f"a: expected a robot in 1..{count} but found {target!r:.40}")
        out.append((target, tuple(_integers(Body({"a: seqs": seqs}), "a: seqs", 1, MAX_TICK + 1))))
    return tuple(out)


def _resends(body: Body, sender: int, count: int) -> tuple[tuple[int, Estimate], ...]:
    out: list[tuple[int, Estimate]] = []
    for entry in _entries(body, "r"):
        if type(entry) is not list or len(entry) != 5:
            raise WireError(f"r: expected [asker, seq, t, wall, y] entries but found {entry!r:.40}")
        asker, seq, t, wall, y = entry
        if type(asker) is not int or not 1 <= asker <= count:
            raise WireError(f"r: expected an asker in 1..{count} but found {asker!r:.40}")
        if type(seq) is not int or not 1 <= seq <= MAX_TICK + 1:
            raise WireError(f"r: expected a sequence number in 1..{MAX_TICK + 1} but found {seq!r:.40}")
        if type(t) is not float or type(wall) is not float or not (math.isfinite(t) and math.isfinite(wall)):
            raise WireError(f"r: expected finite float times t and w but found {t!r:.40} and {wall!r:.40}")
        out.append((asker, Estimate(Header(sender, seq, t, wall), Body({"r: y": y}).array("r: y", (count, 2)))))
    return tuple(out)


@dataclass(frozen=True)
class Votes:
    """``robot/<i>/votes``: robot i's book of every observer's flags (accommodation, docs/accommodation.md):
    per origin v the tick of its newest row ``stamp`` (N,), the tick each flag of v has been up from
    ``since`` (N, N), and the ticks from which v says it compensates / cannot compensate (N,); -1: none.
    Ticks travel as float64 (exact below 2^53) and must be whole numbers of at least -1."""

    KIND: ClassVar[str] = "votes"
    header: Header
    stamp: np.ndarray
    since: np.ndarray
    compensated: np.ndarray
    gave_up: np.ndarray

    def fields(self) -> dict[str, Any]:
        return {
            "stamp": self.stamp.astype(float),
            "since": self.since.astype(float),
            "compensated": self.compensated.astype(float),
            "gave_up": self.gave_up.astype(float),
        }

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> Votes:
        count = expect.count
        arrays = [
            body.array(name, shape)
            for name, shape in (
                ("stamp", (count,)),
                ("since", (count, count)),
                ("compensated", (count,)),
                ("gave_up", (count,)),
            )
        ]
        for name, array in zip(("stamp", "since", "compensated", "gave_up"), arrays, strict=True):
            if not (np.all(array == np.floor(array)) and np.all(array >= -1) and np.all(array < 2**53)):
                raise WireError(f"{name}: expected whole ticks of at least -1 but found {array.ravel()[:4]}")
        stamp, since, compensated, gave_up = (a.astype(np.int64) for a in arrays)
        return cls(header, stamp, since, compensated, gave_up)


@dataclass(frozen=True)
class Pose:
    """``robot/<i>/pose``: the measured position x_{i,m} (2,) m at run time ``header.t``, and
    ``applied`` (2,) m, the integral of the command the robot's actuators held since t = 0 (what the
    robot knows of its own input: ``x_m - applied`` is its measured y, whatever the command latency)."""

    KIND: ClassVar[str] = "pose"
    header: Header
    x: np.ndarray
    applied: np.ndarray

    def fields(self) -> dict[str, Any]:
        return {"x": self.x, "a": self.applied}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> Pose:
        return cls(header, body.array("x", (2,)), body.array("a", (2,)))

    @property
    def measured_y(self) -> np.ndarray:
        """``Gamma_i y_m = x_{i,m} - int u_i`` (2,) m."""
        return self.x - self.applied


@dataclass(frozen=True)
class Command:
    """``robot/<i>/cmd``: u_i (2,) m/s, robot i's own command."""

    KIND: ClassVar[str] = "cmd"
    header: Header
    u: np.ndarray

    def fields(self) -> dict[str, Any]:
        return {"u": self.u}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> Command:
        return cls(header, body.array("u", (2,)))


_PAIR = struct.Struct("<2d")


def command_values(payload: bytes, expect: Expect) -> tuple[int, float, float]:
    """(sequence number, u_x, u_y) of a ``robot/<i>/cmd``: the values of ``decode(Command, payload,
    expect)``, which it is for anything the plain form does not hold. The plain form, the one every
    agent sends, is read here directly (the header by :func:`zenfdi.wire.codec.plain_header`, the one
    check of every message), without the message object and the numpy array: the ROS 2 adapter takes
    every robot's command at the command rate, in a thread that has just woken, where each call costs
    (docs/performance.md). Tested against ``decode`` on both sides of every check
    (tests/unit/zenfdi/wire/test_command_values.py)."""
    if len(payload) <= MAX_PAYLOAD_BYTES:
        try:
            data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except Exception:  # noqa: BLE001 - msgpack raises many unrelated types for garbage; decode says which
            data = None
        if type(data) is dict and (header := plain_header(data, Command.KIND)) is not None:
            u = data.get("u")
            if header.sender in expect.senders and type(u) is bytes and len(u) == _PAIR.size:
                ux, uy = _PAIR.unpack(u)
                if math.isfinite(ux) and math.isfinite(uy):
                    return header.seq, ux, uy
    command = decode(Command, payload, expect)  # raises, saying what was wrong
    ux, uy = command.u.tolist()
    return command.header.seq, ux, uy


@dataclass(frozen=True)
class AlarmChange:
    """``alarm/<i>``: observer i raised or cleared its alarm on ``target`` (1-based)."""

    KIND: ClassVar[str] = "alarm"
    header: Header
    target: int
    raised: bool
    residual: float  # m, ||Gamma_k r_i|| at that tick
    threshold: float  # m, mu_ik at that tick

    def fields(self) -> dict[str, Any]:
        return {"target": self.target, "raised": self.raised, "residual": self.residual, "threshold": self.threshold}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> AlarmChange:
        return cls(
            header,
            target=body.integer("target", 1, expect.count),
            raised=body.flag("raised"),
            residual=body.number("residual", low=0.0),
            threshold=body.number("threshold", low=0.0),
        )


@dataclass(frozen=True)
class LinkAlarmChange:
    """``link_alarm/<i>``: observer i's data from ``source`` (a robot's Y, or 0 for its own pose)
    became older than the age bound (raised) or fresh again (cleared); ``age`` s at that tick."""

    KIND: ClassVar[str] = "link_alarm"
    header: Header
    source: int
    raised: bool
    age: float | None  # None: never heard

    def fields(self) -> dict[str, Any]:
        return {"source": self.source, "raised": self.raised, "age": self.age}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> LinkAlarmChange:
        age = None if body.get("age") is None else body.number("age", low=0.0)
        return cls(header, source=body.integer("source", 0, expect.count), raised=body.flag("raised"), age=age)


@dataclass(frozen=True)
class AgentTelemetry:
    """``telemetry/<i>``: a batch of observer i's ticks: t (R,) s, residual and threshold (R, N) m,
    x_hat (R, N, 2) m."""

    KIND: ClassVar[str] = "telemetry"
    header: Header
    time: np.ndarray
    residual: np.ndarray
    threshold: np.ndarray
    x_hat: np.ndarray
    late_ticks: int = 0  # ticks the agent has stepped late so far (after missing their deadline)
    # (R, D) s, per in-neighbour in order: age at use of the Y used (-1: none held) and its delay
    # publish -> release; None from an agent that does not send them
    link_age: np.ndarray | None = None
    link_latency: np.ndarray | None = None

    def fields(self) -> dict[str, Any]:
        fields = {
            "late": self.late_ticks,
            "rows": len(self.time),
            "time": self.time,
            "residual": self.residual,
            "threshold": self.threshold,
            "x_hat": self.x_hat,
        }
        if self.link_age is not None and self.link_latency is not None:
            fields.update(links=self.link_age.shape[1], link_age=self.link_age, link_latency=self.link_latency)
        return fields

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> AgentTelemetry:
        rows, count = body.integer("rows", 1, MAX_BATCH_ROWS), expect.count
        link_age = link_latency = None
        if body.has("links"):
            links = body.integer("links", 0, count - 1)
            link_age, link_latency = body.array("link_age", (rows, links)), body.array("link_latency", (rows, links))
        return cls(
            header,
            time=body.array("time", (rows,)),
            residual=body.array("residual", (rows, count)),
            threshold=body.array("threshold", (rows, count)),
            x_hat=body.array("x_hat", (rows, count, 2)),
            late_ticks=body.integer("late", low=0),
            link_age=link_age,
            link_latency=link_latency,
        )


@dataclass(frozen=True)
class PlantTelemetry:
    """``plant/telemetry``: a batch of plant steps: t (R,) s, points (R, N, 2) m, heading (R, N) rad,
    command (R, N, 2) m/s held, faulty (R, N) 1 while a fault acts."""

    KIND: ClassVar[str] = "plant_telemetry"
    header: Header
    time: np.ndarray
    points: np.ndarray
    heading: np.ndarray
    command: np.ndarray
    faulty: np.ndarray

    def fields(self) -> dict[str, Any]:
        return {
            "rows": len(self.time),
            "time": self.time,
            "points": self.points,
            "heading": self.heading,
            "command": self.command,
            "faulty": self.faulty,
        }

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> PlantTelemetry:
        rows, count = body.integer("rows", 1, MAX_BATCH_ROWS), expect.count
        return cls(
            header,
            time=body.array("time", (rows,)),
            points=body.array("points", (rows, count, 2)),
            heading=body.array("heading", (rows, count)),
            command=body.array("command", (rows, count, 2)),
            faulty=body.array("faulty", (rows, count)),
        )


PLANT_EVENTS = ("command_timeout", "command_resumed")


@dataclass(frozen=True)
class PlantEvent:
    """``plant/event``: something the plant noticed about one robot (its commands stopped or resumed)."""

    KIND: ClassVar[str] = "event"
    header: Header
    what: str
    robot: int

    def fields(self) -> dict[str, Any]:
        return {"what": self.what, "robot": self.robot}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> PlantEvent:
        return cls(header, what=body.text("what", choices=PLANT_EVENTS), robot=body.integer("robot", 1, expect.count))


# --- once per run ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class AgentFinal:
    """``stats/<i>``: agent i's figures at the end of the run, validated exactly on receipt."""

    KIND: ClassVar[str] = "agent_stats"
    header: Header
    stats: AgentStats

    def fields(self) -> dict[str, Any]:
        return {"stats": self.stats.model_dump(mode="json")}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> AgentFinal:
        stats = _validated(AGENT_STATS, body.mapping("stats"), "stats")
        if stats.robot != header.sender:
            raise WireError(f"stats.robot: expected the sender {header.sender} but found {stats.robot}")
        return cls(header, stats)


@dataclass(frozen=True)
class PlantFinal:
    """``plant/stats``: the plant's figures at the end of the run, validated exactly on receipt."""

    KIND: ClassVar[str] = "plant_stats"
    header: Header
    stats: PlantStats

    def fields(self) -> dict[str, Any]:
        return {"stats": self.stats.model_dump(mode="json")}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> PlantFinal:
        return cls(header, _validated(PLANT_STATS, body.mapping("stats"), "stats"))


AGENT_STATS = TypeAdapter(AgentStats)
PLANT_STATS = TypeAdapter(PlantStats)


# --- control --------------------------------------------------------------------------------------


def _header() -> Header:
    return Header(PROCESS, 0, 0.0, 0.0)


@dataclass(frozen=True)
class Start:
    """``@ctl/start``: t = 0 of the run is at wall time ``start_wall``."""

    KIND: ClassVar[str] = "start"
    start_wall: float
    run: str
    header: Header = field(default_factory=_header)

    def fields(self) -> dict[str, Any]:
        return {"start_wall": self.start_wall, "run": self.run}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> Start:
        return cls(start_wall=body.number("start_wall", low=0.0), run=body.text("run", 64), header=header)


@dataclass(frozen=True)
class Stop:
    """``@ctl/stop``: end the run now."""

    KIND: ClassVar[str] = "stop"
    header: Header = field(default_factory=_header)

    def fields(self) -> dict[str, Any]:
        return {}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> Stop:
        return cls(header)


FAULT: TypeAdapter[Fault] = TypeAdapter(Fault)


def runtime_fault(data: Any, count: int) -> Fault:
    """A fault entry as in a scenario, for a team of ``count`` robots: the one check of a fault added or
    ended at run time, by ``zenfdi inject`` at the orchestrator and on ``@ctl/fault`` at every node."""
    fault: Fault = _validated(FAULT, data, "fault", Fault)
    if not 1 <= fault.robot <= count:
        raise WireError(f"fault.robot: expected a robot in 1..{count} but found {fault.robot}")
    block = getattr(fault, "block", None)
    if block is not None and not 1 <= block <= count:
        raise WireError(f"fault.block: expected a robot in 1..{count} but found {block}")
    return fault


@dataclass(frozen=True)
class FaultChange:
    """``@ctl/fault``: add a fault, or end one at ``end`` s."""

    KIND: ClassVar[str] = "fault"
    action: str  # add | end
    fault: Fault
    end: float | None = None
    header: Header = field(default_factory=_header)

    def fields(self) -> dict[str, Any]:
        return {"action": self.action, "fault": self.fault.model_dump(mode="json"), "end": self.end}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> FaultChange:
        action = body.text("action", choices=("add", "end"))
        fault = runtime_fault(body.mapping("fault"), expect.count)
        end = body.number("end", low=0.0) if action == "end" else None
        return cls(action=action, fault=fault, end=end, header=header)


@dataclass(frozen=True)
class LinkChange:
    """``@ctl/link``: new settings of the link ``source -> target`` from now on."""

    KIND: ClassVar[str] = "link"
    source: int
    target: int
    settings: LinkSettings
    header: Header = field(default_factory=_header)

    def fields(self) -> dict[str, Any]:
        return {"source": self.source, "target": self.target, "settings": self.settings.model_dump(mode="json")}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> LinkChange:
        settings = _validated(TypeAdapter(LinkSettings), body.mapping("settings"), "link", LinkSettings)
        return cls(
            source=body.integer("source", 1, expect.count),
            target=body.integer("target", 1, expect.count),
            settings=settings,
            header=header,
        )


@dataclass(frozen=True)
class ScenarioAnswer:
    """The answer to a query on ``@ctl/scenario``: the resolved scenario as YAML."""

    KIND: ClassVar[str] = "scenario"
    yaml: str
    header: Header = field(default_factory=_header)

    def fields(self) -> dict[str, Any]:
        return {"yaml": self.yaml}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> ScenarioAnswer:
        return cls(yaml=body.text("yaml", max_length=4_000_000), header=header)


INJECT_ACTIONS = ("fault", "end_fault", "link")


@dataclass(frozen=True)
class InjectRequest:
    """A query on ``@ctl/inject`` (``zenfdi inject``): ``fault`` or ``link`` carries a map as in a
    scenario; ``end_fault`` the index of the fault to end."""

    KIND: ClassVar[str] = "inject"
    action: str
    entry: dict[str, Any] | None = None  # fault or link map
    index: int | None = None  # end_fault
    header: Header = field(default_factory=_header)

    def fields(self) -> dict[str, Any]:
        return {"action": self.action, "entry": self.entry, "index": self.index}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> InjectRequest:
        action = body.text("action", choices=INJECT_ACTIONS)
        if action == "end_fault":
            return cls(action=action, index=body.integer("index", low=0), header=header)
        return cls(action=action, entry=body.mapping("entry"), header=header)


@dataclass(frozen=True)
class InjectAnswer:
    """The orchestrator's answer to an :class:`InjectRequest`: done or refused, in one line."""

    KIND: ClassVar[str] = "injected"
    ok: bool
    message: str
    header: Header = field(default_factory=_header)

    def fields(self) -> dict[str, Any]:
        return {"ok": self.ok, "message": self.message}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> InjectAnswer:
        return cls(ok=body.flag("ok"), message=body.text("message", 4096), header=header)


# --- recovery (docs/recovery.md) -------------------------------------------------------------------

MAX_RECOVERY_TICKS = 64  # Y a request may name (agents.recovery.max_ticks at most)
MAX_TICK = 50_000_000  # zenfdi.scenario's MAX_TICKS: no run has a later tick


def _integers(body: Body, name: str, low: int, high: int) -> list[int]:
    """A list field of 1 to :data:`MAX_RECOVERY_TICKS` exact integers in ``low..high``."""
    value = body.get(name)
    if type(value) is not list:
        raise WireError(f"{name}: expected a list of integers but found {type(value).__name__}")
    if not 1 <= len(value) <= MAX_RECOVERY_TICKS:
        raise WireError(f"{name}: expected 1 to {MAX_RECOVERY_TICKS} items but found {len(value)}")
    for item in value:
        if type(item) is not int or not low <= item <= high:
            raise WireError(f"{name}: expected integers in {low}..{high} but found {item!r:.40}")
    return value


@dataclass(frozen=True)
class RecoveryRequest:
    """``robot/<j>/ask/<i>``: robot i (the header's sender, bound to the key) asks robot j to send
    again these Y_j, by sequence number (``Y_j^s`` has ``seq = s``, published at j's tick s - 1), 1 to
    :data:`MAX_RECOVERY_TICKS` of them. Robot j sends each it still holds on ``robot/<j>/resend/<i>``
    as the very :class:`Estimate` it published."""

    KIND: ClassVar[str] = "recover"
    header: Header
    seqs: tuple[int, ...]

    def fields(self) -> dict[str, Any]:
        return {"seqs": list(self.seqs)}

    @classmethod
    def read(cls, header: Header, body: Body, expect: Expect) -> RecoveryRequest:
        return cls(header, tuple(_integers(body, "seqs", 1, MAX_TICK + 1)))
