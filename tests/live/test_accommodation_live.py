"""Accommodation after isolation (issue 23) on the emulator: a short live run of an exclusion and of a
compensation (real local Zenoh processes; they wait on the run's end, bounded in time), scored from what
the agents report to the orchestrator (``accommodation.json``, the lockstep runner's scorer)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import CONFIGS
from tests.support.processes import Zenfdi
from zenfdi.orchestrator.analysis.accommodation import read_accommodation
from zenfdi.orchestrator.results.alarm_log import read_alarm_log
from zenfdi.orchestrator.results.summary import AlarmRecord

pytestmark = pytest.mark.integration

# --- the emulator: a short live run of each ---------------------------------------------------------------

LIVE_FAULTS = "[{robot: 3, kind: additive, vector: [0.3, 0.3], start: 8.0}, {robot: 2, kind: stop, start: 10.0}]"


def live(tmp_path, processes, mode: str) -> tuple[list[str], Path]:
    out = tmp_path / mode
    settings = ["duration=30", f"accommodation.mode={mode}", f"faults={LIVE_FAULTS}"]  # robot 2 excluded at ~20 s
    args = [arg for setting in settings for arg in ("--set", setting)]
    run = Zenfdi(
        "run",
        str(CONFIGS / "accommodation.yaml"),
        "--out",
        str(out),
        "--no-figures",
        "--log-level",
        "info",
        *args,
        registry=processes,
    )
    assert run.wait(timeout=150) == 0, "\n".join(run.lines[-20:])
    return run.lines, out


def test_exclusion_on_the_emulator_every_agent_switches_at_the_same_tick_and_the_line_closes_up(tmp_path, processes):
    lines, out = live(tmp_path, processes, "exclude")
    switches = {}
    for line in lines:
        found = re.search(r"robot (\d+): exclude robot (\d+) at t = ([0-9.]+) s", line)
        if found:
            switches.setdefault(int(found.group(2)), {})[int(found.group(1))] = float(found.group(3))
    assert set(switches) == {2, 3}, lines[-30:]
    for robot in (2, 3):
        assert {1, 4, 5} <= set(switches[robot]) and len(set(switches[robot].values())) == 1, switches
    score = read_accommodation(out)  # what the agents reported to the orchestrator, scored
    assert score is not None and score["reported_by"] == [1, 2, 3, 4, 5], score
    excluded = {e["robot"]: e for e in score["excluded"]}
    assert set(excluded) == {2, 3} and score["excluded_wrongly"] == [], score["excluded"]
    assert {1, 4, 5} <= set(excluded[2]["by"]) and {1, 2, 4, 5} <= set(excluded[3]["by"]), score["excluded"]
    assert excluded[2]["t"] == pytest.approx(switches[2][1], abs=1e-6) and excluded[2]["onset_to_exclusion"] > 0
    assert score["false_alarms_after_switch"] == []
    with np.load(out / "accommodation.npz") as series:
        assert series["members"][-1].tolist() == [True, False, False, True, True]
    # the stopped robot's exclusion is the last switch: the formation error of the three that remain comes
    # back within 10 s. The fault-free level is no yardstick here: with the first onset at 8 s its window
    # holds the initial convergence. The lockstep runner's run of this scenario ends 0.004 m off; on a
    # loaded machine the emulator's agents miss ticks at a switch, whose commands the plant never applies
    # while the observers integrate them, and the team ends up to 0.08 m off (docs/accommodation.md, "on
    # the emulator"). A line that did not close up would leave a gap of 0.8 m where robots 2 and 3 were.
    assert excluded[2]["recovery"] is not None and excluded[2]["recovery"] <= 10.0, excluded[2]
    assert score["final_formation_error"] < 0.15, score
    with np.load(out / "traces" / "plant.npz") as plant:
        final = plant["points"][-1]
    along = np.sort(final[[0, 3, 4], 1])
    assert np.allclose(np.diff(along), 0.4, atol=0.15)  # robots 1, 4, 5: the line of three, 0.4 m apart


def test_compensation_on_the_emulator_settles_and_the_alarms_on_the_robot_clear(tmp_path, processes):
    lines, out = live(tmp_path, processes, "compensate")
    assert any(re.search(r"robot 3: settled robot 3", line) for line in lines), lines[-30:]
    alarms = [a for a in read_alarm_log(out / "alarms.jsonl") if isinstance(a, AlarmRecord) and a.target == 3]
    cleared = {a.observer for a in alarms if not a.raised and a.t > 8.0}
    assert {1, 2, 4, 5} <= cleared
    score = read_accommodation(out)
    assert score is not None and score["excluded"] == [] and score["excluded_wrongly"] == [], score
    settled = {c["robot"]: c for c in score["compensated"] if c["settled"] is not None}
    assert 3 in settled and settled[3]["onset_to_settled"] > 0 and np.allclose(settled[3]["phi_hat"], 0.3, atol=0.1)
