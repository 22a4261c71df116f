"""A robot's estimator of its own additive actuator fault (docs/accommodation.md, "compensation").

The robot measures ``y_m = x_m - int u`` (u the command its actuators held), whose drift is
``phi + eta`` whatever the command, so the estimator's input does not depend on the compensation:

    z' = phi_hat + 2 w (y_m - z),   phi_hat' = w^2 (y_m - z)

For a constant phi the errors (y - z, phi - phi_hat) obey a linear system with a double eigenvalue -w:
they decay as (1 + w t) e^{-w t}. Noise enters phi_hat through ``w^2 / (s + w)^2`` from eta (L1 gain
1) and ``w^2 s / (s + w)^2`` from nu (L1 gain 2 w / e), so once settled
``|phi - phi_hat| <= eta_bar + 2 w nu_bar / e`` (plus what the freeze tolerance leaves of the transient).

The robot commands ``u = u_nom - phi_hat`` and gives its own observer ``y_m' = y_m - int phi_hat``,
its y relative to the nominal input (``x - int u_nom``), whose drift ``phi - phi_hat + eta`` vanishes
with the estimation error: the other observers' residuals on it return under their thresholds. Once
phi_hat has moved less than ``tolerance`` over ``window`` s (``settle`` s at least after its start)
it is frozen, so that a second fault is not absorbed but drives y_m' again and is detected. If the
estimate saturates at ``limit``, or has not settled ``give_up`` s after its start, the robot says it
cannot compensate (a stop, for one, is no additive fault): with ``both`` the team then excludes it
without waiting out the grace.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zenfdi.scenario import Scenario


@dataclass(frozen=True)
class EstimatorParams:
    bandwidth: float  # w, rad/s
    settle: int  # ticks
    window: int  # ticks
    tolerance: float  # m/s
    limit: float  # m/s
    give_up: int  # ticks
    dt: float  # s

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> EstimatorParams:
        c, rate = scenario.accommodation.compensation, scenario.agents.rate
        return cls(
            bandwidth=c.bandwidth,
            settle=round(c.settle * rate),
            window=max(1, round(c.window * rate)),
            tolerance=c.tolerance,
            limit=c.limit,
            give_up=round(c.give_up * rate),
            dt=scenario.agent_dt,
        )

    def error_bound(self, measurement_noise: float, model_uncertainty: float) -> float:
        """m/s: the bound on ``|phi - phi_hat|`` once frozen (noise part, plus the freeze tolerance)."""
        return model_uncertainty + 2.0 * self.bandwidth * measurement_noise / math.e + self.tolerance


@dataclass(frozen=True)
class EstimatorState:
    start: int  # tick the estimator started, -1: not started
    frozen: int  # tick phi_hat was frozen, -1: not yet
    gave_up: int  # tick it found the fault is not one it can follow (saturated, or not settled in time), -1: not
    z: np.ndarray  # (2,) m
    phi: np.ndarray  # (2,) m/s
    integral: np.ndarray  # (2,) m: int phi_hat dt over the ticks its compensation was commanded
    history: np.ndarray  # (W, 2) m/s: phi_hat over the last window, oldest first

    @classmethod
    def idle(cls, window: int) -> EstimatorState:
        zero = np.zeros(2)
        return cls(start=-1, frozen=-1, gave_up=-1, z=zero, phi=zero, integral=zero, history=np.zeros((window, 2)))

    @property
    def active(self) -> bool:
        return self.start >= 0


def start(state: EstimatorState, y_m: np.ndarray, tick: int) -> EstimatorState:
    """Start estimating at ``tick`` from the measured y (2,) m: z = y_m, phi_hat = 0."""
    if state.active:
        return state
    return EstimatorState(
        start=tick,
        frozen=-1,
        gave_up=-1,
        z=np.array(y_m, float),
        phi=np.zeros(2),
        integral=state.integral,
        history=state.history,
    )


def step(state: EstimatorState, params: EstimatorParams, y_m: np.ndarray, tick: int) -> EstimatorState:
    """One explicit-Euler tick of the estimator with the measured y (2,) m; the compensation commanded at
    this tick, ``phi_hat``, is added to the integral. Idle or frozen: only the integral moves."""
    if not state.active:
        return state
    integral = state.integral + params.dt * state.phi
    if state.frozen >= 0:
        return EstimatorState(state.start, state.frozen, state.gave_up, state.z, state.phi, integral, state.history)
    w, dt = params.bandwidth, params.dt
    error = y_m - state.z
    z = state.z + dt * (state.phi + 2.0 * w * error)
    phi = state.phi + dt * (w * w) * error
    size = float(np.linalg.norm(phi))
    saturated = size >= params.limit
    if saturated:
        phi = phi * (params.limit / size)
    history = np.vstack([state.history[1:], phi[None]])
    moved = float(np.linalg.norm(phi - state.history[0]))
    settled = tick - state.start >= max(params.settle, params.window) and moved < params.tolerance
    frozen = tick if settled and not saturated else -1  # a saturated estimate is no estimate: it never freezes
    late = tick - state.start >= params.give_up
    gave_up = state.gave_up if state.gave_up >= 0 else (tick if (saturated or late) and frozen < 0 else -1)
    return EstimatorState(state.start, frozen, gave_up, z, phi, integral, history)


def command(nominal: np.ndarray, state: EstimatorState) -> np.ndarray:
    """The command (2,) m/s: the nominal one less the fault estimate."""
    return nominal - state.phi if state.active else nominal


def own_y(y_m: np.ndarray, state: EstimatorState) -> np.ndarray:
    """The y the robot's observer uses: relative to its nominal input, ``y_m - int phi_hat``."""
    return y_m - state.integral
