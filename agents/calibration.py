"""Calibration files for the ``calibrated`` threshold mode, and building any mode's threshold table.

A calibration file (JSON) holds, per observer i and target k, the largest fault-free residual seen
after the initial transient in calibration runs, and the margin it was multiplied by. It records what
it was made for (team size, graph, gains, agent rate, plant model, noise) and is refused for a
scenario that differs in any of those: a calibration made at another rate gives false alarms.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from zenfdi.agents import thresholds as th
from zenfdi.errors import CalibrationError
from zenfdi.graph import laplacian
from zenfdi.placement import placement_diameter
from zenfdi.scenario import Scenario

FORMAT = "zenfdi-calibration"


def fingerprint(scenario: Scenario) -> dict[str, Any]:
    """What a calibration depends on; two scenarios with equal fingerprints can share one."""
    return {
        "robots": scenario.robots.count,
        "arcs": sorted([list(a) for a in scenario.arcs()]),
        "agent_rate": scenario.agents.rate,
        "plant_rate": scenario.plant.rate,
        "plant_model": scenario.plant.model,
        "k_o": scenario.agents.k_o,
        "k_c": scenario.agents.k_c,
        "measurement_noise": scenario.plant.measurement_noise,
        "model_uncertainty": scenario.plant.model_uncertainty,
    }


def load_calibration(path: Path, scenario: Scenario) -> np.ndarray:
    """The (N, N) m steady part ``margin x max residual`` of a calibration file that fits ``scenario``."""
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise CalibrationError(
            f"thresholds.calibration: cannot read {path} ({exc.strerror}); make it with `zenfdi calibrate SCENARIO`"
        ) from None
    except json.JSONDecodeError as exc:
        raise CalibrationError(
            f"thresholds.calibration: expected JSON in {path} but found invalid text ({exc.msg})"
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CalibrationError(f"thresholds.calibration: expected a {FORMAT} file but {path} is not one")
    expected = fingerprint(scenario)
    for name, value in expected.items():
        if data.get("made_for", {}).get(name) != value:
            raise CalibrationError(
                f"thresholds.calibration: {path} was made for {name}={data.get('made_for', {}).get(name)!r} "
                f"but the scenario has {value!r}; recalibrate with `zenfdi calibrate`"
            )
    steady = np.asarray(data.get("steady"), dtype=float)
    count = scenario.robots.count
    if steady.shape != (count, count) or not np.isfinite(steady).all():
        raise CalibrationError(
            f"thresholds.calibration: expected steady of shape ({count}, {count}) but found {steady.shape}"
        )
    return steady


def threshold_table(
    scenario: Scenario, observers: Sequence[int], steady: np.ndarray | None = None
) -> th.ThresholdTable:
    """Thresholds of the scenario's mode for the 0-based ``observers``, on the agent tick grid.

    ``steady`` is the calibration (N, N) m, needed only in ``calibrated`` mode.
    """
    observers = tuple(observers)
    lap = laplacian(scenario.adjacency())
    k_o, nu, eta = scenario.agents.k_o, scenario.plant.measurement_noise, scenario.plant.model_uncertainty
    y0 = initial_error_bound(scenario)
    ticks = scenario.ticks + 1
    mode = scenario.thresholds.mode
    if mode == "paper":
        times = np.arange(ticks) * scenario.agent_dt
        values = th.paper_threshold(lap, k_o, nu, eta, y0, times, observers)
    else:
        terms = th.exact_terms(lap, k_o, scenario.agent_dt, ticks, observers)
        if mode == "exact":
            values = th.exact_threshold(terms, observers, k_o, nu, eta, y0)
        else:
            if steady is None:
                raise CalibrationError("thresholds.calibration: calibrated mode needs a calibration but none was given")
            values = th.calibrated_threshold(terms, observers, steady, y0)
    return th.ThresholdTable(mode=mode, values=values, observers=observers)


def initial_error_bound(scenario: Scenario) -> float:
    """``thresholds.initial_error_bound`` if given, else the bound from the placement's diameter."""
    if scenario.thresholds.initial_error_bound is not None:
        return scenario.thresholds.initial_error_bound
    return th.initial_error_bound(
        scenario.robots.count, placement_diameter(scenario.robots), scenario.plant.measurement_noise
    )


def thresholds_for(scenario: Scenario, observers: Sequence[int]) -> th.ThresholdTable:
    """Read the calibration file named by the scenario if its mode needs one, then build the table."""
    steady = None
    if scenario.thresholds.mode == "calibrated":
        path = scenario.calibration_path()
        if path is None:
            raise CalibrationError(
                "thresholds.calibration: expected a calibration file for mode 'calibrated' but found none"
            )
        steady = load_calibration(path, scenario)
    return threshold_table(scenario, observers, steady)
