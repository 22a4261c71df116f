"""Each observer's thresholds on its tick grid, in the scenario's mode and for its age bound.

:func:`route` says which bound a scenario gets (asked by the tables and by the footprint estimate);
:func:`thresholds_for` builds its table, through the host's cache.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from zenfdi.agents.thresholds import continuous as th
from zenfdi.agents.thresholds.age import AgeBound
from zenfdi.agents.thresholds.calibration import calibration_of
from zenfdi.agents.thresholds.discrete import (
    TERMS_VERSION,
    Weights,
    bootstrapped_threshold,
    lagged_terms,
    residual_kernels,
)
from zenfdi.agents.thresholds.window import window_kernels, window_threshold
from zenfdi.cache import cached
from zenfdi.graph import laplacian
from zenfdi.placement import placement_diameter
from zenfdi.scenario import Scenario


def _terms(arrays: dict[str, np.ndarray]) -> th.ExactTerms:
    return th.ExactTerms(
        initial=arrays["initial"], eta_integral=arrays["eta_integral"], nu_integral=arrays["nu_integral"]
    )


def _arrays(terms: th.ExactTerms) -> dict[str, np.ndarray]:
    return {"initial": terms.initial, "eta_integral": terms.eta_integral, "nu_integral": terms.nu_integral}


def discrete_terms(
    adjacency: np.ndarray, k_o: float, dt: float, lags: int, ticks: int, observers: Sequence[int], weights: Weights
) -> th.ExactTerms:
    """:func:`discrete.lagged_terms`, through the host's cache (:mod:`zenfdi.cache`)."""
    inputs = {
        "algorithm": TERMS_VERSION,
        "adjacency": adjacency,
        "k_o": k_o,
        "dt": dt,
        "lags": lags,
        "ticks": ticks,
        "observers": list(observers),
        "weights": [weights.initial_error_bound, weights.model_uncertainty, weights.measurement_noise],
    }
    compute = lambda: _arrays(lagged_terms(adjacency, k_o, dt, lags, ticks, observers, weights))  # noqa: E731
    return _terms(cached("lagged-terms", inputs, compute))


def continuous_terms(
    laplacian_matrix: np.ndarray, k_o: float, dt: float, ticks: int, observers: Sequence[int]
) -> th.ExactTerms:
    """:func:`thresholds.exact_terms`, through the host's cache."""
    inputs = {"laplacian": laplacian_matrix, "k_o": k_o, "dt": dt, "ticks": ticks, "observers": list(observers)}
    compute = lambda: _arrays(th.exact_terms(laplacian_matrix, k_o, dt, ticks, observers))  # noqa: E731
    return _terms(cached("exact-terms", inputs, compute))


DECAYS_VERSION = 2  # of continuous.lyapunov_decays: 2, in closed form on an undirected graph


def cached_decays(laplacian_matrix: np.ndarray, k_o: float) -> np.ndarray:
    """:func:`continuous.lyapunov_decays`, through the host's cache, computed by one process of the host
    while the others wait for it: every agent of a run needs the same (N, 2), and at N = 200 it takes
    about 18 s on a directed graph (an N x N Lyapunov equation per target; 1.5 s undirected)."""
    inputs = {"algorithm": DECAYS_VERSION, "laplacian": laplacian_matrix, "k_o": k_o}
    compute = lambda: {"decay": th.lyapunov_decays(laplacian_matrix, k_o)}  # noqa: E731
    return cached("lyapunov-decays", inputs, compute, shared=True)["decay"]


def every_tick(values: np.ndarray, ticks: int) -> np.ndarray:
    """A table (T, ...) whose last row holds for every later tick, written out to ``ticks`` rows."""
    return values[np.minimum(np.arange(ticks), len(values) - 1)]


def scenario_error_bound(scenario: Scenario) -> float:
    """y_bar_0: ``thresholds.initial_error_bound`` if given, else :func:`continuous.initial_error_bound`
    from the placement's diameter."""
    if scenario.thresholds.initial_error_bound is not None:
        return scenario.thresholds.initial_error_bound
    return th.initial_error_bound(
        scenario.robots.count, placement_diameter(scenario.robots), scenario.plant.measurement_noise
    )


Route = Literal["paper", "calibrated", "continuous", "discrete", "bootstrapped", "window"]


def route(scenario: Scenario, age: AgeBound) -> Route:
    """Which bound the scenario's observers get: ``paper`` and ``calibrated`` as their modes say;
    ``exact`` without a proven age bound is the continuous-time bound of instant communication;
    with one, the exact bound of the constant-lag observer (``discrete``: fixed-lag reception with no
    lag window, or no lag), that of the synchronous observer bootstrapped over the lags
    (``bootstrapped``: the newest-message reception with lags), or that of the constant-lag observer
    bootstrapped over its lag window (``window``: fixed-lag reception with one); the last two need
    every observer's row."""
    mode = scenario.thresholds.mode
    if mode == "paper" or mode == "calibrated":  # noqa: PLR1714 - narrows the Literal for the type checker
        return mode
    if not age.proven:
        return "continuous"
    if scenario.agents.reception == "fixed_lag":
        return "window" if age.window else "discrete"
    if age.lags == 0:
        return "discrete"
    return "bootstrapped"


def threshold_table(
    scenario: Scenario, observers: Sequence[int], age: AgeBound, steady: np.ndarray | None
) -> th.ThresholdTable:
    """Thresholds of the scenario's :func:`route` for the 0-based ``observers``, on the agent tick grid;
    ``steady`` is the calibration (N, N) m of the ``calibrated`` mode (:func:`calibration_of`)."""
    observers = tuple(observers)
    lap = laplacian(scenario.adjacency())
    k_o, nu, eta = scenario.agents.k_o, scenario.plant.measurement_noise, scenario.plant.model_uncertainty
    y0 = scenario_error_bound(scenario)
    ticks = scenario.ticks + 1
    dt = scenario.agent_dt
    way = route(scenario, age)
    if way == "paper":
        values = th.paper_threshold(lap, k_o, nu, eta, y0, np.arange(ticks) * dt, observers, cached_decays(lap, k_o))
    elif way == "calibrated" and steady is not None:
        values = th.calibrated_threshold(continuous_terms(lap, k_o, dt, ticks, observers), observers, steady, y0)
    elif way == "continuous":
        values = th.exact_threshold(continuous_terms(lap, k_o, dt, ticks, observers), observers, k_o, nu, eta, y0)
    elif way in ("discrete", "bootstrapped", "window"):
        margin = 1.0 + scenario.thresholds.reentry_margin  # room for a violation's error term
        values = age_aware_threshold(scenario, observers, age, y0, way) * margin
    else:
        raise ValueError("calibrated thresholds need the calibration (calibration_of)")  # internal: a caller's slip
    return th.ThresholdTable(mode=scenario.thresholds.mode, values=values, observers=observers)


def age_aware_threshold(
    scenario: Scenario, observers: Sequence[int], age: AgeBound, y0: float, way: Route
) -> np.ndarray:
    """The exact bound of the observer as it runs (docs/math.md, "The observer as it
    runs"), by :func:`route`: the exact bound of the constant-lag observer (``discrete``), that of
    the synchronous observer bootstrapped over the lags (``bootstrapped``), or that of the
    constant-lag observer bootstrapped over the lag window (``window``); before the re-entry margin."""
    adjacency = scenario.adjacency()
    k_o, dt = scenario.agents.k_o, scenario.agent_dt
    nu = scenario.plant.measurement_noise + scenario.plant.model_uncertainty * age.pose_age  # the pose's own age
    eta = scenario.plant.model_uncertainty
    ticks = scenario.ticks + 1
    weights = Weights(initial_error_bound=y0, model_uncertainty=eta, measurement_noise=nu)
    if way == "discrete":
        terms = discrete_terms(adjacency, k_o, dt, age.lags, ticks, observers, weights)
        return th.exact_threshold(terms, observers, k_o, nu, eta, y0)
    if way == "window":
        return lag_window_threshold(adjacency, k_o, dt, age.lags, age.window, ticks, weights)[:, list(observers)]
    everyone = tuple(range(scenario.robots.count))  # the bootstrap couples every observer
    terms = discrete_terms(adjacency, k_o, dt, 0, ticks, everyone, weights)
    synchronous = every_tick(th.exact_threshold(terms, everyone, k_o, nu, eta, y0), ticks)  # stepped tick by tick
    kernels = residual_kernels(laplacian(adjacency), k_o, dt)
    return bootstrapped_threshold(synchronous, kernels, adjacency, k_o, dt, age.lags)[:, list(observers)]


WINDOW_VERSION = 1  # of window.window_threshold's numbers: part of their cache key


def lag_window_threshold(
    adjacency: np.ndarray, k_o: float, dt: float, lags: int, window: int, ticks: int, weights: Weights
) -> np.ndarray:
    """(T, N observers, K) :func:`window.window_threshold` over the exact bound of the constant-lag
    observer, every observer (the bootstrap couples them), through the host's cache."""
    everyone = tuple(range(adjacency.shape[0]))
    y0, eta, nu = weights.initial_error_bound, weights.model_uncertainty, weights.measurement_noise

    def compute() -> dict[str, np.ndarray]:
        terms = discrete_terms(adjacency, k_o, dt, lags, ticks, everyone, weights)
        exact = every_tick(th.exact_threshold(terms, everyone, k_o, nu, eta, y0), ticks)
        kernels = window_kernels(adjacency, k_o, dt, lags)
        return {"values": window_threshold(exact, kernels, adjacency, k_o, dt, window)}

    inputs = {
        "algorithm": [TERMS_VERSION, WINDOW_VERSION],
        "adjacency": adjacency,
        "k_o": k_o,
        "dt": dt,
        "lags": lags,
        "window": window,
        "ticks": ticks,
        "weights": [y0, eta, nu],
    }
    return cached("window-thresholds", inputs, compute, shared=True)["values"]


def bound_of_the_run(scenario: Scenario, age: AgeBound) -> np.ndarray:
    """(T, N observers, K) the proven bound of every observer before the re-entry margin (what a
    violation's error term is compared with, :mod:`zenfdi.orchestrator.analysis.guarantee`)."""
    way = route(scenario, age)
    if way not in ("discrete", "bootstrapped", "window"):
        raise ValueError(f"no proven bound on route {way!r}")  # internal: a caller's slip
    count = scenario.robots.count
    values = age_aware_threshold(scenario, range(count), age, scenario_error_bound(scenario), way)
    return every_tick(values, scenario.ticks + 1)


def thresholds_for(scenario: Scenario, observers: Sequence[int], age: AgeBound) -> th.ThresholdTable:
    """Read the calibration file named by the scenario if its mode needs one, then build the table."""
    return threshold_table(scenario, observers, age, calibration_of(scenario))
