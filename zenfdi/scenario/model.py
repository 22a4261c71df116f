"""The scenario: team, graph, plant, agents, task, faults, thresholds, network and emulator settings.

Units: positions in m, velocities in m/s, times in s, rates in Hz, angles in rad. Robots are
numbered 1..N in every field of a scenario.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Literal, get_args

import numpy as np
from pydantic import Field, StrictBool, StrictInt, model_validator

from zenfdi import graph as graphs
from zenfdi.scenario.accommodation import Accommodation
from zenfdi.scenario.base import (
    MAX_AGENT_RATE,
    MAX_DELAY,
    MAX_DURATION,
    MAX_LENGTH,
    MAX_PLANT_RATE,
    MAX_ROBOTS,
    MAX_TICKS,
    VECTOR_LIMIT,
    Strict,
    Vector,
)
from zenfdi.scenario.faults import BiasedYFault, Fault
from zenfdi.scenario.impairments import LinkDown, LinkOverride, Network
from zenfdi.scenario.recovery import Recovery
from zenfdi.scenario.ros2 import Ros2, Ros2Team, check_ros2, robot_topics

Length = Annotated[float, Field(gt=0.0, le=MAX_LENGTH)]  # m (or m/s): positive and of a robot team's size
Time = Annotated[float, Field(ge=0.0, le=MAX_DURATION)]  # s

# --- robots and placement -------------------------------------------------------------------------


class UniformBox(Strict):
    """Initial positions uniform in an axis-aligned box, drawn from the scenario seed."""

    kind: Literal["uniform_box"]
    center: Vector
    size: Vector

    @model_validator(mode="after")
    def _positive(self) -> UniformBox:
        if min(self.size) <= 0:
            raise ValueError(f"size: expected positive sides but found {list(self.size)}")
        return self


class ExplicitPositions(Strict):
    """Initial positions given one by one."""

    kind: Literal["explicit"]
    positions: list[Vector]


Placement = Annotated[UniformBox | ExplicitPositions, Field(discriminator="kind")]


class Robots(Strict):
    """The team: how many robots, where they start, their initial heading."""

    count: StrictInt = Field(ge=2, le=MAX_ROBOTS)
    placement: Placement
    heading: float = 0.0  # rad, initial heading of every unicycle


# --- graph ----------------------------------------------------------------------------------------


class Graph(Strict):
    """``kind: arcs`` takes ``arcs: [[j, i], ...]``: robot i receives from robot j."""

    kind: Literal["arcs", "directed_ring", "ring", "complete", "line", "star"]
    arcs: list[tuple[StrictInt, StrictInt]] | None = None
    undirected: StrictBool = False  # with kind arcs: every arc also the other way

    @model_validator(mode="after")
    def _arcs_only_with_kind_arcs(self) -> Graph:
        if self.kind == "arcs" and not self.arcs:
            raise ValueError("arcs: expected a list of [j, i] arcs for kind 'arcs' but found none")
        if self.kind != "arcs" and self.arcs is not None:
            raise ValueError(f"arcs: expected no arcs with kind {self.kind!r} but found {len(self.arcs)}")
        return self


# --- plant and agents -----------------------------------------------------------------------------


class Plant(Strict):
    """The plant: robot model, integration rate, noise bounds and which poses it sends."""

    # emulated: the plant process; ros2: a real team (or a simulation) over ROS 2, through the adapter
    kind: Literal["emulated", "ros2"] = "emulated"
    team: Ros2Team = Ros2Team()  # the ros2 team's topics (zenfdi/scenario/ros2.py)
    model: Literal["single_integrator", "unicycle"] = "single_integrator"
    offset: Length = 0.05  # m, near-identity point ahead of a unicycle's axle
    rate: float = Field(default=200.0, gt=0.0, le=MAX_PLANT_RATE)  # Hz, integration
    # which poses the plant process sends: "ticks", those stamped on the agents' tick grid (the ones an
    # agent uses: the newest at or before its tick), as the lockstep runner hands them over; "steps",
    # one after every plant step (plant.rate / agents.rate times the messages, for a late agent to
    # fall back on a pose younger than a whole period)
    poses: Literal["ticks", "steps"] = "ticks"
    measurement_noise: float = Field(default=0.05, ge=0.0, le=MAX_LENGTH)  # m, bound nu_bar on ||nu_i||
    model_uncertainty: float = Field(default=0.05, ge=0.0, le=MAX_LENGTH)  # m/s, bound eta_bar on ||eta_i||
    command_timeout: float = Field(default=0.5, gt=0.0, le=MAX_DURATION)  # s without a command: the robot stops


class Agents(Strict):
    """The agents: tick rate, observer and control gains, how they receive."""

    rate: float = Field(default=50.0, gt=0.0, le=MAX_AGENT_RATE)  # Hz
    k_o: float = Field(default=2.0, gt=0.0, le=1.0e4)  # observer gain (7), 1/s
    k_c: float = Field(default=1.3, gt=0.0, le=1.0e4)  # control gain (14), 1/s
    # newest: use each neighbour's newest Y (the paper's observer); fixed_lag: use the Y published exactly
    # max_age before, holding fresher ones back, so that every delay becomes the same constant lag
    # (docs/math.md, "fixed-lag reception"); auto (the default): fixed_lag where links are delayed and the
    # exact thresholds are age-aware, else newest (:func:`auto_reception`). A loaded scenario holds the choice.
    reception: Literal["auto", "newest", "fixed_lag"] = "auto"
    recovery: Recovery = Recovery()  # ask a sender again for a missed Y (docs/recovery.md)

    @model_validator(mode="after")
    def _recovery_needs_fixed_lag(self) -> Agents:
        if self.recovery.enabled and self.reception == "newest":
            raise ValueError(
                "recovery.enabled: expected reception fixed_lag (or auto on delayed links; newest-message "
                "reception never uses an older Y, so nothing recovered would be used) but found reception "
                f"{self.reception}"
            )
        return self


AUTO_RECEPTION_WHY = (
    "it keeps the exact thresholds proven and detects both paper faults at every delay, where "
    "newest-message reception detects neither at 100 ms (docs/thresholds.md)"
)


def delayed(network: Network) -> bool:
    """Some link holds messages back: a fixed delay, jitter or reordering."""
    links = [network.default, *network.links]
    return any(link.delay > 0 or link.jitter.scale > 0 or link.reorder > 0 for link in links)


def steady(network: Network) -> bool:
    """Every link delivers every message at its own constant lag: no loss (Bernoulli or burst), no jitter,
    no reordering, no cut and no partition. There a lag window buys nothing and delays detection, so
    ``lag_window: auto`` is 0 (duplicates do not matter: a playout buffer holds each Y once)."""
    links = [network.default, *network.links]
    varying = any(
        link.loss > 0 or link.burst is not None or link.jitter.scale > 0 or link.reorder > 0 for link in links
    )
    return not varying and not network.down and not network.partitions


AUTO_WINDOW_WHY = "every link delivers at a constant lag, where a lag window only delays detection (docs/thresholds.md)"


def auto_reception(mode: str, max_age: object, network: Network) -> Literal["newest", "fixed_lag"]:
    """What ``reception: auto`` becomes: ``fixed_lag`` for the age-aware exact thresholds on delayed
    links (:data:`AUTO_RECEPTION_WHY`), ``newest`` (the paper's observer) otherwise."""
    return "fixed_lag" if mode == "exact" and max_age != "off" and delayed(network) else "newest"


# --- task -----------------------------------------------------------------------------------------


class ConstantCentroid(Strict):
    """A centroid that stays put."""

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
    t_start: Time = 0.0
    duration: float = Field(gt=0.0, le=MAX_DURATION)
    ramp: float = Field(gt=0.0, le=MAX_DURATION)  # s of constant acceleration at each end

    @model_validator(mode="after")
    def _ramps_fit(self) -> TrapezoidCentroid:
        if 2 * self.ramp > self.duration:
            raise ValueError(f"ramp: expected at most duration/2 = {self.duration / 2} but found {self.ramp}")
        return self


class WaypointCentroid(Strict):
    """Piecewise-linear centroid through ``[t, x, y]`` points (times strictly increasing)."""

    kind: Literal["waypoints"]
    points: list[tuple[float, float, float]]

    @model_validator(mode="after")
    def _increasing(self) -> WaypointCentroid:
        for t, x, y in self.points:
            if not (0.0 <= t <= MAX_DURATION and abs(x) <= VECTOR_LIMIT and abs(y) <= VECTOR_LIMIT):
                raise ValueError(
                    f"points: expected [t, x, y] with 0 <= t <= {MAX_DURATION:g} s and |x|, |y| <= {VECTOR_LIMIT:g} m "
                    f"but found {[t, x, y]}"
                )
        times = [p[0] for p in self.points]
        if len(times) < 2 or any(b <= a for a, b in itertools.pairwise(times)):
            raise ValueError(f"points: expected at least 2 points with increasing times but found times {times}")
        return self


Centroid = Annotated[
    ConstantCentroid | SinusoidCentroid | TrapezoidCentroid | WaypointCentroid,
    Field(discriminator="kind"),
]


class LineFormation(Strict):
    """Robots on a line, ``spacing`` m apart, from time ``t``."""

    kind: Literal["line"]
    t: Time = 0.0  # s, time from which this formation is commanded
    spacing: Length  # m between consecutive robots
    direction: Vector = (1.0, 0.0)


class CircleFormation(Strict):
    """Robots evenly on a circle of ``radius`` m, from time ``t``."""

    kind: Literal["circle"]
    t: Time = 0.0
    radius: Length  # m


class OffsetFormation(Strict):
    """Explicit positions relative to the centroid, one per robot."""

    kind: Literal["offsets"]
    t: Time = 0.0
    offsets: list[Vector]


Formation = Annotated[LineFormation | CircleFormation | OffsetFormation, Field(discriminator="kind")]


class Task(Strict):
    """The team's task (11)-(13): a centroid and the formation stages."""

    centroid: Centroid
    formation: list[Formation]

    @model_validator(mode="after")
    def _stages_ordered(self) -> Task:
        times = [stage.t for stage in self.formation]
        if not times or times[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(times)):
            raise ValueError(f"formation: expected stages starting at t=0 with increasing t but found {times}")
        return self


# --- thresholds and emulator ----------------------------------------------------------------------


ThresholdMode = Literal["paper", "exact", "calibrated"]
THRESHOLD_MODES: tuple[str, ...] = get_args(ThresholdMode)


class Thresholds(Strict):
    """How the adaptive thresholds are built: the mode, the age bound, y_bar_0, the calibration file."""

    mode: ThresholdMode = "exact"
    # s, the bound on the age of any neighbour's Y an agent uses (docs/math.md, "The observer as it runs"):
    # "auto" derives it from the scenario, "off" assumes instant communication (continuous time)
    max_age: Literal["auto", "off"] | Annotated[float, Field(gt=0.0, le=MAX_DELAY)] = "auto"
    # s, with fixed-lag reception: the lag window K dt above the base lag within which a late or lost Y
    # keeps the guarantee (docs/math.md, "the lag window"); "auto": 0 where every link delivers at a
    # constant lag (no loss, jitter, reordering or cut: a window would only delay detection, by up to 2x,
    # docs/thresholds.md), else the widest whose loop gain is at most 1/2 (the widest admissible flags nothing)
    lag_window: Literal["auto"] | Annotated[float, Field(ge=0.0, le=MAX_DELAY)] = "auto"
    # proven thresholds are (1 + reentry_margin) times the bound: a violation of the age bound is
    # absorbed, and the guarantee comes back, once its error term is below the margin (docs/math.md,
    # "a guarantee that comes back"); 0: lost for good at the first violation
    reentry_margin: float = Field(default=0.0, ge=0.0, le=10.0)
    initial_error_bound: Length | None = None  # m, y_bar_0; None: from the placement
    calibration: str | None = None  # path of the calibration file (relative to the scenario file)
    clear_hold: Time = 1.0  # s below the threshold before an alarm clears


class Emulator(Strict):
    """How the emulator runs: what an agent's loss does, telemetry, the start, tick staggering."""

    on_agent_loss: Literal["continue", "stop"] = "continue"
    # agent ticks per telemetry batch (each robot's batches are offset by its number, so that the team's
    # do not all leave on the same tick)
    telemetry_every: StrictInt = Field(default=5, ge=1, le=10_000)
    start_delay: float = Field(default=0.5, gt=0.0, le=MAX_DELAY)  # s between the start message and t = 0
    # staggered: the robots tick one after the other in the graph's Cuthill-McKee order, a step of at
    # most 1 ms apart and over at most 3/4 of the period (agents/process.py, tick_phases), so that N
    # processes on few cores do not all wake at once (robots' clocks are never aligned anyway) and every
    # Y still has at least half a period to reach its receiver; aligned: every agent at t = n dt (all
    # wake together: a message waits for its receiver to be scheduled)
    tick_phase: Literal["aligned", "staggered"] = "staggered"


class Outputs(Strict):
    """What a run writes besides its results layout (a campaign sets ``outputs.mcap: false`` to skip it)."""

    mcap: bool = True  # run.mcap, the run's Foxglove recording (docs/foxglove.md)


# --- the scenario ---------------------------------------------------------------------------------


class Scenario(Strict):
    """A whole scenario: team, graph, plant, agents, task, thresholds, faults, network, emulator."""

    name: str = Field(min_length=1, max_length=64, pattern=r"^[^\x00-\x1f/\\]+$")  # printable, no path separator
    seed: StrictInt = Field(default=0, ge=0, le=2**63 - 1)
    duration: float = Field(gt=0.0, le=MAX_DURATION)  # s
    robots: Robots
    graph: Graph
    plant: Plant = Plant()
    agents: Agents = Agents()
    task: Task
    faults: list[Fault] = []
    thresholds: Thresholds = Thresholds()
    network: Network = Network()
    emulator: Emulator = Emulator()
    ros2: Ros2 = Ros2()
    accommodation: Accommodation = Accommodation()
    outputs: Outputs = Outputs()

    @model_validator(mode="before")
    @classmethod
    def _resolve_reception(cls, data: object) -> object:
        """``agents.reception: auto`` becomes the reception it stands for (:func:`auto_reception`)."""
        if not isinstance(data, dict):
            return data
        agents = data.get("agents", {})
        given = agents.reception if isinstance(agents, Agents) else (agents or {}).get("reception", "auto")
        if given != "auto":
            return data
        thresholds = data.get("thresholds", {})
        network = data.get("network", {})
        try:
            thresholds = thresholds if isinstance(thresholds, Thresholds) else Thresholds.model_validate(thresholds)
            network = network if isinstance(network, Network) else Network.model_validate(network)
        except ValueError:
            return data  # the validation of the fields themselves says what is wrong
        chosen = auto_reception(thresholds.mode, thresholds.max_age, network)
        if isinstance(agents, Agents):
            agents = agents.model_copy(update={"reception": chosen})
        else:
            agents = {**(agents or {}), "reception": chosen}
        return {**data, "agents": agents}

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        _check_team_sizes(self)
        check_ros2(self.ros2)
        if self.plant.kind == "ros2":
            robot_topics(self.plant.team, self.robots.count)
        _check_robot_references(self)
        _check_rates(self)
        ratio = self.plant.rate / self.agents.rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"plant.rate: expected a whole multiple of agents.rate={self.agents.rate} but found {self.plant.rate}"
            )
        if self.thresholds.mode == "calibrated" and not self.thresholds.calibration:
            raise ValueError("thresholds.calibration: expected a calibration file for mode 'calibrated' but found none")
        graphs.check_strongly_connected(self.adjacency())
        _check_accommodation(self)
        return self

    # derived quantities, computed from the frozen fields

    def arcs(self) -> list[tuple[int, int]]:
        if self.graph.kind == "arcs":
            arcs = [(j, i) for j, i in self.graph.arcs or []]
            return graphs.both_ways(arcs) if self.graph.undirected else arcs
        return graphs.named_arcs(self.graph.kind, self.robots.count)

    def adjacency(self) -> np.ndarray:
        """The base graph, which the observer's convergence (and the thresholds) are about."""
        return graphs.adjacency(self.arcs(), self.robots.count)

    def listened_arcs(self) -> list[tuple[int, int]]:
        """Base arcs plus switching ones: the y keys an agent subscribes to."""
        arcs = list(self.arcs())
        for switching in self.network.switching:
            arc = (switching.arc[0], switching.arc[1])
            if arc not in arcs:
                arcs.append(arc)
        return arcs

    def in_neighbours(self, robot: int) -> list[int]:
        """Robots (1-based) that ``robot`` listens to, base and switching arcs, sorted."""
        return sorted({j for j, i in self.listened_arcs() if i == robot})

    @property
    def agent_dt(self) -> float:
        return 1.0 / self.agents.rate

    @property
    def plant_dt(self) -> float:
        return 1.0 / self.plant.rate

    @property
    def plant_steps_per_tick(self) -> int:
        return round(self.plant.rate / self.agents.rate)

    @property
    def ros2_adapter(self) -> bool:
        """Whether a run has the ROS 2 adapter (asked for, or the plant is a ROS 2 team)."""
        return self.ros2.enabled or self.plant.kind == "ros2"

    @property
    def ticks(self) -> int:
        """Number of agent ticks in the run: t = 0, dt, ..., < duration."""
        return math.floor(self.duration * self.agents.rate + 1e-9)

    def calibration_path(self) -> Path | None:
        return Path(self.thresholds.calibration) if self.thresholds.calibration else None


def _check_rates(scenario: Scenario) -> None:
    """The tick count stays countable, and the Euler step of the observer stays stable and positive
    (``k_o dt (d_max + 1) <= 1``, which the thresholds' analysis assumes: docs/math.md)."""
    if scenario.ticks > MAX_TICKS:
        raise ValueError(
            f"duration: expected at most {MAX_TICKS} agent ticks (duration x agents.rate) but found {scenario.ticks}"
        )
    if scenario.ticks < 1:
        raise ValueError(
            f"duration: expected at least one agent period ({scenario.agent_dt:g} s) but found {scenario.duration}"
        )
    degree = int(scenario.adjacency().sum(axis=1).max())
    slowest = scenario.agents.k_o * (degree + 1)
    if scenario.agents.rate < slowest - 1e-9:
        raise ValueError(
            f"agents.rate: expected at least k_o (largest in-degree + 1) = {slowest:g} Hz, for the observer's Euler "
            f"step to stay stable, but found {scenario.agents.rate:g}"
        )


def _check_team_sizes(scenario: Scenario) -> None:
    count = scenario.robots.count
    placement = scenario.robots.placement
    if isinstance(placement, ExplicitPositions) and len(placement.positions) != count:
        raise ValueError(f"robots.placement.positions: expected {count} positions but found {len(placement.positions)}")
    for index, stage in enumerate(scenario.task.formation):
        if isinstance(stage, OffsetFormation) and len(stage.offsets) != count:
            raise ValueError(f"task.formation.{index}.offsets: expected {count} offsets but found {len(stage.offsets)}")


def _check_robot_references(scenario: Scenario) -> None:
    """Every robot a fault, a link or an arc names exists."""
    count = scenario.robots.count
    robots = range(1, count + 1)
    for index, fault in enumerate(scenario.faults):
        if fault.robot not in robots:
            raise ValueError(f"faults.{index}.robot: expected a robot in 1..{count} but found {fault.robot}")
    for index, fault in enumerate(scenario.faults):
        if isinstance(fault, BiasedYFault) and fault.block not in robots:
            raise ValueError(f"faults.{index}.block: expected a robot in 1..{count} but found {fault.block}")
    network = scenario.network
    endpoints: tuple[tuple[str, Sequence[LinkOverride | LinkDown]], ...] = (
        ("links", network.links),
        ("down", network.down),
    )
    for name, entries in endpoints:
        for index, entry in enumerate(entries):
            if entry.source not in robots or entry.target not in robots or entry.source == entry.target:
                raise ValueError(
                    f"network.{name}.{index}: expected two different robots in 1..{count} but found "
                    f"from {entry.source} to {entry.target}"
                )
    for index, partition in enumerate(network.partitions):
        members = [r for group in partition.groups for r in group]
        if len(partition.groups) < 2 or any(r not in robots for r in members) or len(set(members)) != len(members):
            raise ValueError(
                f"network.partitions.{index}.groups: expected two or more disjoint groups of robots in "
                f"1..{count} but found {partition.groups}"
            )
    for index, switching in enumerate(network.switching):
        j, i = switching.arc
        if j not in robots or i not in robots or i == j:
            raise ValueError(
                f"network.switching.{index}.arc: expected two different robots in 1..{count} but found [{j}, {i}]"
            )
    for index, (j, i) in enumerate(scenario.graph.arcs or []):
        if j not in robots or i not in robots or i == j:
            raise ValueError(f"graph.arcs.{index}: expected two different robots in 1..{count} but found [{j}, {i}]")


def _check_accommodation(scenario: Scenario) -> None:
    """A quorum the team can reach: at most the N - 1 observers other than the target."""
    quorum = scenario.accommodation.quorum
    if quorum is not None and quorum > scenario.robots.count - 1:
        raise ValueError(
            f"accommodation.quorum: expected at most the {scenario.robots.count - 1} observers other than the "
            f"target but found {quorum}"
        )
