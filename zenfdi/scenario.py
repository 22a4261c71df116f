"""Scenario schema: pydantic models, unknown keys rejected, frozen.

Units: positions in m, velocities in m/s, times in s, rates in Hz, angles in rad.
Robots are numbered 1..N in every field of a scenario.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    ValidationError,
    model_validator,
)

from zenfdi import graph as graphs
from zenfdi.errors import ScenarioError

PLANAR = 2  # n: state dimension of a robot (planar position)


def _planar(value: tuple[float, ...]) -> tuple[float, ...]:
    if len(value) != PLANAR:
        raise ValueError(f"expected a 2-vector [x, y] but found {len(value)} numbers")
    if not all(math.isfinite(v) for v in value):
        raise ValueError(f"expected finite numbers but found {list(value)}")
    return value


Vector = Annotated[tuple[float, ...], AfterValidator(_planar)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# --- robots and placement -------------------------------------------------------------------------


class UniformBox(Strict):
    """Initial positions uniform in an axis-aligned box, drawn from the scenario seed."""

    kind: Literal["uniform_box"]
    center: Vector
    size: Vector

    @model_validator(mode="after")
    def _positive(self) -> "UniformBox":
        if min(self.size) <= 0:
            raise ValueError(f"size: expected positive sides but found {list(self.size)}")
        return self


class ExplicitPositions(Strict):
    kind: Literal["explicit"]
    positions: list[Vector]


Placement = Annotated[Union[UniformBox, ExplicitPositions], Field(discriminator="kind")]


class Robots(Strict):
    count: int = Field(ge=2, le=500)
    placement: Placement
    heading: float = 0.0  # rad, initial heading of every unicycle


# --- graph ----------------------------------------------------------------------------------------


class Graph(Strict):
    """``kind: arcs`` takes ``arcs: [[j, i], ...]``: robot i receives from robot j."""

    kind: Literal["arcs", "directed_ring", "ring", "complete", "line", "star"]
    arcs: list[tuple[int, int]] | None = None
    undirected: bool = False  # with kind arcs: every arc also the other way

    @model_validator(mode="after")
    def _arcs_only_with_kind_arcs(self) -> "Graph":
        if self.kind == "arcs" and not self.arcs:
            raise ValueError("arcs: expected a list of [j, i] arcs for kind 'arcs' but found none")
        if self.kind != "arcs" and self.arcs is not None:
            raise ValueError(f"arcs: expected no arcs with kind {self.kind!r} but found {len(self.arcs)}")
        return self


# --- plant and agents -----------------------------------------------------------------------------


class Plant(Strict):
    model: Literal["single_integrator", "unicycle"] = "single_integrator"
    offset: PositiveFloat = 0.05  # m, near-identity point ahead of a unicycle's axle
    rate: PositiveFloat = 200.0  # Hz, integration and pose publication
    measurement_noise: NonNegativeFloat = 0.05  # m, bound nu_bar on ||nu_i||
    model_uncertainty: NonNegativeFloat = 0.05  # m/s, bound eta_bar on ||eta_i||
    command_timeout: PositiveFloat = 0.5  # s without a command before the plant stops a robot


class Agents(Strict):
    rate: PositiveFloat = 50.0  # Hz
    k_o: PositiveFloat = 2.0  # observer gain (7)
    k_c: PositiveFloat = 1.3  # control gain (14)


# --- task -----------------------------------------------------------------------------------------


class ConstantCentroid(Strict):
    kind: Literal["constant"]
    position: Vector


class SinusoidCentroid(Strict):
    """``center + velocity t + amplitude * sin(omega t + phase)`` (element-wise)."""

    kind: Literal["sinusoid"]
    center: Vector
    velocity: Vector = (0.0, 0.0)
    amplitude: Vector
    omega: float  # rad/s
    phase: float = 0.0


class TrapezoidCentroid(Strict):
    """Straight line from ``start`` to ``end`` with a trapezoidal speed profile."""

    kind: Literal["trapezoid"]
    start: Vector
    end: Vector
    t_start: NonNegativeFloat = 0.0
    duration: PositiveFloat
    ramp: PositiveFloat  # s of constant acceleration at each end

    @model_validator(mode="after")
    def _ramps_fit(self) -> "TrapezoidCentroid":
        if 2 * self.ramp > self.duration:
            raise ValueError(f"ramp: expected at most duration/2 = {self.duration / 2} but found {self.ramp}")
        return self


class WaypointCentroid(Strict):
    """Piecewise-linear centroid through ``[t, x, y]`` points (times strictly increasing)."""

    kind: Literal["waypoints"]
    points: list[tuple[float, float, float]]

    @model_validator(mode="after")
    def _increasing(self) -> "WaypointCentroid":
        times = [p[0] for p in self.points]
        if len(times) < 2 or any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"points: expected at least 2 points with increasing times but found times {times}")
        return self


Centroid = Annotated[
    Union[ConstantCentroid, SinusoidCentroid, TrapezoidCentroid, WaypointCentroid],
    Field(discriminator="kind"),
]


class LineFormation(Strict):
    kind: Literal["line"]
    t: NonNegativeFloat = 0.0  # s, time from which this formation is commanded
    spacing: PositiveFloat  # m between consecutive robots
    direction: Vector = (1.0, 0.0)


class CircleFormation(Strict):
    kind: Literal["circle"]
    t: NonNegativeFloat = 0.0
    radius: PositiveFloat  # m


class OffsetFormation(Strict):
    """Explicit positions relative to the centroid, one per robot."""

    kind: Literal["offsets"]
    t: NonNegativeFloat = 0.0
    offsets: list[Vector]


Formation = Annotated[Union[LineFormation, CircleFormation, OffsetFormation], Field(discriminator="kind")]


class Task(Strict):
    centroid: Centroid
    formation: list[Formation]

    @model_validator(mode="after")
    def _stages_ordered(self) -> "Task":
        times = [stage.t for stage in self.formation]
        if not times or times[0] != 0.0 or any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"formation: expected stages starting at t=0 with increasing t but found {times}")
        return self


# --- faults ---------------------------------------------------------------------------------------


class FaultWindow(Strict):
    robot: int
    start: NonNegativeFloat  # s
    end: PositiveFloat | None = None  # s; None: lasts to the end of the run

    @model_validator(mode="after")
    def _window(self) -> "FaultWindow":
        if self.end is not None and self.end <= self.start:
            raise ValueError(f"end: expected a time after start={self.start} but found {self.end}")
        return self


class AdditiveFault(FaultWindow):
    """Constant additive actuator fault ``phi`` (m/s) in (1)."""

    kind: Literal["additive"]
    vector: Vector


class StopFault(FaultWindow):
    """The robot does not move: null input, ``phi = -u``."""

    kind: Literal["stop"]


class RampFault(FaultWindow):
    """Drift: ``phi(t) = rate (t - start)``, rate in m/s^2."""

    kind: Literal["ramp"]
    rate: Vector


class IntermittentFault(FaultWindow):
    """Additive ``vector`` during the first ``on`` s of every ``period`` s from start."""

    kind: Literal["intermittent"]
    vector: Vector
    period: PositiveFloat
    on: PositiveFloat

    @model_validator(mode="after")
    def _duty(self) -> "IntermittentFault":
        if self.on >= self.period:
            raise ValueError(f"on: expected less than period={self.period} but found {self.on}")
        return self


class EffectivenessFault(FaultWindow):
    """Loss of effectiveness: the robot moves with ``factor u`` (0 <= factor < 1), i.e. ``phi = (factor - 1) u``."""

    kind: Literal["effectiveness"]
    factor: float = Field(ge=0.0, lt=1.0)


class PoseBiasFault(FaultWindow):
    """Measurement fault: the robot's measured pose is off by ``vector`` m."""

    kind: Literal["pose_bias"]
    vector: Vector


class FrozenPoseFault(FaultWindow):
    """Measurement fault: the robot's measured pose stays what it was at the fault's start."""

    kind: Literal["frozen_pose"]


class FrozenYFault(FaultWindow):
    """Message fault: the agent keeps publishing the Y it had at the fault's start."""

    kind: Literal["frozen_y"]


class BiasedYFault(FaultWindow):
    """Message fault: the agent adds ``vector`` m to block ``block`` (a robot) of the Y it publishes."""

    kind: Literal["biased_y"]
    vector: Vector
    block: int


class SilentFault(FaultWindow):
    """Message fault: the agent stops publishing Y (it still commands its robot)."""

    kind: Literal["silent"]


Fault = Annotated[
    Union[
        AdditiveFault, StopFault, RampFault, IntermittentFault, EffectivenessFault,
        PoseBiasFault, FrozenPoseFault, FrozenYFault, BiasedYFault, SilentFault,
    ],
    Field(discriminator="kind"),
]
ACTUATOR_FAULTS = ("additive", "stop", "ramp", "intermittent", "effectiveness")
MEASUREMENT_FAULTS = ("pose_bias", "frozen_pose")
MESSAGE_FAULTS = ("frozen_y", "biased_y", "silent")


# --- network impairments --------------------------------------------------------------------------


class Jitter(Strict):
    """Random extra delay per message: ``uniform`` on [0, scale], ``exponential`` with mean scale,
    ``normal`` |N(0, scale)| (half-normal)."""

    kind: Literal["none", "uniform", "exponential", "normal"] = "none"
    scale: NonNegativeFloat = 0.0  # s


class BurstLoss(Strict):
    """Gilbert-Elliott: a two-state Markov chain per link, stepped once per message."""

    p_good_to_bad: float = Field(ge=0.0, le=1.0)
    p_bad_to_good: float = Field(gt=0.0, le=1.0)
    loss_good: float = Field(default=0.0, ge=0.0, le=1.0)
    loss_bad: float = Field(default=1.0, ge=0.0, le=1.0)


class LinkSettings(Strict):
    """Impairment of one directed link j -> i, applied at the receiver i."""

    delay: NonNegativeFloat = 0.0  # s, fixed
    jitter: Jitter = Jitter()
    loss: float = Field(default=0.0, ge=0.0, le=1.0)  # Bernoulli, per message
    burst: BurstLoss | None = None  # Gilbert-Elliott, on top of loss
    duplicate: float = Field(default=0.0, ge=0.0, le=1.0)  # probability a message is delivered twice
    reorder: float = Field(default=0.0, ge=0.0, le=1.0)  # probability a message is held back...
    reorder_delay: NonNegativeFloat = 0.05  # s ...by this much more, so that later ones overtake it

    def impaired(self) -> bool:
        return bool(self.delay or self.jitter.scale or self.loss or self.burst or self.duplicate or self.reorder)


class LinkOverride(LinkSettings):
    source: int = Field(alias="from")
    target: int = Field(alias="to")
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class LinkDown(Strict):
    source: int = Field(alias="from")
    target: int = Field(alias="to")
    start: NonNegativeFloat
    end: PositiveFloat | None = None
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class Partition(Strict):
    """Robots in different groups cannot hear each other between start and end (both ways)."""

    groups: list[list[int]]
    start: NonNegativeFloat
    end: PositiveFloat | None = None


class SwitchingArc(Strict):
    """An arc [j, i] present only during the listed [start, end] windows (absent otherwise)."""

    arc: tuple[int, int]
    present: list[tuple[float, float]]


class Network(Strict):
    default: LinkSettings = LinkSettings()
    links: list[LinkOverride] = []
    down: list[LinkDown] = []
    partitions: list[Partition] = []
    switching: list[SwitchingArc] = []
    neighbour_timeout: PositiveFloat | None = None  # s: leave out of r_i a Y_j older than this

    def settings(self, source: int, target: int) -> LinkSettings:
        for override in self.links:
            if override.source == source and override.target == target:
                return LinkSettings(**override.model_dump(exclude={"source", "target"}))
        return self.default


# --- thresholds and emulator ----------------------------------------------------------------------


class Thresholds(Strict):
    mode: Literal["paper", "exact", "calibrated"] = "exact"
    initial_error_bound: PositiveFloat | None = None  # m, y_bar_0; None: from the placement
    calibration: str | None = None  # path of the calibration file (relative to the scenario file)
    clear_hold: NonNegativeFloat = 1.0  # s below the threshold before an alarm clears


class Emulator(Strict):
    on_agent_loss: Literal["continue", "stop"] = "continue"
    telemetry_every: int = Field(default=5, ge=1)  # ticks per telemetry batch
    start_delay: PositiveFloat = 0.5  # s between the start message and t = 0
    # aligned: every agent ticks at t = n dt; staggered: robot i at n dt + (i-1) dt / N, so that N
    # processes on few cores do not all wake at once (robots' clocks are never aligned anyway)
    tick_phase: Literal["aligned", "staggered"] = "aligned"


class Scenario(Strict):
    name: str
    seed: int = Field(default=0, ge=0)
    duration: PositiveFloat
    robots: Robots
    graph: Graph
    plant: Plant = Plant()
    agents: Agents = Agents()
    task: Task
    faults: list[Fault] = []
    thresholds: Thresholds = Thresholds()
    network: Network = Network()
    emulator: Emulator = Emulator()

    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        count = self.robots.count
        if isinstance(self.robots.placement, ExplicitPositions) and len(self.robots.placement.positions) != count:
            raise ValueError(
                f"robots.placement.positions: expected {count} positions but found {len(self.robots.placement.positions)}"
            )
        for index, stage in enumerate(self.task.formation):
            if isinstance(stage, OffsetFormation) and len(stage.offsets) != count:
                raise ValueError(f"task.formation.{index}.offsets: expected {count} offsets but found {len(stage.offsets)}")
        for index, fault in enumerate(self.faults):
            if not 1 <= fault.robot <= count:
                raise ValueError(f"faults.{index}.robot: expected a robot in 1..{count} but found {fault.robot}")
        for index, fault in enumerate(self.faults):
            if isinstance(fault, BiasedYFault) and not 1 <= fault.block <= count:
                raise ValueError(f"faults.{index}.block: expected a robot in 1..{count} but found {fault.block}")
        robots = range(1, count + 1)
        for name, entries in (("links", self.network.links), ("down", self.network.down)):
            for index, entry in enumerate(entries):
                if entry.source not in robots or entry.target not in robots or entry.source == entry.target:
                    raise ValueError(f"network.{name}.{index}: expected two different robots in 1..{count} but found "
                                     f"from {entry.source} to {entry.target}")
        for index, partition in enumerate(self.network.partitions):
            members = [r for group in partition.groups for r in group]
            if len(partition.groups) < 2 or any(r not in robots for r in members) or len(set(members)) != len(members):
                raise ValueError(f"network.partitions.{index}.groups: expected two or more disjoint groups of robots in "
                                 f"1..{count} but found {partition.groups}")
        for index, switching in enumerate(self.network.switching):
            j, i = switching.arc
            if j not in robots or i not in robots or i == j:
                raise ValueError(f"network.switching.{index}.arc: expected two different robots in 1..{count} but found [{j}, {i}]")
        for index, (j, i) in enumerate(self.graph.arcs or []):
            if not (1 <= j <= count and 1 <= i <= count) or i == j:
                raise ValueError(f"graph.arcs.{index}: expected two different robots in 1..{count} but found [{j}, {i}]")
        ratio = self.plant.rate / self.agents.rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"plant.rate: expected a whole multiple of agents.rate={self.agents.rate} but found {self.plant.rate}"
            )
        if self.thresholds.mode == "calibrated" and not self.thresholds.calibration:
            raise ValueError("thresholds.calibration: expected a calibration file for mode 'calibrated' but found none")
        graphs.check_strongly_connected(self.adjacency())
        return self

    # derived quantities, computed from the frozen fields

    def arcs(self) -> list[tuple[int, int]]:
        if self.graph.kind == "arcs":
            arcs = [tuple(a) for a in self.graph.arcs or []]
            return graphs.both_ways(arcs) if self.graph.undirected else arcs  # type: ignore[arg-type]
        return graphs.named_arcs(self.graph.kind, self.robots.count)

    def adjacency(self) -> np.ndarray:
        """The base graph, which the observer's convergence (and the thresholds) are about."""
        return graphs.adjacency(self.arcs(), self.robots.count)

    def listened_arcs(self) -> list[tuple[int, int]]:
        """Base arcs plus switching ones: the y keys an agent subscribes to."""
        arcs = list(self.arcs())
        for switching in self.network.switching:
            arc = tuple(switching.arc)
            if arc not in arcs:
                arcs.append(arc)  # type: ignore[arg-type]
        return arcs

    @property
    def agent_dt(self) -> float:
        return 1.0 / self.agents.rate

    @property
    def plant_dt(self) -> float:
        return 1.0 / self.plant.rate

    @property
    def plant_steps_per_tick(self) -> int:
        return int(round(self.plant.rate / self.agents.rate))

    @property
    def ticks(self) -> int:
        """Number of agent ticks in the run: t = 0, dt, ..., < duration."""
        return int(math.floor(self.duration * self.agents.rate + 1e-9))

    def initial_error_bound(self) -> float:
        """``y_bar_0 >= ||y~^k(0)||``: sqrt((N-1)(D + nu)^2 + nu^2), D the placement's diameter."""
        if self.thresholds.initial_error_bound is not None:
            return self.thresholds.initial_error_bound
        placement = self.robots.placement
        if isinstance(placement, UniformBox):
            diameter = math.hypot(*placement.size)
        else:
            points = np.asarray(placement.positions)
            diameter = float(np.max(np.linalg.norm(points[:, None] - points[None], axis=-1)))
        noise = self.plant.measurement_noise
        return math.sqrt((self.robots.count - 1) * (diameter + noise) ** 2 + noise**2)

    def initial_positions(self) -> np.ndarray:
        """(N, 2) m: true initial positions of the controlled points, drawn from the seed."""
        placement = self.robots.placement
        if isinstance(placement, ExplicitPositions):
            return np.asarray(placement.positions, dtype=float)
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(0,)))
        low = np.asarray(placement.center) - np.asarray(placement.size) / 2
        return low + rng.random((self.robots.count, PLANAR)) * np.asarray(placement.size)

    def calibration_path(self) -> Path | None:
        return Path(self.thresholds.calibration) if self.thresholds.calibration else None


# --- loading --------------------------------------------------------------------------------------


def describe_validation_error(error: ValidationError) -> str:
    first = error.errors()[0]
    location = ".".join(str(part) for part in first["loc"] if not str(part).startswith("function-after"))
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        return f"{location}: unknown key (expected one of the documented fields)"
    if first["type"] == "missing":
        return f"{location}: expected a value but found none"
    found = first.get("input")
    if "found" in message or isinstance(found, dict):
        return f"{location}: {message}" if location else message
    return f"{location}: {message}, found {found!r}" if location else f"{message}, found {found!r}"


def read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the file ({exc.strerror})") from exc
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: expected YAML but the parser said: {str(exc).splitlines()[0]}") from exc
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: expected a mapping at the top level but found {type(data).__name__}")
    return data


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """Copy of ``data`` with ``a.b.0.c`` set to ``value`` (list indices allowed)."""
    out = copy.deepcopy(data)
    node: Any = out
    parts = dotted.split(".")
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(f"{dotted}: expected an index below {len(node)} at {part!r}")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise ScenarioError(f"{dotted}: expected a mapping or list at {part!r} but found {type(node).__name__}")
    return out


def scenario_from_dict(data: dict[str, Any], base_dir: Path | None = None) -> Scenario:
    data = copy.deepcopy(data)
    thresholds = data.get("thresholds")
    if base_dir is not None and isinstance(thresholds, dict) and isinstance(thresholds.get("calibration"), str):
        calibration = Path(thresholds["calibration"])
        if not calibration.is_absolute():
            thresholds["calibration"] = str((base_dir / calibration).resolve())
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(describe_validation_error(exc)) from None


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read, override (dotted keys) and validate a scenario file."""
    path = Path(path)
    data = read_yaml(path)
    for dotted, value in (overrides or {}).items():
        data = set_dotted(data, dotted, value)
    return scenario_from_dict(data, base_dir=path.parent)


def scenario_to_yaml(scenario: Scenario) -> str:
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)


def scenario_from_yaml(text: str) -> Scenario:
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario: expected a mapping but found {type(data).__name__}")
    return scenario_from_dict(data)
