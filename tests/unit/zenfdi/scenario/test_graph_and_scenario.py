"""Scenario validation and the communication graph."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import CONFIGS, scenario_variant
from zenfdi import graph
from zenfdi.cli import main
from zenfdi.errors import ScenarioError
from zenfdi.placement import initial_positions
from zenfdi.scenario import load_scenario


def test_named_graphs_have_the_expected_in_degrees():
    assert np.diag(graph.laplacian(graph.adjacency(graph.named_arcs("directed_ring", 5), 5))).tolist() == [1] * 5
    assert np.diag(graph.laplacian(graph.adjacency(graph.named_arcs("ring", 5), 5))).tolist() == [2] * 5
    assert np.diag(graph.laplacian(graph.adjacency(graph.named_arcs("complete", 4), 4))).tolist() == [3] * 4
    line = graph.adjacency(graph.named_arcs("line", 4), 4)
    assert np.allclose(line, line.T) and line.sum() == 6


def test_laplacian_rows_sum_to_zero_and_arcs_mean_i_receives_from_j():
    adjacency = graph.adjacency([(1, 2)], 3)  # 1 -> 2: robot 2 receives from robot 1
    assert adjacency[1, 0] == 1 and adjacency[0, 1] == 0
    assert np.allclose(graph.laplacian(adjacency).sum(axis=1), 0)


def test_not_strongly_connected_names_the_unreachable_robots():
    with pytest.raises(ScenarioError, match=r"robots 4, 5 cannot be reached from robot 1"):
        scenario_variant(graph={"kind": "arcs", "arcs": [[1, 2], [2, 3], [3, 1], [4, 5], [5, 4]]})
    with pytest.raises(ScenarioError, match=r"robot 1 cannot be reached from robots 5"):
        scenario_variant(graph={"kind": "arcs", "arcs": [[1, 2], [2, 3], [3, 4], [4, 1], [1, 5]]})


def test_shipped_paper_graph_keeps_some_robots_away_from_2_and_3():
    scenario = load_scenario(CONFIGS / "paper-simulation.yaml")
    touching = {r for arc in scenario.arcs() for r in arc if {2, 3} & set(arc)}
    assert {4, 5} - touching or {5} - touching


@pytest.mark.parametrize(
    "override, field",
    [
        ({"robots__colour": "red"}, "robots.colour"),
        ({"task__centroid__center": [1.0, 2.0, 3.0]}, "task.centroid.sinusoid.center"),
        ({"graph": {"kind": "arcs", "arcs": [[1, 2], [2, 1], [3, 4], [4, 5], [5, 3]]}}, "graph"),
        ({"faults__0__robot": 6}, "faults.0.robot"),
        ({"agents__k_o": -2.0}, "agents.k_o"),
        ({"plant__rate": 75.0}, "plant.rate"),
    ],
)
def test_bad_scenario_exits_non_zero_with_one_line_naming_the_field(tmp_path, capsys, override, field):
    import yaml

    from zenfdi.scenario import read_yaml, set_dotted

    data = read_yaml(CONFIGS / "paper-simulation.yaml")
    for key, value in override.items():
        data = set_dotted(data, key.replace("__", "."), value)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    code = main(["simulate", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert len(err.splitlines()) == 1, err
    assert field in err, err
    assert not (tmp_path / "out").exists()


def test_wrong_vector_length_says_expected_and_found():
    with pytest.raises(ScenarioError, match=r"expected a 2-vector \[x, y\] but found 3 numbers"):
        scenario_variant(faults=[{"robot": 3, "kind": "additive", "vector": [0.3, 0.3, 0.1], "start": 20.0}])


def test_unknown_fault_kind_and_bad_window_are_rejected():
    with pytest.raises(ScenarioError, match=r"faults\.0"):
        scenario_variant(faults=[{"robot": 3, "kind": "explode", "start": 20.0}])
    with pytest.raises(ScenarioError, match=r"end: expected a time after start=20.0 but found 10.0"):
        scenario_variant(faults=[{"robot": 3, "kind": "stop", "start": 20.0, "end": 10.0}])


def test_seeded_placement_is_reproducible_and_inside_the_box():
    a = scenario_variant(seed=3)
    assert np.array_equal(initial_positions(a.robots, 3), initial_positions(a.robots, 3))
    assert not np.array_equal(initial_positions(a.robots, 3), initial_positions(a.robots, 4))
    positions = initial_positions(a.robots, 3)
    assert (positions >= [0.5, 1.0]).all() and (positions <= [2.5, 3.0]).all()
