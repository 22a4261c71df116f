"""Robot models, bounded noise and actuator faults (paper eqs. 1-6 and Sec. V).

State of the plant: ``points`` (N, 2) m, the controlled point of each robot (the robot itself for a
single integrator, the near-identity point ``p = c + l [cos th, sin th]`` for a unicycle), and
``heading`` (N,) rad (unused by single integrators).
"""

from __future__ import annotations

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
    points: np.ndarray  # (N, 2) m
    heading: np.ndarray  # (N,) rad


def bounded_noise(rng: np.random.Generator, bound: float, count: int) -> np.ndarray:
    """(count, 2): uniform in the disc of radius ``bound`` (MATH.md's choice for nu and eta)."""
    if bound == 0.0:
        return np.zeros((count, 2))
    radius = bound * np.sqrt(rng.random(count))
    angle = rng.random(count) * (2 * np.pi)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def active_faults(faults: Sequence[Fault], t: float) -> list[Fault]:
    """The faults acting at time t: ``start <= t < end``."""
    return [f for f in faults if f.start <= t and (f.end is None or t < f.end)]


def faulty_input(commands: np.ndarray, faults: Sequence[Fault], t: float) -> np.ndarray:
    """``u + phi`` (1) for the faults active at t; (N, 2) m/s.

    stop: ``phi = -u``; additive: constant; ramp: ``rate (t - start)``; intermittent: additive during
    the on-part of each period; effectiveness: ``phi = (factor - 1) u``. Other kinds act elsewhere.
    """
    applied = commands.copy()
    for fault in faults:
        row = fault.robot - 1
        if isinstance(fault, StopFault):
            applied[row] = 0.0
        elif isinstance(fault, AdditiveFault):
            applied[row] += np.asarray(fault.vector)
        elif isinstance(fault, RampFault):
            applied[row] += np.asarray(fault.rate) * (t - fault.start)
        elif isinstance(fault, IntermittentFault):
            if (t - fault.start) % fault.period < fault.on:
                applied[row] += np.asarray(fault.vector)
        elif isinstance(fault, EffectivenessFault):
            applied[row] *= fault.factor
    return applied



def single_integrator_step(state: PlantState, velocity: np.ndarray, dt: float) -> PlantState:
    """``x_dot = u + phi + eta`` (1), exact for a velocity held over dt."""
    return PlantState(points=state.points + dt * velocity, heading=state.heading)


def unicycle_commands(heading: np.ndarray, velocity: np.ndarray, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Low-level controller: ``v = cos th u_x + sin th u_y``, ``w = (-sin th u_x + cos th u_y) / l``,
    which makes the near-identity point track ``p_dot = u``."""
    cos, sin = np.cos(heading), np.sin(heading)
    return cos * velocity[:, 0] + sin * velocity[:, 1], (-sin * velocity[:, 0] + cos * velocity[:, 1]) / offset


def unicycle_step(state: PlantState, velocity: np.ndarray, offset: float, dt: float) -> PlantState:
    """Unicycle ``c_dot = v [cos th, sin th]``, ``th_dot = w`` with (v, w) from the low-level
    controller held over dt and integrated exactly along the arc."""
    linear, angular = unicycle_commands(state.heading, velocity, offset)
    heading = state.heading
    centre = state.points - offset * np.column_stack([np.cos(heading), np.sin(heading)])
    turn = angular * dt
    new_heading = heading + turn
    small = np.abs(turn) < 1e-9
    safe = np.where(small, 1.0, angular)
    dx = np.where(small, linear * dt * np.cos(heading), linear / safe * (np.sin(new_heading) - np.sin(heading)))
    dy = np.where(small, linear * dt * np.sin(heading), -linear / safe * (np.cos(new_heading) - np.cos(heading)))
    centre = centre + np.column_stack([dx, dy])
    points = centre + offset * np.column_stack([np.cos(new_heading), np.sin(new_heading)])
    return PlantState(points=points, heading=np.mod(new_heading + np.pi, 2 * np.pi) - np.pi)
