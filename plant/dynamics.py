"""Robot models and actuator faults (paper eqs. 1-6 and Sec. V), as pure functions.

State of the plant: ``points`` (N, 2) m, the controlled point of each robot (the robot itself for a
single integrator, the near-identity point ``p = c + l [cos th, sin th]`` for a unicycle), and
``heading`` (N,) rad (unused by single integrators).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from zenfdi.scenario import (
    AdditiveFault,
    EffectivenessFault,
    Fault,
    IntermittentFault,
    RampFault,
    StopFault,
)


@dataclass(frozen=True)
class PlantState:
    """The team's true state: each robot's point and (unicycles) heading."""

    points: np.ndarray  # (N, 2) m
    heading: np.ndarray  # (N,) rad


@dataclass(frozen=True)
class PlantModel:
    """Which robots the plant integrates: single integrators or unicycles with their offset."""

    kind: str  # single_integrator | unicycle
    offset: float  # m, a unicycle's near-identity point ahead of its axle


def acting(fault: Fault, times: np.ndarray) -> np.ndarray | slice | None:
    """Where in ``times`` (S,) s, ascending, the fault acts: every step (a slice), none (None), or a
    mask (S,). A fault window is an interval, so its two ends decide every batch but one that holds
    an edge of the window, at a few scalar comparisons instead of five array operations."""
    if not len(times):
        return None
    first, last = float(times[0]), float(times[-1])
    if fault.active(first) and fault.active(last):
        return slice(None)
    if last < fault.start or first >= fault.stop_time:
        return None
    flags = fault.active(times)
    return flags if flags.any() else None


def faulty_input(commands: np.ndarray, faults: Sequence[Fault], times: np.ndarray) -> np.ndarray:
    """``u + phi`` (1) at each of ``times`` (S,) s, for the held ``commands`` (N, 2) m/s and the faults
    acting then: (S, N, 2) m/s.

    stop: ``phi = -u``; additive: constant; ramp: ``rate (t - start)``; intermittent: additive during
    the on-part of each period; effectiveness: ``phi = (factor - 1) u``. Other kinds act elsewhere.
    """
    applied = np.repeat(commands[None], len(times), axis=0)
    for fault in faults:
        steps = acting(fault, times)
        if steps is None:
            continue
        row = fault.robot - 1
        if isinstance(fault, StopFault):
            applied[steps, row] = 0.0
        elif isinstance(fault, AdditiveFault):
            applied[steps, row] += np.asarray(fault.vector)
        elif isinstance(fault, RampFault):
            applied[steps, row] += np.asarray(fault.rate) * (times[steps] - fault.start)[:, None]
        elif isinstance(fault, IntermittentFault):
            on = np.zeros(len(times), bool)
            on[steps] = True
            on &= (times - fault.start) % fault.period < fault.on
            applied[on, row] += np.asarray(fault.vector)
        elif isinstance(fault, EffectivenessFault):
            applied[steps, row] *= fault.factor
    return applied


STRAIGHT_TURN = 1e-9  # rad: a smaller turn is driven as a straight line (turn / sin(turn) is 1 there)


def unicycle_commands(heading: np.ndarray, velocity: np.ndarray, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Low-level controller: ``v = cos th u_x + sin th u_y``, ``w = (-sin th u_x + cos th u_y) / l``,
    which makes the near-identity point track ``p_dot = u``."""
    cos, sin = np.cos(heading), np.sin(heading)
    return cos * velocity[:, 0] + sin * velocity[:, 1], (-sin * velocity[:, 0] + cos * velocity[:, 1]) / offset


def unicycle_arc(heading: np.ndarray, velocity: np.ndarray, offset: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The sampled low-level controller's (v dt, w dt) of :func:`unicycle_step`: the distance (m) to drive
    along the arc and the angle (rad) to turn over ``dt`` s for the near-identity point to move by
    ``velocity`` (N, 2) m/s times dt; a real unicycle holding ``(v, w) = (drive, turn) / dt`` does the same.
    :func:`unicycle_arc_of` is its one-robot form in floats and changes with it (a test ties the two)."""
    displacement = velocity * dt
    cos, sin = np.cos(heading), np.sin(heading)
    ahead = cos * displacement[:, 0] + sin * displacement[:, 1]
    aside = -sin * displacement[:, 0] + cos * displacement[:, 1]
    turn = 2.0 * np.arctan2(aside, ahead + 2.0 * offset)
    straight = np.abs(turn) < STRAIGHT_TURN
    safe = np.where(straight, 1.0, turn)
    drive = np.where(straight, ahead, (ahead + offset * (1.0 - np.cos(turn))) * safe / np.sin(safe))
    return drive, turn


def unicycle_arc_of(heading: float, ux: float, uy: float, offset: float, dt: float) -> tuple[float, float]:
    """:func:`unicycle_arc` for one robot, in floats: (drive m, turn rad) over ``dt`` s for its point to move
    by (ux, uy) m/s times dt. The ROS 2 adapter calls it for every robot at the command rate, in a thread
    that has just woken, where each numpy call on a five-element array costs more than the arithmetic
    (docs/performance.md). Equal to the batch form within rounding (tests/unit/agents/test_core_math.py)."""
    dx, dy = ux * dt, uy * dt
    cos, sin = math.cos(heading), math.sin(heading)
    ahead = cos * dx + sin * dy
    turn = 2.0 * math.atan2(-sin * dx + cos * dy, ahead + 2.0 * offset)
    if abs(turn) < STRAIGHT_TURN:
        return ahead, turn
    return (ahead + offset * (1.0 - math.cos(turn))) * turn / math.sin(turn), turn


def unicycle_step(state: PlantState, velocity: np.ndarray, offset: float, dt: float) -> PlantState:
    """The sampled low-level controller: over a plant step of ``dt`` s it holds the one pair (v, w) that
    carries the near-identity point exactly from p to p + velocity dt along the unicycle's arc
    (docs/math.md, "unicycles"). For small steps (v, w) tends to the continuous law of
    :func:`unicycle_commands`.

    In the robot's frame the displacement d = (d_x, d_y) is reached by turning alpha = 2 atan2(d_y, d_x + 2l)
    and driving v dt = (d_x + l (1 - cos alpha)) alpha / sin alpha along the arc.
    """
    drive, turn = unicycle_arc(state.heading, velocity, offset, dt)
    cos, sin = np.cos(state.heading), np.sin(state.heading)
    straight = np.abs(turn) < STRAIGHT_TURN
    safe = np.where(straight, 1.0, turn)
    chord_ahead = np.where(straight, drive, drive * np.sin(safe) / safe)
    chord_aside = np.where(straight, 0.0, drive * (1.0 - np.cos(safe)) / safe)
    centre = state.points - offset * np.column_stack([cos, sin])
    centre = centre + np.column_stack([cos * chord_ahead - sin * chord_aside, sin * chord_ahead + cos * chord_aside])
    heading = state.heading + turn
    points = centre + offset * np.column_stack([np.cos(heading), np.sin(heading)])
    return PlantState(points=points, heading=np.mod(heading + np.pi, 2 * np.pi) - np.pi)


@dataclass(frozen=True)
class Trajectory:
    """The plant over S steps: the state before the first step and after each, (S + 1, ...)."""

    points: np.ndarray  # (S + 1, N, 2) m
    heading: np.ndarray  # (S + 1, N) rad

    def state(self, step: int) -> PlantState:
        return PlantState(points=self.points[step], heading=self.heading[step])


def plant_steps(
    state: PlantState,
    model: PlantModel,
    commands: np.ndarray,
    faults: Sequence[Fault],
    uncertainty: np.ndarray,
    times: np.ndarray,
    dt: float,
) -> Trajectory:
    """Integrate every robot over S steps of ``dt`` s starting at ``times`` (S,) s, with the held
    ``commands`` (N, 2) m/s, the actuator faults acting at each step's start and the model uncertainty
    draws ``uncertainty`` (S, N, 2) m/s (eta in (1)). A single integrator's ``x_dot = u + phi + eta`` (1)
    is exact for a velocity held over a step: the steps are added up in order (the very sums of one
    step after the other). Unicycles are stepped one by one."""
    applied = faulty_input(commands, faults, times)
    applied += uncertainty
    if model.kind == "unicycle":
        states = [state]
        for velocity in applied:
            states.append(unicycle_step(states[-1], velocity, model.offset, dt))
        return Trajectory(np.array([s.points for s in states]), np.array([s.heading for s in states]))
    moves = np.concatenate([state.points[None], dt * applied])
    heading = np.repeat(state.heading[None], len(times) + 1, axis=0)
    return Trajectory(points=np.cumsum(moves, axis=0), heading=heading)


def plant_step(
    state: PlantState,
    model: PlantModel,
    commands: np.ndarray,
    faults: Sequence[Fault],
    uncertainty: np.ndarray,
    t: float,
    dt: float,
) -> PlantState:
    """One step of :func:`plant_steps` from ``t`` over ``dt`` s; ``uncertainty`` (N, 2) m/s."""
    return plant_steps(state, model, commands, faults, uncertainty[None], np.array([t]), dt).state(1)
