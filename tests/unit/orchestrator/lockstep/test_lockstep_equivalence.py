"""The lockstep runner (the team's core as one batch, messages handed over undecoded) against the
reference runner (the emulator's agent and plant nodes, one by one, every message through the
in-memory bus): the same results, file by file, over scenarios that exercise every rule they share."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import scenario_variant
from tests.support.reference import simulate_with_nodes
from zenfdi.orchestrator.lockstep.runner import simulate

IMPAIRED = {
    "default": {"delay": 0.04, "loss": 0.2, "jitter": {"kind": "uniform", "scale": 0.03}},
    "links": [{"from": 1, "to": 2, "duplicate": 0.3, "reorder": 0.3, "reorder_delay": 0.05}],
    "partitions": [{"groups": [[1, 2, 3], [4, 5]], "start": 3.0, "end": 5.0}],
    "down": [{"from": 4, "to": 2, "start": 6.0, "end": 7.5}],
}
EVERY_FAULT = [
    {"robot": 1, "kind": "biased_y", "vector": [0.3, 0.0], "block": 4, "start": 2.0, "end": 5.0},
    {"robot": 5, "kind": "frozen_y", "start": 3.0, "end": 6.0},
    {"robot": 2, "kind": "silent", "start": 4.0, "end": 5.5},
    {"robot": 3, "kind": "ramp", "rate": [0.05, 0.0], "start": 1.0},
    {"robot": 4, "kind": "pose_bias", "vector": [0.1, 0.0], "start": 2.5, "end": 4.0},
    {"robot": 4, "kind": "frozen_pose", "start": 6.0, "end": 7.0},
    {"robot": 5, "kind": "intermittent", "vector": [0.3, 0.0], "period": 2.0, "on": 0.5, "start": 1.0},
    {"robot": 1, "kind": "effectiveness", "factor": 0.3, "start": 5.0},
    {"robot": 2, "kind": "stop", "start": 7.0, "end": 8.5},
    {"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 0.0215},  # between two plant steps
]
EARLY = [
    {"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 2.0, "end": 6.0},
    {"robot": 2, "kind": "stop", "start": 3.0},
]
CASES: dict[str, tuple[str, dict[str, Any]]] = {
    "paper-faults": ("paper-simulation", {"duration": 35.0}),
    "every-fault": ("paper-simulation", {"duration": 10.0, "faults": EVERY_FAULT}),
    "impaired-newest": ("paper-simulation", {"duration": 10.0, "network": IMPAIRED, "faults": EARLY}),
    "impaired-fixed-lag": (
        "paper-simulation",
        {
            "duration": 10.0,
            "network": IMPAIRED,
            "agents__reception": "fixed_lag",
            "thresholds__max_age": 0.12,
            "faults": EARLY,
        },
    ),
    "recovery": (  # requests and answers on the memory bus, both legs through the emulated link
        "paper-simulation",
        {
            "duration": 10.0,
            "network": IMPAIRED,
            "agents__reception": "fixed_lag",
            "agents__recovery": {"enabled": True, "max_requests": 1},
            "thresholds__max_age": 0.2,
            "thresholds__lag_window": 0.0,
            "faults": EARLY,
        },
    ),
    "recovery-ring": (  # on arcs both ways: requests and answers ride the Y, through the Y's own link
        "paper-simulation",
        {
            "duration": 10.0,
            "graph": {"kind": "ring"},
            "network": {"default": {"delay": 0.03, "loss": 0.3}, "down": IMPAIRED["down"]},
            "agents__reception": "fixed_lag",
            "agents__recovery": {"enabled": True, "max_requests": 1},
            "thresholds__max_age": 0.2,
            "thresholds__lag_window": 0.0,
            "faults": [*EARLY, EVERY_FAULT[2]],  # robot 2 silent for a while: nothing carries its requests
        },
    ),
    "unbounded-jitter": (
        "paper-simulation",
        {"duration": 10.0, "network__default": {"jitter": {"kind": "exponential", "scale": 0.02}}, "faults": EARLY},
    ),
    "switching-and-timeout": (
        "paper-simulation",
        {
            "duration": 10.0,
            "network__switching": [{"arc": [3, 1], "present": [[2.0, 4.0]]}],
            "network__neighbour_timeout": 0.05,
            "network__default": {"loss": 0.5},
            "faults": EARLY,
        },
    ),
    "max-age-off": ("paper-simulation", {"duration": 12.0, "thresholds__max_age": "off", "faults": EARLY}),
    "paper-threshold": ("paper-simulation", {"duration": 10.0, "thresholds__mode": "paper", "faults": EARLY}),
    "calibrated": (
        "paper-simulation",
        {
            "duration": 25.0,
            "thresholds__mode": "calibrated",
            "thresholds__calibration": "paper-simulation.calibration.json",
        },
    ),
    "directed-ring": (
        "paper-simulation",
        {"duration": 10.0, "robots__count": 6, "graph": {"kind": "directed_ring"}, "faults": EVERY_FAULT[3:6]},
    ),
    "command-timeouts": (
        "paper-simulation",
        {
            "duration": 10.0,
            "agents__rate": 6.0,
            "plant__rate": 60.0,
            "plant__command_timeout": 0.1,
            "faults": EARLY,
        },
    ),
    "unicycles": ("paper-experiment", {"duration": 90.0, "seed": 3}),
}


def files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("case", list(CASES))
def test_the_batched_runner_gives_what_the_nodes_give(tmp_path, case):
    name, overrides = CASES[case]
    scenario = scenario_variant(name, **overrides)
    fast, nodes = simulate(scenario, tmp_path / "fast", figures=False, mcap=False), None
    nodes = simulate_with_nodes(scenario, tmp_path / "nodes", figures=False)
    assert fast == nodes
    mine, theirs = files(tmp_path / "fast"), files(tmp_path / "nodes")
    assert list(mine) == list(theirs)
    for path in mine:
        if path.endswith(".npz"):
            with np.load(tmp_path / "fast" / path) as a, np.load(tmp_path / "nodes" / path) as b:
                assert a.files == b.files
                for key in a.files:
                    assert np.array_equal(a[key], b[key]), (path, key)
        else:
            assert mine[path] == theirs[path], path
    assert fast.alarms_raised > 0 or case == "paper-threshold"  # there were alarms to compare (paper's (35): none)
    if case == "recovery":  # Y were asked for, lost on either leg, and recovered in time
        assert fast.recovery is not None, fast.recovery
        assert fast.recovery.in_time > 0 and fast.recovery.lost_request > 0 and fast.recovery.lost_reply > 0
    if case == "recovery-ring":  # asked inside the Y, answered inside the Y, recovered in time
        assert fast.recovery is not None, fast.recovery
        assert fast.recovery.in_time > 0 and fast.recovery.lost_request == fast.recovery.lost_reply == 0
    if case == "command-timeouts":
        assert fast.plant is not None and fast.plant.events  # the plant stopped robots between commands
