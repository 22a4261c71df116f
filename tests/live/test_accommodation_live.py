"""Accommodation after isolation (issue 23) on the emulator: a short live run of an exclusion and of a
compensation (real local Zenoh processes; they wait on the run's end, bounded in time)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import CONFIGS
from tests.support.processes import Zenfdi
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
    with np.load(out / "traces" / "plant.npz") as plant:
        final = plant["points"][-1]
    along = np.sort(final[[0, 3, 4], 1])
    assert np.allclose(np.diff(along), 0.4, atol=0.06)  # robots 1, 4, 5: the line of three, 0.4 m apart


def test_compensation_on_the_emulator_settles_and_the_alarms_on_the_robot_clear(tmp_path, processes):
    lines, out = live(tmp_path, processes, "compensate")
    assert any(re.search(r"robot 3: settled robot 3", line) for line in lines), lines[-30:]
    alarms = [a for a in read_alarm_log(out / "alarms.jsonl") if isinstance(a, AlarmRecord) and a.target == 3]
    cleared = {a.observer for a in alarms if not a.raised and a.t > 8.0}
    assert {1, 2, 4, 5} <= cleared
