"""One agent tick as a pure function: state, inputs, dt, frozen parameters in; new state and outputs out.

No clock, no bus, no RNG: the process shell and the lockstep runner both call :func:`agent_step`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from zenfdi.agents.alarms import AlarmState, decide_alarms, initial_alarm_state
from zenfdi.agents.observer import (
    ObserverState,
    estimate,
    initial_observer_state,
    observer_step,
    residual,
    residual_norms,
)
from zenfdi.agents.tasks import TaskReference, control_law
from zenfdi.scenario import Scenario


@dataclass(frozen=True)
class AgentParams:
    index: int  # 0-based robot of this observer
    count: int
    k_o: float
    k_c: float
    clear_hold: float  # s
    reference: TaskReference
    thresholds: np.ndarray  # (T, N) m: mu_ik on the tick grid of this observer

    @classmethod
    def from_scenario(cls, scenario: Scenario, index: int, thresholds: np.ndarray) -> AgentParams:
        return cls(
            index=index,
            count=scenario.robots.count,
            k_o=scenario.agents.k_o,
            k_c=scenario.agents.k_c,
            clear_hold=scenario.thresholds.clear_hold,
            reference=TaskReference.compile(scenario.task, scenario.robots.count),
            thresholds=thresholds,
        )


@dataclass(frozen=True)
class AgentState:
    observer: ObserverState
    alarms: AlarmState


@dataclass(frozen=True)
class AgentOutputs:
    y: np.ndarray  # (N, 2) m: Y_i after the step, to publish
    command: np.ndarray  # (2,) m/s: u_i = Gamma_i u_hat_i (8), to send to the plant
    x_hat: np.ndarray  # (N, 2) m: estimate used at this tick
    u_hat: np.ndarray  # (N, 2) m/s: estimated collective input (14)
    residual: np.ndarray  # (N, 2) m: r_i (20)
    residuals: np.ndarray  # (N,) m: ||Gamma_k r_i||
    thresholds: np.ndarray  # (N,) m: mu_ik(t)
    raised: np.ndarray  # 0-based robots flagged at this tick
    cleared: np.ndarray  # 0-based robots cleared at this tick


def initial_agent_state(params: AgentParams, own_y: np.ndarray) -> AgentState:
    return AgentState(observer=initial_observer_state(own_y, params.count), alarms=initial_alarm_state(params.count))


def agent_step(
    state: AgentState,
    params: AgentParams,
    own_y: np.ndarray,
    neighbour_y: Sequence[np.ndarray],
    tick: int,
    t: float,
    dt: float,
) -> tuple[AgentState, AgentOutputs]:
    """Control (14), residual (20), decision (30), then observer (7) over ``dt`` s.

    ``own_y`` (2,) m is the robot's measured y (``x_{i,m} - int u_i``); ``neighbour_y`` the Y_j (N, 2) of
    the in-neighbours heard from; ``tick`` indexes the threshold table (clamped to its last row).
    """
    x_hat = estimate(state.observer)
    sigma_d, sigma_d_dot = params.reference.at(t)
    u_hat = control_law(x_hat, sigma_d, sigma_d_dot, params.k_c)
    r = residual(state.observer, params.index, own_y, neighbour_y)
    norms = residual_norms(r)
    mu = params.thresholds[min(tick, len(params.thresholds) - 1)]
    alarms, raised, cleared = decide_alarms(state.alarms, norms, mu, dt, params.clear_hold)
    observer = observer_step(state.observer, r, u_hat, params.k_o, dt)
    outputs = AgentOutputs(
        y=observer.y,
        command=u_hat[params.index].copy(),
        x_hat=x_hat,
        u_hat=u_hat,
        residual=r,
        residuals=norms,
        thresholds=mu,
        raised=raised,
        cleared=cleared,
    )
    return AgentState(observer=observer, alarms=alarms), outputs
