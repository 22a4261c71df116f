"""What a run needs before anything starts, checked the same way by ``--check``, a real start and a
campaign's validation: an admissible age bound and, in the ``calibrated`` mode, a calibration file that
fits the scenario. A refusal is one line (a :class:`~zenfdi.errors.ZenfdiError`)."""

from __future__ import annotations

from zenfdi.agents.age import AgeBound, Runner, admit
from zenfdi.agents.calibration import load_calibration
from zenfdi.scenario import Scenario


def preflight(scenario: Scenario, runner: Runner) -> AgeBound:
    """The age bound the run will use; raises what the agents would raise at their start."""
    age = admit(scenario, runner)
    path = scenario.calibration_path()
    if scenario.thresholds.mode == "calibrated" and path is not None:
        load_calibration(path, scenario)
    return age
