"""Calibration of the ``calibrated`` threshold mode (``zenfdi calibrate``).

Procedure: the scenario with its faults removed is run ``runs`` times in the lockstep runner, at the
scenario's own agent rate and integration, on seeds ``CALIBRATION_SEED_BASE + j`` (disjoint from the
evaluation seeds, which are below that base). For every observer i and target k the largest residual
``||Gamma_k r_i||`` after ``transient`` s is kept; the file stores it and ``margin x`` it. The mode's
threshold is then ``margin x max_ik + ||Gamma_i L_bar_k e^{-k_o L_bar_k t}|| y_bar_0`` (the rigorous
initial-condition term covers the transient).
"""

from __future__ import annotations

import datetime as dt
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from zenfdi.agents.thresholds.calibration import FORMAT, fingerprint
from zenfdi.errors import CalibrationError
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.scenario import Scenario

CALIBRATION_SEED_BASE = 1_000_000


def calibrate(
    scenario: Scenario, runs: int = 5, margin: float = 1.5, transient: float = 10.0, command: str = ""
) -> dict[str, Any]:
    if runs < 1:
        raise CalibrationError(f"--runs: expected at least 1 but found {runs}")
    if margin < 1.0:
        raise CalibrationError(f"--margin: expected at least 1.0 but found {margin}")
    if not 0 <= transient < scenario.duration:
        raise CalibrationError(
            f"--transient: expected 0 <= transient < duration={scenario.duration} but found {transient}"
        )
    count = scenario.robots.count
    exact = scenario.thresholds.model_copy(update={"mode": "exact"})
    healthy = scenario.model_copy(update={"faults": [], "thresholds": exact})
    largest = np.zeros((count, count))
    seeds = [CALIBRATION_SEED_BASE + j for j in range(runs)]
    with tempfile.TemporaryDirectory(prefix="zenfdi-calibrate-") as tmp:
        for seed in seeds:
            run = healthy.model_copy(update={"seed": seed})
            out = Path(tmp) / f"seed-{seed}"
            simulate(run, out, figures=False)
            for i in range(1, count + 1):
                with np.load(out / "traces" / f"observer-{i}.npz") as trace:
                    after = trace["t"] >= transient
                    largest[i - 1] = np.maximum(largest[i - 1], trace["residual"][after].max(axis=0))
    return {
        "format": FORMAT,
        "version": 1,
        "scenario": scenario.name,
        "made_for": fingerprint(scenario),
        "runner": "lockstep",
        "seeds": seeds,
        "transient": transient,
        "margin": margin,
        "max_residual": largest.tolist(),
        "steady": (margin * largest).tolist(),
        "command": command,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }


def write_calibration(data: dict[str, Any], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
