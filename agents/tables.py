"""Each observer's thresholds on its tick grid, in the scenario's mode and for its age bound."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from zenfdi.agents import thresholds as th
from zenfdi.agents.age import AgeBound
from zenfdi.agents.calibration import load_calibration
from zenfdi.agents.discrete import bootstrapped_threshold, discrete_exact_terms, residual_kernels
from zenfdi.errors import CalibrationError
from zenfdi.graph import laplacian
from zenfdi.placement import placement_diameter
from zenfdi.scenario import Scenario


def initial_error_bound(scenario: Scenario) -> float:
    """``thresholds.initial_error_bound`` if given, else the bound from the placement's diameter."""
    if scenario.thresholds.initial_error_bound is not None:
        return scenario.thresholds.initial_error_bound
    return th.initial_error_bound(
        scenario.robots.count, placement_diameter(scenario.robots), scenario.plant.measurement_noise
    )


def threshold_table(
    scenario: Scenario, observers: Sequence[int], age: AgeBound, steady: np.ndarray | None = None
) -> th.ThresholdTable:
    """Thresholds of the scenario's mode for the 0-based ``observers``, on the agent tick grid.

    ``exact`` with a proven age bound is the discrete-time bound for lags up to ``age.lags``
    (bootstrapped when above 0, which needs every observer's row); otherwise the continuous-time bound
    of instant communication. ``steady`` is the calibration (N, N) m, needed only in ``calibrated`` mode.
    """
    observers = tuple(observers)
    lap = laplacian(scenario.adjacency())
    k_o, nu, eta = scenario.agents.k_o, scenario.plant.measurement_noise, scenario.plant.model_uncertainty
    y0 = initial_error_bound(scenario)
    ticks = scenario.ticks + 1
    dt = scenario.agent_dt
    mode = scenario.thresholds.mode
    if mode == "paper":
        values = th.paper_threshold(lap, k_o, nu, eta, y0, np.arange(ticks) * dt, observers)
    elif mode == "calibrated":
        if steady is None:
            raise CalibrationError("thresholds.calibration: calibrated mode needs a calibration but none was given")
        values = th.calibrated_threshold(th.exact_terms(lap, k_o, dt, ticks, observers), observers, steady, y0)
    elif not age.proven:
        values = th.exact_threshold(th.exact_terms(lap, k_o, dt, ticks, observers), observers, k_o, nu, eta, y0)
    else:
        nu_used = nu + eta * age.pose_age  # the own pose may be up to pose_age s off its tick
        solved = observers if age.lags == 0 else tuple(range(scenario.robots.count))
        terms = discrete_exact_terms(lap, k_o, dt, ticks, solved)
        values = th.exact_threshold(terms, solved, k_o, nu_used, eta, y0)
        if age.lags:
            kernels = residual_kernels(lap, k_o, dt)
            values = bootstrapped_threshold(values, kernels, scenario.adjacency(), k_o, dt, age.lags)[
                :, list(observers)
            ]
    return th.ThresholdTable(mode=mode, values=values, observers=observers)


def thresholds_for(scenario: Scenario, observers: Sequence[int], age: AgeBound) -> th.ThresholdTable:
    """Read the calibration file named by the scenario if its mode needs one, then build the table."""
    steady = None
    if scenario.thresholds.mode == "calibrated":
        path = scenario.calibration_path()
        if path is None:
            raise CalibrationError(
                "thresholds.calibration: expected a calibration file for mode 'calibrated' but found none"
            )
        steady = load_calibration(path, scenario)
    return threshold_table(scenario, observers, age, steady)
