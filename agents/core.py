"""One agent tick as a pure function: state, inputs, dt, frozen parameters in; new state and outputs out.

Written once over a batch of observers (every array has a leading observer axis): an agent process
calls :func:`agent_step` with a batch of one, the lockstep runner with the whole team. No clock, no
bus, no RNG.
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
from zenfdi.agents.tasks import Reference, TaskReference, control_law
from zenfdi.scenario import Scenario


@dataclass(frozen=True)
class AgentParams:
    """The frozen parameters of a batch of B observers (one in an agent process, all in the lockstep runner)."""

    index: np.ndarray  # (B,) 0-based robot of each observer
    rows: np.ndarray  # (B,) 0 .. B - 1, the batch's rows
    own_block: np.ndarray  # (B, N, 1): 1 on each observer's own robot (Pi_i), 0 elsewhere
    count: int
    k_o: float
    k_c: float
    clear_hold: float  # s
    reference: Reference  # a TaskReference; per observer once an accommodation re-spaces the formation
    thresholds: np.ndarray  # (T, B, N) m: mu_ik on the tick grid; the last row holds for every later tick

    @classmethod
    def from_scenario(cls, scenario: Scenario, observers: Sequence[int], thresholds: np.ndarray) -> AgentParams:
        """``observers`` the 0-based robots of the batch, ``thresholds`` (T, B, N) m their rows."""
        index = np.asarray(observers, dtype=np.intp)
        return cls(
            index=index,
            rows=np.arange(len(index)),
            own_block=np.eye(scenario.robots.count)[index][:, :, None],
            count=scenario.robots.count,
            k_o=scenario.agents.k_o,
            k_c=scenario.agents.k_c,
            clear_hold=scenario.thresholds.clear_hold,
            reference=TaskReference.compile(scenario.task, scenario.robots.count),
            thresholds=thresholds,
        )


@dataclass(frozen=True)
class AgentState:
    """A batch of observers' state between ticks: the observer's and the alarms'."""

    observer: ObserverState
    alarms: AlarmState


@dataclass(frozen=True)
class AgentOutputs:
    """What a tick of B observers gives; every array has the batch axis first."""

    y: np.ndarray  # (B, N, 2) m: Y_i after the step, to publish
    command: np.ndarray  # (B, 2) m/s: u_i = Gamma_i u_hat_i (8), to send to the plant
    x_hat: np.ndarray  # (B, N, 2) m: estimate used at this tick
    u_hat: np.ndarray  # (B, N, 2) m/s: estimated collective input (14)
    residual: np.ndarray  # (B, N, 2) m: r_i (20)
    residuals: np.ndarray  # (B, N) m: ||Gamma_k r_i||
    thresholds: np.ndarray  # (B, N) m: mu_ik(t)
    raised: np.ndarray  # (B, N) bool: alarms raised at this tick
    cleared: np.ndarray  # (B, N) bool: alarms cleared at this tick
    quiet: bool  # True: no residual over its threshold and no alarm active, so none raised or cleared


def initial_agent_state(params: AgentParams, own_y: np.ndarray) -> AgentState:
    """``own_y`` (B, 2) m: each observer's first measured y."""
    return AgentState(
        observer=initial_observer_state(own_y, params.count), alarms=initial_alarm_state((len(own_y), params.count))
    )


def agent_step(
    state: AgentState,
    params: AgentParams,
    own_y: np.ndarray,
    neighbours: np.ndarray,
    heard: np.ndarray,
    tick: int,
    t: float,
    dt: float,
) -> tuple[AgentState, AgentOutputs]:
    """Control (14), residual (20), decision (30), then observer (7) over ``dt`` s, for every observer of the batch.

    ``own_y`` (B, 2) m is each robot's measured y (``x_{i,m} - int u_i``); ``neighbours`` (B, N, 2) m the
    sum of the Y_j of the in-neighbours heard from and ``heard`` (B,) how many
    (:func:`agents.observer.neighbour_sum`); ``tick`` indexes the threshold table (clamped to its last row).
    """
    x_hat = estimate(state.observer)
    desired, desired_rate = params.reference.positions_at(t)
    u_hat = control_law(x_hat, desired, desired_rate, params.k_c)
    r = residual(state.observer, params.own_block, own_y, neighbours, heard)
    norms = residual_norms(r)
    mu = params.thresholds[min(tick, len(params.thresholds) - 1)]
    alarms, raised, cleared = decide_alarms(state.alarms, norms, mu, dt, params.clear_hold)
    observer = observer_step(state.observer, r, u_hat, params.k_o, dt)
    outputs = AgentOutputs(
        y=observer.y,
        command=u_hat[params.rows, params.index],
        x_hat=x_hat,
        u_hat=u_hat,
        residual=r,
        residuals=norms,
        thresholds=mu,
        raised=raised,
        cleared=cleared,
        quiet=alarms is state.alarms,  # decide_alarms hands the state back as it was only then
    )
    return AgentState(observer=observer, alarms=alarms), outputs
