"""The reduced team after an exclusion (docs/math.md, "Thresholds across an exclusion").

The error of observer i on robot j, ``y~_i^j = y_j - Y_i^j``, evolves per target block j, driven only
by robot j's own ``phi_j + eta_j`` and the noises: a fault of robot k leaves every block j != k as it
would be fault-free. So the bound that held on ``||y~^j(t_s)||`` just before the switch still holds,
and dropping observer k's row of the stack can only make the norm smaller. The reduced team's
thresholds are those of a team of N - 1 robots started at t_s with that bound as its initial error
bound (:func:`reduced_table`); the bound itself is Remark 3.2's, carried from switch to switch
(:class:`ErrorBound`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.agents.thresholds.calibration import load_calibration
from zenfdi.agents.thresholds.tables import cached_decays, every_tick, scenario_error_bound, threshold_table
from zenfdi.errors import ScenarioError
from zenfdi.graph import check_strongly_connected, laplacian
from zenfdi.scenario import OffsetFormation, Scenario

# m: the threshold on an excluded robot, one no residual reaches (finite, so that traces, alarm records and
# the margin sweep, which scale thresholds, stay numbers)
UNWATCHED = 1.0e6


def reduced_adjacency(adjacency: np.ndarray, members: np.ndarray) -> np.ndarray:
    """The graph of the robots in ``members`` (N,) bool: every arc to or from an excluded robot dropped, (M, M)."""
    return adjacency[np.ix_(members, members)]


def strongly_connected(adjacency: np.ndarray) -> bool:
    try:
        check_strongly_connected(adjacency)
    except ScenarioError:
        return False
    return True


def surviving_exclusions(scenario: Scenario) -> list[int]:
    """The robots (1-based) whose exclusion alone leaves the graph strongly connected."""
    adjacency, count = scenario.adjacency(), scenario.robots.count
    out = []
    for k in range(count):
        members = np.ones(count, bool)
        members[k] = False
        if strongly_connected(reduced_adjacency(adjacency, members)):
            out.append(k + 1)
    return out


@dataclass(frozen=True)
class ErrorBound:
    """Remark 3.2's bound on every target block's error stack, from tick ``start`` on:
    ``||y~^j(t)|| <= kappa_j y0 e^{-lambda_j tau} + kappa_j c (1 - e^{-lambda_j tau}) / lambda_j``,
    ``tau = t - start dt``, ``c = k_o nu + sqrt(M) eta`` for the M robots in ``members``."""

    members: np.ndarray  # (N,) bool
    kappa: np.ndarray  # (N,), 0 outside members
    lam: np.ndarray  # (N,) 1/s, 1 outside members
    y0: float  # m
    lumped: float  # m/s
    start: float  # s

    @classmethod
    def of(cls, scenario: Scenario, members: np.ndarray, y0: float, start: float) -> ErrorBound:
        count = scenario.robots.count
        lap = laplacian(reduced_adjacency(scenario.adjacency(), members))
        decay = cached_decays(lap, scenario.agents.k_o)
        kappa, lam = np.zeros(count), np.ones(count)
        kappa[members], lam[members] = decay[:, 0], decay[:, 1]
        plant = scenario.plant
        lumped = scenario.agents.k_o * plant.measurement_noise + math.sqrt(int(members.sum())) * plant.model_uncertainty
        return cls(members=members, kappa=kappa, lam=lam, y0=y0, lumped=lumped, start=start)

    def per_target(self, t: float) -> np.ndarray:
        """(N,) m: the bound of each target block at run time t (0 outside members)."""
        e = np.exp(-self.lam * max(0.0, t - self.start))
        return np.where(self.members, self.kappa * (self.y0 * e + self.lumped * (1 - e) / self.lam), 0.0)

    def at(self, t: float, targets: np.ndarray) -> float:
        """The largest bound over the target blocks ``targets`` (N,) bool."""
        values = self.per_target(t)[targets & self.members]
        return float(values.max()) if len(values) else 0.0


def reduced_scenario(scenario: Scenario, members: np.ndarray, y0: float, ticks_left: int) -> Scenario:
    """A scenario of the robots in ``members``, renumbered 1..M in order, started at a switch with
    initial error bound ``y0`` m and ``ticks_left`` agent ticks: what its thresholds are computed from."""
    data: dict[str, Any] = scenario.model_dump(mode="json", by_alias=True)
    kept = [int(k) for k in np.flatnonzero(members)]
    number = {k + 1: index + 1 for index, k in enumerate(kept)}
    arcs = [[number[j], number[i]] for j, i in scenario.arcs() if j in number and i in number]
    data["robots"] = {
        "count": len(kept),
        "placement": {"kind": "explicit", "positions": [[0.0, 0.0]] * len(kept)},
        "heading": scenario.robots.heading,
    }
    data["graph"] = {"kind": "arcs", "arcs": arcs}
    for stage, spec in zip(data["task"]["formation"], scenario.task.formation, strict=True):
        if isinstance(spec, OffsetFormation):
            stage["offsets"] = [list(spec.offsets[k]) for k in kept]
    data["faults"] = []
    data["network"] = {"default": data["network"]["default"], "neighbour_timeout": scenario.network.neighbour_timeout}
    data["thresholds"]["initial_error_bound"] = y0
    data["duration"] = max(ticks_left, 1) / scenario.agents.rate
    data["accommodation"] = {"mode": "none"}
    return Scenario.model_validate(data)


def reduced_block(
    scenario: Scenario,
    members: np.ndarray,
    y0: float,
    switch_tick: int,
    total_ticks: int,
    age: AgeBound,
    model_uncertainty: float | None = None,
) -> np.ndarray:
    """(total_ticks - switch_tick, N, N) m: every observer's thresholds from ``switch_tick`` on, those of
    the team of ``members`` (N,) bool started then with initial error bound ``y0``; an excluded robot's
    row and column are :data:`UNWATCHED`. ``model_uncertainty``: eta_bar if not the scenario's (a compensated
    robot's inflated bound)."""
    ticks_left = max(total_ticks - switch_tick, 1)
    reduced = reduced_scenario(scenario, members, y0, ticks_left)
    if model_uncertainty is not None:
        plant = reduced.plant.model_copy(update={"model_uncertainty": model_uncertainty})
        reduced = reduced.model_copy(update={"plant": plant})
    steady = None
    if scenario.thresholds.mode == "calibrated":
        path = scenario.calibration_path()
        if path is None:  # the scenario's own validation requires it
            raise ScenarioError("thresholds.calibration: expected a calibration file for mode 'calibrated'")
        steady = load_calibration(path, scenario)[np.ix_(members, members)]
    size, count = int(members.sum()), scenario.robots.count
    values = every_tick(threshold_table(reduced, range(size), age, steady).values, ticks_left)
    kept = np.flatnonzero(members)
    block = np.full((ticks_left, count, count), UNWATCHED)
    block[np.ix_(np.arange(ticks_left), kept, kept)] = values
    return block


def starting_bound(scenario: Scenario) -> ErrorBound:
    """The bound of the whole team from t = 0, with the scenario's initial error bound."""
    members = np.ones(scenario.robots.count, bool)
    return ErrorBound.of(scenario, members, scenario_error_bound(scenario), 0.0)
