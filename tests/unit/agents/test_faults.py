"""Every fault kind, in the lockstep runner, noise-free: which residuals it moves (Lemma 3.1 and beyond)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import scenario_variant
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.plant.dynamics import acting, faulty_input
from zenfdi.scenario import EffectivenessFault, IntermittentFault, RampFault, StopFault


def residual_traces(path) -> np.ndarray:
    """(observer, tick, target) residual norms of a run."""
    out = []
    for i in range(1, 6):
        with np.load(path / "traces" / f"observer-{i}.npz") as trace:
            out.append(trace["residual"])
    return np.stack(out)


def moved_targets(
    tmp_path, fault: dict, noise_free: dict, extra_faults: tuple = (), duration: float = 30.0
) -> tuple[set[int], np.ndarray]:
    """Robots whose residuals (at any observer) differ from the same run without ``fault``."""
    base = list(extra_faults)
    with_fault = scenario_variant(faults=[*base, fault], duration=duration, **noise_free)
    without = scenario_variant(faults=base, duration=duration, **noise_free)
    simulate(with_fault, tmp_path / "with", figures=False)
    simulate(without, tmp_path / "without", figures=False)
    difference = np.abs(residual_traces(tmp_path / "with") - residual_traces(tmp_path / "without"))
    per_target = difference.max(axis=(0, 1))
    return {k + 1 for k in np.flatnonzero(per_target > 1e-9)}, per_target


@pytest.mark.parametrize(
    "fault",
    [
        {"robot": 4, "kind": "ramp", "rate": [0.01, -0.01], "start": 10.0},
        {"robot": 4, "kind": "intermittent", "vector": [0.3, 0.0], "period": 4.0, "on": 1.0, "start": 10.0},
        {"robot": 4, "kind": "effectiveness", "factor": 0.3, "start": 10.0, "end": 20.0},
        {"robot": 4, "kind": "pose_bias", "vector": [0.2, -0.1], "start": 10.0},
        {"robot": 4, "kind": "frozen_pose", "start": 10.0},
        {"robot": 4, "kind": "stop", "start": 10.0, "end": 15.0},
    ],
    ids=lambda f: f["kind"],
)
def test_a_robot_or_measurement_fault_moves_only_that_robots_residuals(tmp_path, noise_free, fault):
    moved, _ = moved_targets(tmp_path, fault, noise_free)
    assert moved == {4}


def test_actuator_fault_shapes():
    u = np.array([[1.0, 2.0], [0.5, -0.5]])
    ramp = RampFault(robot=1, kind="ramp", rate=(0.1, 0.0), start=10.0)
    assert np.allclose(faulty_input(u, [ramp], np.array([15.0]))[0, 0], [1.5, 2.0])
    assert np.allclose(faulty_input(u, [ramp], np.array([9.0]))[0], u)  # not started yet
    blink = IntermittentFault(robot=2, kind="intermittent", vector=(1.0, 0.0), period=2.0, on=0.5, start=0.0)
    on, off = faulty_input(u, [blink], np.array([4.25, 4.75]))[:, 1]
    assert np.allclose(on, [1.5, -0.5]) and np.allclose(off, u[1])
    weak = EffectivenessFault(robot=1, kind="effectiveness", factor=0.25, start=0.0)
    assert np.allclose(faulty_input(u, [weak], np.array([1.0]))[0], [[0.25, 0.5], [0.5, -0.5]])


@settings(max_examples=300, deadline=None)
@given(
    start=st.integers(0, 40),
    length=st.one_of(st.none(), st.integers(1, 12)),
    first=st.integers(0, 50),
    steps=st.integers(1, 8),
)
def test_where_a_fault_acts_in_a_batch_is_its_window_at_every_step(start, length, first, steps):
    dt = 0.005  # s, the batch is a plant period's steps, as the plant integrates them
    fault = StopFault(kind="stop", robot=1, start=start * dt, end=None if length is None else (start + length) * dt)
    times = (first + np.arange(steps)) * dt
    found = np.zeros(steps, bool)
    where = acting(fault, times)
    if where is not None:
        found[where] = True
    expected = np.array([fault.start <= t < fault.stop_time for t in times])
    assert np.array_equal(found, expected)


def test_biased_y_from_one_robot_points_at_the_biased_block_not_at_the_sender(tmp_path, noise_free):
    # Finding: robot 1 adds 0.3 m to block 4 of the Y it sends. Every observer's residual on robot 4
    # moves (the bias propagates through the observers), none other: the alarm isolates robot 4,
    # which is healthy, and says nothing about robot 1, which is the one misbehaving.
    fault = {"robot": 1, "kind": "biased_y", "vector": [0.3, 0.0], "block": 4, "start": 10.0}
    moved, per_target = moved_targets(tmp_path, fault, noise_free)
    assert moved == {4}, per_target
    summary = simulate(scenario_variant(faults=[fault], duration=30.0), tmp_path / "noisy", figures=False)
    # scored as a message fault: its alarms are attributed to it, blaming robot 4, never robot 1
    assert summary.false_alarms == [] and summary.faults == [] and summary.missed_detections == []
    scored = summary.message_faults[0]
    assert scored.attributed_to == [4]
    assert all(targets == [4] for targets in scored.alarms.values() if targets)
    assert not scored.seen_as_communication_fault  # its messages keep coming, on time


def test_frozen_and_silent_y_are_invisible_in_steady_state_but_blur_a_real_fault(tmp_path, noise_free):
    # Finding: once the observers have (nearly) converged Y hardly changes, so a frozen (or silent: the
    # stale Y is kept) Y_5 moves the residuals by less than 0.01 m, below the lowest exact threshold
    # (0.032 m): nobody notices. Once robot 3 has a real fault, observers hearing robot 5 are fed its
    # stale estimate of robot 3, and the residuals on robot 3 change far more than on anyone else.
    real = {"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 20.0}
    for kind in ("frozen_y", "silent"):
        _, per_target = moved_targets(
            tmp_path / kind, {"robot": 5, "kind": kind, "start": 12.0}, noise_free, duration=19.0
        )
        assert per_target.max() < 0.01, (kind, per_target)
        _moved, per_target = moved_targets(
            tmp_path / f"{kind}-fault", {"robot": 5, "kind": kind, "start": 12.0}, noise_free, (real,)
        )
        assert per_target[2] > 0.05 and per_target[2] > 5 * np.delete(per_target, 2).max(), (kind, per_target)


def test_a_silent_robot_raises_communication_alarms_at_its_receivers_and_they_clear(tmp_path):
    # robot 5 stops publishing Y for 3 s: robot 1, which hears 5 (arc 5->1), holds an ever older Y_5;
    # one tick past the age bound (one period in the lockstep runner) its communication alarm is raised,
    # and it clears at the first fresh Y_5
    fault = {"robot": 5, "kind": "silent", "start": 12.0, "end": 15.0}
    summary = simulate(scenario_variant(faults=[fault], duration=20.0), tmp_path, figures=False)
    scored = summary.message_faults[0]
    assert scored.seen_as_communication_fault
    assert {k for k, t in scored.link_alarmed_by.items() if t is not None} == {"1"}  # only 5's receiver
    spans = [s for s in summary.link_alarms if s.source == 5]
    assert len(spans) == 1 and spans[0].observer == 1
    assert 12.0 < spans[0].start <= 12.0 + 2 * 0.02 and 15.0 <= (spans[0].end or 0.0) <= 15.0 + 2 * 0.02
    assert summary.age_bound is not None and summary.age_bound.max_age == 0.02


def test_a_frozen_y_keeps_arriving_on_time_so_no_communication_alarm_sees_it(tmp_path):
    fault = {"robot": 5, "kind": "frozen_y", "start": 12.0, "end": 15.0}
    summary = simulate(scenario_variant(faults=[fault], duration=20.0), tmp_path, figures=False)
    assert summary.link_alarms == [] and not summary.message_faults[0].seen_as_communication_fault
