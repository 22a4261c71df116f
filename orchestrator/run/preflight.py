"""What a run needs before anything starts, checked the same way by ``--check``, a real start and a
campaign's validation: an admissible age bound, in the ``calibrated`` mode a calibration file that
fits the scenario, and the memory and disk the run needs (:mod:`.footprint`). A refusal is one line
(a :class:`~zenfdi.errors.ZenfdiError`). What a user should know but does not stop a run is said by
:func:`warn_at_start`, once, when either runner starts."""

from __future__ import annotations

import logging
from pathlib import Path

from zenfdi.agents.thresholds.age import AgeBound, Runner, admit
from zenfdi.agents.thresholds.calibration import calibration_of
from zenfdi.orchestrator.run.footprint import check_footprint
from zenfdi.scenario import Scenario
from zenfdi.scenario.model import AUTO_RECEPTION_WHY, AUTO_WINDOW_WHY, delayed, steady

log = logging.getLogger(__name__)


def preflight(scenario: Scenario, runner: Runner, out: Path | None = None, agents_here: bool = True) -> AgeBound:
    """The age bound the run will use; raises what the agents would raise at their start, and when
    this host (with the traces under ``out``; agents too unless not ``agents_here``) cannot hold the run."""
    age = admit(scenario, runner)
    calibration_of(scenario)
    check_footprint(scenario, runner, age, out, agents_here)
    return age


def warn_at_start(scenario: Scenario, age: AgeBound) -> None:
    """One line for each thing a user should know before a run: a derived age bound that fell back to
    the instant-communication thresholds, a fault that cannot be observed."""
    if scenario.thresholds.mode == "exact" and age.requested == "derived" and not age.proven:
        log.warning("no proven threshold: %s", age.note)
    elif age.proven and age.note:  # proven, with no lag window: a late or lost Y voids the guarantee
        log.warning("%s", age.note)
    if scenario.agents.reception == "fixed_lag" and delayed(scenario.network):
        log.info("reception: fixed_lag (the default on delayed links: %s)", AUTO_RECEPTION_WHY)
        if age.proven and scenario.thresholds.lag_window == "auto" and steady(scenario.network):
            log.info("lag_window: auto is 0 s (%s)", AUTO_WINDOW_WHY)
    for index, fault in enumerate(scenario.faults):
        if fault.start >= scenario.duration:
            log.warning(
                "faults.%d starts at %g s, at or after the end of the run (%g s): it will be reported as not observed",
                index,
                fault.start,
                scenario.duration,
            )
