"""Inputs a careless user gives (issue 20, items 10-15): each refused in one line saying what was expected
and what was found, never a traceback, never a silent reading."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from tests.conftest import CONFIGS, scenario_variant
from tests.live.test_robustness import SCENARIO, one_line_error, zenfdi
from zenfdi.errors import ScenarioError
from zenfdi.graph import both_ways
from zenfdi.orchestrator.campaign.spec import load_campaign
from zenfdi.orchestrator.run.inject import InjectionDesk
from zenfdi.scenario import read_yaml
from zenfdi.wire import messages as msg
from zenfdi.wire.keys import Keys

# --- item 10: duplicate keys, bools and numeric strings ---------------------------------------------


def test_a_key_given_twice_is_refused_where_it_repeats(tmp_path):
    path = tmp_path / "twice.yaml"
    path.write_text("name: x\nduration: 3\nrobots: {count: 5, count: 6}\n")
    with pytest.raises(ScenarioError, match=r"found the key 'count' twice at line 3"):
        read_yaml(path)
    path.write_text("name: x\nduration: 3\nduration: 4\n")
    with pytest.raises(ScenarioError, match=r"found the key 'duration' twice at line 3"):
        read_yaml(path)


@pytest.mark.parametrize(
    "override",
    [
        {"faults": [{"robot": True, "kind": "stop", "start": 1.0}]},
        {"faults": [{"robot": "1", "kind": "stop", "start": 1.0}]},
        {"robots__count": True},
        {"robots__count": "5"},
        {"graph": {"kind": "arcs", "arcs": [[1, 2], [2, True], [True, 1]]}},
        {"graph": {"kind": "ring", "undirected": 1}},
        {"network__down": [{"from": "1", "to": 2, "start": 1.0}]},
        {"seed": False},
    ],
)
def test_a_bool_or_a_numeric_string_is_no_robot_number_nor_flag(override):
    with pytest.raises(ScenarioError, match=r"valid integer|valid boolean"):
        scenario_variant(**override)


def test_inject_refuses_a_bool_as_robot_number():
    desk = InjectionDesk(scenario_variant(), Keys("inputs"), lambda: 5.0)
    request = msg.encode(msg.InjectRequest(action="fault", entry={"robot": True, "kind": "stop"}))
    answer = msg.decode(msg.InjectAnswer, desk.handle(request), msg.Expect.process(0))
    assert not answer.ok and "robot" in answer.message and "integer" in answer.message, answer.message
    assert desk.faults == list(desk.scenario.faults)  # nothing stopped robot 1


# --- item 11: one line instead of a traceback --------------------------------------------------------


def test_a_5000_deep_dotted_key_is_one_line(tmp_path):
    key = ".".join(["a"] * 5000)
    error = one_line_error(zenfdi("simulate", SCENARIO, "--out", str(tmp_path / "o"), "--set", f"{key}=1", "--check"))
    assert "at most 32 parts but found 5000" in error, error


def test_a_huge_fault_index_is_one_line():
    error = one_line_error(zenfdi("inject", "--run", "x", "end-fault", "99999999999999999999999"))
    assert "expected a fault index" in error, error


def write_campaign(tmp_path, **changes) -> str:
    spec = {
        "name": "inputs",
        "base": str(CONFIGS / "paper-simulation.yaml"),
        "seeds": [0],
        "set": {"duration": 4.0},
        **changes,
    }
    path = tmp_path / "campaign.yaml"
    path.write_text(yaml.safe_dump(spec))
    return str(path)


def test_repeated_seeds_are_refused_before_any_run(tmp_path):
    error = one_line_error(
        zenfdi("campaign", write_campaign(tmp_path, seeds=[0, 0]), "--out", str(tmp_path / "o"), "--jobs", "2")
    )
    assert "expected distinct seeds but found 0 twice" in error, error
    assert not (tmp_path / "o").exists()


# --- item 12: bounded reads ---------------------------------------------------------------------


def test_dev_zero_as_scenario_or_calibration_is_one_line(tmp_path):
    error = one_line_error(zenfdi("simulate", "/dev/zero", "--out", str(tmp_path / "o"), "--check"))
    assert "/dev/zero" in error and "at most 16 MB" in error, error
    calibrated = ["--set", "thresholds.mode=calibrated", "--set", "thresholds.calibration=/dev/zero"]
    error = one_line_error(zenfdi("simulate", SCENARIO, "--out", str(tmp_path / "o"), *calibrated, "--check"))
    assert "/dev/zero" in error and "at most 16 MB" in error, error


# --- item 13: an undirected graph is its explicit arcs ------------------------------------------------


def test_an_undirected_complete_graph_is_every_arc_once_in_order():
    count = 200
    half = [(j, i) for j in range(1, count + 1) for i in range(j + 1, count + 1)]
    arcs = both_ways(half)
    assert len(arcs) == count * (count - 1) == len(set(arcs))
    assert set(arcs) == {(j, i) for j in range(1, count + 1) for i in range(1, count + 1) if i != j}
    assert arcs[:4] == [(1, 2), (2, 1), (1, 3), (3, 1)]  # first appearance first, as before


# --- item 14: campaign grids ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"sweep": {f"faults.0.vector.{k}": list(range(100)) for k in (0, 1)} | {"duration": list(range(1, 10_001))}},
         "at most 10000 runs in the grid but found 100000000"),
        ({"sweep": {"seed": [1, 2]}}, "sweep.seed: the seeds of a campaign are its `seeds:` list"),
        ({"variants": {"a": {"seed": 3}}}, "variants.a.seed"),
        ({"margins": [-1, 0]}, "margins"),
    ],
)  # fmt: skip
def test_campaigns_that_cannot_mean_what_they_say_are_refused_at_once(tmp_path, changes, expected):
    with pytest.raises(ScenarioError, match="campaign") as refused:
        load_campaign(Path(write_campaign(tmp_path, **changes)))
    assert expected in str(refused.value), refused.value


# --- item 15: impossible windows, absurd waypoints, a wait that never ends ----------------------------


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ({"network__down": [{"from": 1, "to": 2, "start": 20.0, "end": 10.0}]}, "expected a time after start=20"),
        ({"network__switching": [{"arc": [1, 3], "present": [[30.0, 10.0]]}]}, "expected a time after start=30"),
        ({"network__partitions": [{"groups": [[1, 2, 3], []], "start": 1.0}]}, "none empty"),
        ({"network__partitions": [{"groups": [[1, 2], [2, 3]], "start": 1.0}]}, "each robot in one group"),
        ({"network__partitions": [{"groups": [[1, 2], [3]], "start": 5.0, "end": 5.0}]}, "after start=5"),
        ({"task__centroid": {"kind": "waypoints", "points": [[0.0, 0.0, 0.0], [10.0, 1e308, 0.0]]}}, "|x|, |y|"),
    ],
)
def test_impossible_windows_and_absurd_waypoints_are_refused(override, expected):
    with pytest.raises(ScenarioError) as refused:
        scenario_variant(**override)
    assert expected in str(refused.value), refused.value


@pytest.mark.parametrize("wait", ["nan", "inf", "-1", "1e9"])
def test_a_wait_that_would_never_end_is_refused(tmp_path, wait):
    error = one_line_error(zenfdi("run", SCENARIO, "--out", str(tmp_path / "o"), "--wait", wait, "--check"))
    assert "--wait: expected a number of seconds in (0, 86400]" in error, error
