"""What a run needs before anything starts, checked the same way by ``--check``, a real start and a
campaign's validation: an admissible age bound, in the ``calibrated`` mode a calibration file that
fits the scenario, and the memory and disk the run needs (:mod:`.footprint`). A refusal is one line
(a :class:`~zenfdi.errors.ZenfdiError`)."""

from __future__ import annotations

from pathlib import Path

from zenfdi.agents.thresholds.age import AgeBound, Runner, admit
from zenfdi.agents.thresholds.calibration import load_calibration
from zenfdi.orchestrator.run.footprint import check_footprint
from zenfdi.scenario import Scenario


def preflight(scenario: Scenario, runner: Runner, out: Path | None = None, agents_here: bool = True) -> AgeBound:
    """The age bound the run will use; raises what the agents would raise at their start, and when
    this host (with the traces under ``out``; agents too unless not ``agents_here``) cannot hold the run."""
    age = admit(scenario, runner)
    path = scenario.calibration_path()
    if scenario.thresholds.mode == "calibrated" and path is not None:
        load_calibration(path, scenario)
    check_footprint(scenario, runner, age, out, agents_here)
    return age
