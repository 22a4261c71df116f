"""Centroid + formation tasks and the control law (paper eqs. 11-14).

Arrays: collective positions are (N, 2) in m, one row per robot, with any leading batch axes (a batch of
observers' estimates). A task vector ``sigma`` is packed the same way, (N, 2): row 0 the centroid
sigma_1, rows 1..N-1 the formation differences sigma_2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from zenfdi.scenario import (
    Centroid,
    CircleFormation,
    ConstantCentroid,
    LineFormation,
    OffsetFormation,
    SinusoidCentroid,
    Task,
    TrapezoidCentroid,
    WaypointCentroid,
)


def task_jacobian(x: np.ndarray) -> np.ndarray:
    """``J x`` (11)-(13): centroid ``(1/N) sum x_i`` and differences ``x_{i+1} - x_i``; (..., N, 2) -> (..., N, 2)."""
    sigma = np.empty_like(x)
    sigma[..., 0, :] = np.add.reduce(x, axis=-2) / x.shape[-2]
    np.subtract(x[..., 1:, :], x[..., :-1, :], out=sigma[..., 1:, :])
    return sigma


def task_jacobian_inverse(sigma: np.ndarray) -> np.ndarray:
    """``J^-1 sigma`` in O(N): positions with centroid ``sigma[..., 0, :]`` and differences ``sigma[..., 1:, :]``."""
    chain = np.zeros_like(sigma)
    np.cumsum(sigma[..., 1:, :], axis=-2, out=chain[..., 1:, :])
    return sigma[..., :1, :] + chain - np.add.reduce(chain, axis=-2, keepdims=True) / sigma.shape[-2]


def control_law(x_hat: np.ndarray, desired: np.ndarray, desired_rate: np.ndarray, k_c: float) -> np.ndarray:
    """Estimated collective input (14), ``u_hat = J^-1 (sigma_d_dot + k_c (sigma_d - J x_hat))``, which
    with ``J^-1 J = I`` is ``x_d_dot + k_c (x_d - x_hat)`` for the desired positions ``x_d = J^-1 sigma_d``
    (N, 2) and their rate (broadcast to (N, 2); :meth:`TaskReference.positions_at`); (..., N, 2) m/s for
    estimates ``x_hat`` (..., N, 2) m (a batch of observers)."""
    return desired_rate + k_c * (desired - x_hat)


def compile_centroid(spec: Centroid) -> Callable[[float], tuple[np.ndarray, np.ndarray]]:
    """``t -> (desired centroid (2,) m, its velocity (2,) m/s)``, with the spec's vectors converted once."""
    if isinstance(spec, ConstantCentroid):
        position = np.asarray(spec.position, float)
        return lambda t: (position.copy(), np.zeros(2))
    if isinstance(spec, SinusoidCentroid):
        center, velocity, amplitude = (np.asarray(v, float) for v in (spec.center, spec.velocity, spec.amplitude))
        omega, phase = spec.omega, spec.phase

        def sinusoid(t: float) -> tuple[np.ndarray, np.ndarray]:
            angle = omega * t + phase
            return center + velocity * t + amplitude * math.sin(angle), velocity + (omega * math.cos(angle)) * amplitude

        return sinusoid
    if isinstance(spec, TrapezoidCentroid):
        start, span = np.asarray(spec.start, float), np.asarray(spec.end, float) - np.asarray(spec.start, float)

        def trapezoid(t: float) -> tuple[np.ndarray, np.ndarray]:
            progress, speed = _trapezoid_profile(t - spec.t_start, spec.duration, spec.ramp)
            return start + progress * span, speed * span

        return trapezoid
    if isinstance(spec, WaypointCentroid):
        points = np.asarray(spec.points, float)
        times = points[:, 0]

        def waypoints(t: float) -> tuple[np.ndarray, np.ndarray]:
            if t <= times[0] or t >= times[-1]:
                return points[0 if t <= times[0] else -1, 1:].copy(), np.zeros(2)
            segment = int(np.searchsorted(times, t, side="right") - 1)
            rate = (points[segment + 1, 1:] - points[segment, 1:]) / (times[segment + 1] - times[segment])
            return points[segment, 1:] + rate * (t - times[segment]), rate

        return waypoints
    raise TypeError(f"unknown centroid kind {spec!r}")


def _trapezoid_profile(t: float, duration: float, ramp: float) -> tuple[float, float]:
    """Fraction of the path done (0..1) and its rate (1/s) for a trapezoidal speed profile."""
    if t <= 0:
        return 0.0, 0.0
    if t >= duration:
        return 1.0, 0.0
    peak = 1.0 / (duration - ramp)  # peak rate so that the area under the trapezoid is 1
    accel = peak / ramp
    if t < ramp:
        return 0.5 * accel * t * t, accel * t
    if t <= duration - ramp:
        return 0.5 * peak * ramp + peak * (t - ramp), peak
    left = duration - t
    return 1.0 - 0.5 * accel * left * left, accel * left


def formation_offsets(task: Task, count: int, t: float) -> np.ndarray:
    """(N, 2) m positions relative to the centroid of the formation commanded at time t."""
    stage = task.formation[0]
    for candidate in task.formation:
        if candidate.t <= t:
            stage = candidate
    if isinstance(stage, LineFormation):
        direction = np.asarray(stage.direction, float)
        direction /= np.linalg.norm(direction)
        along = (np.arange(count) - (count - 1) / 2) * stage.spacing
        return along[:, None] * direction
    if isinstance(stage, CircleFormation):
        angles = 2 * math.pi * np.arange(count) / count
        return stage.radius * np.column_stack([np.cos(angles), np.sin(angles)])
    if isinstance(stage, OffsetFormation):
        offsets = np.asarray(stage.offsets, float)
        return offsets - offsets.mean(axis=0)
    raise TypeError(f"unknown formation kind {stage!r}")


class Reference(Protocol):
    """What the control law needs of a task: desired positions ((N, 2) or per observer (B, N, 2)) and their rate."""

    def positions_at(self, t: float) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class TaskReference:
    """A task compiled for a team size: formation stages turned into sigma_2 once, so that the
    per-tick reference costs only the centroid evaluation."""

    task: Task
    stage_times: tuple[float, ...]
    stage_sigma: np.ndarray  # (S, N, 2): J(offsets) of each stage, row 0 zero
    stage_positions: np.ndarray  # (S, N, 2) m: J^-1 of each stage's sigma, the formation about a zero centroid
    centroid: Callable[[float], tuple[np.ndarray, np.ndarray]] = field(compare=False)

    @classmethod
    def compile(cls, task: Task, count: int) -> TaskReference:
        stages = []
        for stage in task.formation:
            sigma = task_jacobian(formation_offsets(task, count, stage.t))
            sigma[0] = 0.0
            stages.append(sigma)
        return cls(
            task=task,
            stage_times=tuple(s.t for s in task.formation),
            stage_sigma=np.stack(stages),
            stage_positions=task_jacobian_inverse(np.stack(stages)),
            centroid=compile_centroid(task.centroid),
        )

    def stage(self, t: float) -> int:
        """The formation stage commanded at t."""
        stage = 0
        for index, start in enumerate(self.stage_times):
            if start <= t:
                stage = index
        return stage

    def sigma_at(self, times: np.ndarray) -> np.ndarray:
        """Desired task ``sigma_d`` (T, N, 2) at each of the times (T,) s: :meth:`at` over an array
        (stage starts are increasing, so the stage commanded at t is found by bisection)."""
        times = np.asarray(times, float)
        stages = np.maximum(np.searchsorted(self.stage_times, times, side="right") - 1, 0)
        sigma = self.stage_sigma[stages]
        sigma[:, 0] = [self.centroid(float(t))[0] for t in times] if len(times) else np.empty((0, 2))
        return sigma

    def positions_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired positions ``x_d = J^-1 sigma_d`` (N, 2) m and their rate (2,) m/s, the same for every
        robot, at t: the stage's formation about the desired centroid (``J^-1`` is linear and maps a
        centroid alone to every robot), moving with the centroid (formations are piecewise constant)."""
        centroid, centroid_rate = self.centroid(t)
        return self.stage_positions[self.stage(t)] + centroid, centroid_rate

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired task ``sigma_d`` (N, 2) and its derivative (N, 2) at t (formations piecewise constant)."""
        stage = self.stage(t)
        centroid, centroid_rate = self.centroid(t)
        sigma_d = self.stage_sigma[stage].copy()
        sigma_d[0] = centroid
        sigma_d_dot = np.zeros_like(sigma_d)
        sigma_d_dot[0] = centroid_rate
        return sigma_d, sigma_d_dot
