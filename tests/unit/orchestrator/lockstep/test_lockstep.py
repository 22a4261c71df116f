"""The lockstep runner: noise-free checks of docs/math.md and the paper's two cases."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, scenario_variant
from zenfdi.agents.tasks import TaskReference, task_jacobian
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.orchestrator.results.summary import read_summary


def load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {name: data[name] for name in data.files}


def test_healthy_noise_free_run_converges(tmp_path, noise_free):
    scenario = scenario_variant(faults=[], duration=40.0, **noise_free)
    summary = simulate(scenario, tmp_path, figures=False)
    assert summary.false_alarms == []
    plant = load(tmp_path / "traces" / "plant.npz")
    reference = TaskReference.compile(scenario.task, 5)
    for i in range(1, 6):
        trace = load(tmp_path / "traces" / f"observer-{i}.npz")
        assert trace["residual"][:25].max() > 0.1  # it started far off (tick 0 has heard no neighbour yet)
        assert trace["residual"][-1].max() < 1e-4
        index = np.searchsorted(plant["t"], trace["t"][-1] - 1e-9)
        assert np.abs(trace["x_hat"][-1] - plant["points"][index]).max() < 1e-3
    sigma = task_jacobian(plant["points"][-1])
    assert np.abs(sigma - reference.at(plant["t"][-1])[0]).max() < 5e-3


def test_additive_fault_moves_only_its_robots_residual_to_phi_over_k_o(tmp_path, noise_free):
    phi = np.array([0.3, 0.3])
    faulty = scenario_variant(
        faults=[{"robot": 3, "kind": "additive", "vector": phi.tolist(), "start": 5.0}], duration=35.0, **noise_free
    )
    healthy = faulty.model_copy(update={"faults": []})
    residuals: list[np.ndarray] = []
    simulate(
        faulty,
        tmp_path / "faulty",
        figures=False,
        on_tick=lambda n, outs: residuals.append(outs.residual.copy()),
    )
    simulate(healthy, tmp_path / "healthy", figures=False)
    final = residuals[-1]  # (observer, target, 2)
    assert np.abs(final[:, 2] - phi / 2.0).max() < 1e-4  # Gamma_k r_i -> phi / k_o for every observer i
    for i in range(1, 6):
        with_fault = load(tmp_path / "faulty" / "traces" / f"observer-{i}.npz")["residual"]
        without = load(tmp_path / "healthy" / "traces" / f"observer-{i}.npz")["residual"]
        others = [0, 1, 3, 4]
        assert np.allclose(with_fault[:, others], without[:, others], atol=1e-9, rtol=0)  # Lemma 3.1
        assert not np.allclose(with_fault[:, 2], without[:, 2], atol=1e-3)


def test_stop_fault_keeps_the_robot_still(tmp_path, noise_free):
    scenario = scenario_variant(faults=[{"robot": 2, "kind": "stop", "start": 10.0}], duration=20.0, **noise_free)
    simulate(scenario, tmp_path, figures=False)
    plant = load(tmp_path / "traces" / "plant.npz")
    after = plant["t"] >= 10.0
    still = plant["points"][after, 1]
    assert np.abs(still - still[0]).max() < 1e-12
    assert np.abs(plant["command"][after, 1]).max() > 0.01  # it is still being commanded
    moving = plant["points"][after, 0]
    assert np.abs(moving - moving[0]).max() > 0.1


@pytest.mark.parametrize("mode", ["exact", "paper"])
def test_no_fault_free_noisy_run_exceeds_the_rigorous_thresholds(tmp_path, mode):
    for seed in (0, 1, 2):
        scenario = scenario_variant(faults=[], seed=seed, thresholds__mode=mode)
        summary = simulate(scenario, tmp_path / str(seed), figures=False)
        assert summary.alarms_raised == 0
        for i in range(1, 6):
            trace = load(tmp_path / str(seed) / "traces" / f"observer-{i}.npz")
            assert (trace["residual"] <= trace["threshold"]).all()


def test_paper_simulation_with_exact_thresholds_detects_and_isolates_both_faults(tmp_path):
    delays = {3: [], 2: []}
    for seed in range(10):
        summary = simulate(scenario_variant(seed=seed, thresholds__mode="exact"), tmp_path / str(seed), figures=False)
        assert summary.false_alarms == [], seed
        for fault in summary.faults:
            assert fault.detected_by_all, (seed, fault.detected_by)
            delays[fault.robot].append(fault.delay.median)
    assert np.median(delays[3]) < 2.0, delays[3]
    assert np.median(delays[2]) < 10.0, delays[2]


def test_paper_threshold_detects_nothing_on_the_papers_own_case(tmp_path):
    summary = simulate(scenario_variant(thresholds__mode="paper"), tmp_path, figures=False)
    assert summary.alarms_raised == 0
    traces = [load(tmp_path / "traces" / f"observer-{i}.npz") for i in range(1, 6)]
    for robot in (2, 3):  # the faulty ones: their largest residual is far below the lowest threshold on them
        lowest_threshold = min(tr["threshold"][:, robot - 1].min() for tr in traces)
        largest_residual = max(tr["residual"][tr["t"] > 20.0, robot - 1].max() for tr in traces)
        assert lowest_threshold > 10 * largest_residual


def test_experiment_with_calibrated_thresholds_flags_robot_4_and_clears(tmp_path):
    for seed in (0, 7):
        summary = simulate(scenario_variant("paper-experiment", seed=seed), tmp_path / str(seed), figures=False)
        assert summary.false_alarms == []
        fault = summary.faults[0]
        assert all(80.0 <= t < 110.0 for t in fault.detected_by.values()), fault.detected_by
        assert all(t is not None and t > 110.0 for t in fault.cleared_by.values()), fault.cleared_by


def test_lockstep_is_deterministic_for_a_seed(tmp_path):
    scenario = scenario_variant(seed=5, duration=25.0)
    a, b = simulate(scenario, tmp_path / "a", figures=False), simulate(scenario, tmp_path / "b", figures=False)
    assert (tmp_path / "a" / "alarms.jsonl").read_text() == (tmp_path / "b" / "alarms.jsonl").read_text()
    assert np.array_equal(
        load(tmp_path / "a" / "traces" / "observer-2.npz")["x_hat"],
        load(tmp_path / "b" / "traces" / "observer-2.npz")["x_hat"],
    )
    assert a.faults == b.faults


def test_results_layout_and_plot_command(tmp_path):
    from zenfdi.cli import main

    out = tmp_path / "run"
    assert (
        main(
            [
                "simulate",
                str(ROOT / "configs" / "paper-simulation.yaml"),
                "--out",
                str(out),
                "--set",
                "duration=25",
            ]
        )
        == 0
    )
    summary = read_summary(out / "summary.json")
    assert summary.threshold == "exact" and set(summary.faults[0].detected_by) == {"1", "2", "3", "4", "5"}
    assert (out / "scenario.yaml").read_text().count("seed: 0") == 1
    lines = [json.loads(line) for line in (out / "alarms.jsonl").read_text().splitlines()]
    assert lines and {"t", "observer", "target", "raised", "residual", "threshold"} <= set(lines[0])
    for name in ["paths.png", "errors.png"] + [f"residuals-robot-{k}.png" for k in range(1, 6)]:
        (out / "figures" / name).unlink()
    assert main(["plot", str(out)]) == 0
    assert (out / "figures" / "residuals-robot-3.png").stat().st_size > 10_000
