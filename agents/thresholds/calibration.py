"""Calibration files for the ``calibrated`` threshold mode.

A calibration file (JSON) holds, per observer i and target k, the largest fault-free residual seen
after the initial transient in calibration runs, and the margin it was multiplied by. It records what
it was made for (team size, graph, gains, agent rate, plant model, noise) and is refused for a
scenario that differs in any of those: a calibration made at another rate gives false alarms.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from zenfdi.errors import CalibrationError
from zenfdi.scenario import Scenario
from zenfdi.scenario.io import read_limited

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
        "reception": scenario.agents.reception,
        "measurement_noise": scenario.plant.measurement_noise,
        "model_uncertainty": scenario.plant.model_uncertainty,
    }


def load_calibration(path: Path, scenario: Scenario) -> np.ndarray:
    """The (N, N) m steady part ``margin x max residual`` of a calibration file that fits ``scenario``."""
    try:
        data = json.loads(read_limited(path))
    except ValueError as exc:  # too large, or not UTF-8; json.JSONDecodeError is a ValueError too
        if isinstance(exc, json.JSONDecodeError):
            raise CalibrationError(
                f"thresholds.calibration: expected JSON in {path} but found invalid text ({exc.msg})"
            ) from None
        raise CalibrationError(f"thresholds.calibration: {path}: {str(exc)[:120]}") from None
    except OSError as exc:
        raise CalibrationError(
            f"thresholds.calibration: cannot read {path} ({exc.strerror}); make it with `zenfdi calibrate SCENARIO`"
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


def calibration_of(scenario: Scenario) -> np.ndarray | None:
    """The calibration (N, N) m the scenario's mode needs (None but in ``calibrated`` mode): the one
    check that ``calibrated`` has a file, and that the file fits the scenario."""
    if scenario.thresholds.mode != "calibrated":
        return None
    path = scenario.calibration_path()
    if path is None:
        raise CalibrationError(
            "thresholds.calibration: expected a calibration file for mode 'calibrated' but found none"
        )
    return load_calibration(path, scenario)
