"""An adversary for the thresholds: the real agent core of every robot, stepped with chosen message ages
and chosen noise at its bounds, and the largest residual-to-threshold ratio it reaches.

The residual sees the robots only through y = x - int u (docs/math.md): with the plant reporting the
command it applied, y_k moves by phi_k + eta_k alone and robot k measures y_k + nu_k. So the adversary
drives y directly: y_k^{n+1} = y_k^n + dt (phi_k + w_k^n), |w| <= eta_bar, and hands agent i the
measured y_i^n + nu_i^n, |nu| <= nu_bar, and, for each in-neighbour j, Y_j as it was ``lag`` ticks
before the synchronous value (0 <= lag <= D).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from zenfdi.agents.core import AgentParams, agent_step, initial_agent_state
from zenfdi.agents.observer import neighbour_sum
from zenfdi.agents.thresholds.age import AgeBound, admit
from zenfdi.agents.thresholds.discrete import one_tick_maps
from zenfdi.agents.thresholds.tables import thresholds_for
from zenfdi.graph import laplacian
from zenfdi.placement import initial_positions
from zenfdi.scenario import Scenario

Lag = Callable[[int, int, int], int]  # (tick n, sender j, receiver i) 0-based -> lag in ticks
Noise = Callable[[int, np.ndarray, list[np.ndarray]], tuple[np.ndarray, np.ndarray]]  # -> (nu (N, 2), w (N, 2))


@dataclass
class Outcome:
    ratio: np.ndarray  # (T, observer i, target k): ||Gamma_k r_i|| / mu_ik
    residual: np.ndarray  # (T, i, k) m
    threshold: np.ndarray  # (T, i, k) m

    @property
    def worst(self) -> float:
        return float(self.ratio.max())


def run(
    scenario: Scenario,
    lag: Lag,
    noise: Noise,
    ticks: int,
    age: AgeBound | None = None,
    fault: tuple[int, np.ndarray] | None = None,
) -> Outcome:
    """Step every agent's core for ``ticks`` ticks; ``fault`` = (robot 0-based, phi (2,) m/s) from tick 0."""
    count, dt = scenario.robots.count, scenario.agent_dt
    age = age or admit(scenario, "lockstep")
    table = thresholds_for(scenario, range(count), age)
    params = AgentParams.from_scenario(scenario, range(count), table.values)  # every observer, one batch
    neighbours = [scenario.in_neighbours(i + 1) for i in range(count)]
    y = initial_positions(scenario.robots, scenario.seed).copy()
    nu, w = noise(0, y, [])
    state = initial_agent_state(params, y + nu)
    history = [state.observer.y]  # history[m][j] = Y_j^m
    residual = np.zeros((ticks, count, count))
    threshold = np.zeros_like(residual)
    for n in range(ticks):
        nu, w = noise(n, y, list(state.observer.y))
        sums = [
            neighbour_sum([history[max(0, n - lag(n, j - 1, i))][j - 1] for j in neighbours[i]], count)
            for i in range(count)
        ]
        total, heard = np.stack([s for s, _ in sums]), np.array([h for _, h in sums])
        state, out = agent_step(state, params, y + nu, total, heard, n, n * dt, dt)
        residual[n], threshold[n] = out.residuals, out.thresholds
        history.append(state.observer.y)
        y = y + dt * w
        if fault is not None:
            y[fault[0]] += dt * fault[1]
    return Outcome(ratio=residual / threshold, residual=residual, threshold=threshold)


# --- ages -----------------------------------------------------------------------------------------


def always(lags: int) -> Lag:
    return lambda n, j, i: lags


def random_lags(lags: int, seed: int) -> Lag:
    table: dict[tuple[int, int, int], int] = {}
    rng = np.random.default_rng(seed)

    def lag(n: int, j: int, i: int) -> int:
        return table.setdefault((n, j, i), int(rng.integers(0, lags + 1)))

    return lag


def sawtooth(lags: int) -> Lag:
    """One message in lags + 1 gets through: the lag climbs 0, 1, ..., lags and drops back."""
    return lambda n, j, i: (n + j) % (lags + 1)


def stale_then_fresh(lags: int, period: int) -> Lag:
    """Held at the largest lag, then one fresh value every ``period`` ticks (what a lossy link does)."""
    return lambda n, j, i: 0 if n % period == 0 else lags


# --- noise ----------------------------------------------------------------------------------------


def aligned(scenario: Scenario, observer: int, target: int, at: int) -> Noise:
    """The noise that drives ||Gamma_k r_i|| at tick ``at`` to the noise part of its lag-0 bound: every
    measurement and uncertainty sample of robot k at its bound, with the sign of its kernel weight."""
    lap = laplacian(scenario.adjacency())
    grounded, steps = one_tick_maps(lap, scenario.agents.k_o, scenario.agent_dt)
    m_k, p_k = grounded[target], steps[target]
    weights_nu, weights_eta = np.zeros(at), np.zeros(at)
    row = m_k[observer].copy()
    for s in range(at):  # row = e_i^T M P^s
        weights_nu[at - 1 - s] = row[target]
        weights_eta[at - 1 - s] = row.sum()
        row = row @ p_k
    nu_bar, eta_bar = scenario.plant.measurement_noise, scenario.plant.model_uncertainty
    count = scenario.robots.count

    def noise(n: int, y: np.ndarray, estimates: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        nu, w = np.zeros((count, 2)), np.zeros((count, 2))
        if n < at:
            nu[target, 0] = -nu_bar * np.sign(weights_nu[n])
            w[target, 0] = eta_bar * np.sign(weights_eta[n])
        elif n == at:
            nu[target, 0] = nu_bar
        return nu, w

    return noise


def bang_bang(scenario: Scenario, seed: int) -> Noise:
    """Every sample at its bound, pointing away from each robot's own estimate of itself (pushing its
    own residual outward), with random flips so that the sign pattern keeps changing."""
    rng = np.random.default_rng(seed)
    nu_bar, eta_bar = scenario.plant.measurement_noise, scenario.plant.model_uncertainty

    def noise(n: int, y: np.ndarray, estimates: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        count = len(y)
        if estimates:
            away = np.stack([y[i] - estimates[i][i] for i in range(count)])
        else:
            away = rng.normal(size=(count, 2))
        flips = np.where(rng.random(count) < 0.1, -1.0, 1.0)[:, None]
        unit = flips * away / np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)
        turn = rng.normal(size=(count, 2))
        turn /= np.linalg.norm(turn, axis=1, keepdims=True)
        return nu_bar * unit, eta_bar * np.where(rng.random((count, 1)) < 0.5, unit, turn)

    return noise


def strongly_connected(count: int, seed: int, density: float = 0.2) -> list[tuple[int, int]]:
    """Random arcs [j, i] (1-based) on ``count`` robots: a directed ring plus random extra arcs."""
    rng = np.random.default_rng(seed)
    arcs = {(i % count + 1, (i + 1) % count + 1) for i in range(count)}
    for j in range(1, count + 1):
        for i in range(1, count + 1):
            if i != j and rng.random() < density:
                arcs.add((j, i))
    return sorted(arcs)
