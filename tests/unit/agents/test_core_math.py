"""The defining equations of the core, checked directly."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from tests.conftest import scenario_variant
from zenfdi.agents.alarms import decide_alarms, initial_alarm_state
from zenfdi.agents.observer import ObserverState, neighbour_sum, observer_step, residual
from zenfdi.agents.tasks import TaskReference, control_law, task_jacobian, task_jacobian_inverse
from zenfdi.agents.thresholds import continuous as th
from zenfdi.agents.thresholds.calibration import load_calibration
from zenfdi.errors import CalibrationError
from zenfdi.graph import adjacency, laplacian, named_arcs
from zenfdi.plant.dynamics import (
    STRAIGHT_TURN,
    PlantState,
    unicycle_arc,
    unicycle_arc_of,
    unicycle_commands,
    unicycle_step,
)
from zenfdi.plant.noise import bounded_noise


def explicit_jacobian(count: int) -> np.ndarray:
    """J of (11)-(13) as an (N n x N n) matrix, n = 2."""
    j = np.zeros((count, count))
    j[0] = 1.0 / count
    for row in range(1, count):
        j[row, row - 1], j[row, row] = -1.0, 1.0
    return np.kron(j, np.eye(2))


@pytest.mark.parametrize("count", [2, 5, 13])
def test_task_jacobian_and_its_o_n_inverse_match_the_matrix(count):
    rng = np.random.default_rng(count)
    x = rng.normal(size=(count, 2))
    matrix = explicit_jacobian(count)
    assert np.allclose(task_jacobian(x).ravel(), matrix @ x.ravel())
    sigma = rng.normal(size=(count, 2))
    assert np.allclose(task_jacobian_inverse(sigma).ravel(), np.linalg.solve(matrix, sigma.ravel()))


def test_control_law_drives_the_task_error_at_rate_k_c():
    # with x_hat = x and x_dot = u_hat, sigma_err_dot = -k_c sigma_err (14)
    scenario = scenario_variant()
    reference = TaskReference.compile(scenario.task, 5)
    x = np.random.default_rng(0).normal(size=(5, 2))
    sigma_d, sigma_d_dot = reference.at(3.0)
    desired, desired_rate = reference.positions_at(3.0)
    rate = np.broadcast_to(desired_rate, desired.shape)  # every robot moves with the centroid
    assert np.allclose(task_jacobian(desired), sigma_d) and np.allclose(task_jacobian(rate), sigma_d_dot)
    u = control_law(x, desired, desired_rate, 1.3)
    error_dot = sigma_d_dot - task_jacobian(u)
    assert np.allclose(error_dot, -1.3 * (sigma_d - task_jacobian(x)))
    assert np.allclose(u, task_jacobian_inverse(sigma_d_dot + 1.3 * (sigma_d - task_jacobian(x))))  # (14) as written


PAPER_ARCS = [(1, 2), (2, 3), (3, 4), (4, 5), (5, 1), (4, 2)]


def team_residuals(y: np.ndarray, estimates: np.ndarray, own_noise: np.ndarray) -> np.ndarray:
    """Every observer's residual (20) on the paper graph: (observer i, robot k, 2).

    ``y`` (N, 2) is the true y, ``estimates[i]`` observer i's Y_i (N, 2), ``own_noise[i]`` its own
    measurement noise; U_i = 0, so y_m's own block is x_{i,m} = y_i + nu_i."""
    count = len(y)
    sums = [neighbour_sum([estimates[j - 1] for j, r in PAPER_ARCS if r == i + 1], count) for i in range(count)]
    state = ObserverState(y=estimates, u_integral=np.zeros_like(estimates))  # a batch of every observer
    own_block = np.eye(count)[:, :, None]
    return residual(state, own_block, y + own_noise, np.stack([s for s, _ in sums]), np.array([n for _, n in sums]))


def test_residual_on_block_k_is_the_grounded_laplacian_times_the_errors_eq_22():
    # r^k = L_bar_k y~^k + Gamma_k^T nu_k with y~^k_i = y_k - (Y_i)_k: the structure the thresholds rest on
    rng = np.random.default_rng(1)
    count = 5
    y = rng.normal(size=(count, 2))
    estimates = y[None] - rng.normal(size=(count, count, 2))  # observer i's Y_i
    noise = rng.normal(size=(count, 2)) * 0.05
    r = team_residuals(y, estimates, noise)
    lap = laplacian(adjacency(PAPER_ARCS, count))
    for k in range(count):
        errors = y[k] - estimates[:, k]  # (observer, 2)
        expected = (lap + np.outer(np.eye(count)[k], np.eye(count)[k])) @ errors
        expected[k] += noise[k]
        assert np.allclose(r[:, k], expected, atol=1e-12)


def test_observer_step_makes_the_error_follow_the_euler_recursion_of_eq_7():
    # noise-free, y constant: e^{n+1} = (I - k_o dt M_k) e^n on every block k, for one step of (7)
    rng = np.random.default_rng(2)
    count, k_o, dt = 5, 2.0, 0.02
    y = rng.normal(size=(count, 2))
    estimates = y[None] - rng.normal(size=(count, count, 2))
    r = team_residuals(y, estimates, np.zeros((count, 2)))
    stepped = observer_step(ObserverState(estimates, np.zeros_like(estimates)), r, np.zeros_like(r), k_o, dt).y
    lap = laplacian(adjacency(PAPER_ARCS, count))
    for k in range(count):
        grounded = lap + np.outer(np.eye(count)[k], np.eye(count)[k])
        assert np.allclose(y[k] - stepped[:, k], (np.eye(count) - k_o * dt * grounded) @ (y[k] - estimates[:, k]))


def test_lyapunov_constants_bound_the_matrix_exponential():
    lap = laplacian(adjacency(named_arcs("directed_ring", 6), 6))
    for _k, grounded in enumerate(th.grounded_laplacians(lap)):
        kappa, lam = th.lyapunov_decay(grounded, 2.0)
        for t in np.linspace(0, 20, 41):
            assert np.linalg.norm(expm(-2.0 * grounded * t), 2) <= kappa * np.exp(-lam * t) + 1e-12


@pytest.mark.parametrize("kind, count", [("ring", 7), ("complete", 5), ("line", 6), ("star", 6)])
def test_an_undirected_graphs_decay_in_closed_form_is_the_lyapunov_equations(kind, count):
    lap = laplacian(adjacency(named_arcs(kind, count), count))
    for grounded in th.grounded_laplacians(lap):
        closed = th.lyapunov_decay(grounded, 1.7)  # symmetric: from the eigenvalues of L_bar_k
        solved = th.lyapunov_solution_decay(grounded, 1.7)
        assert np.allclose(closed, solved, rtol=1e-9, atol=0)


def test_exact_terms_match_a_direct_evaluation():
    lap = laplacian(adjacency([(1, 2), (2, 3), (3, 4), (4, 5), (5, 1), (4, 2)], 5))  # the paper-simulation graph
    terms = th.exact_terms(lap, 2.0, 0.02, 501, range(5), substeps=20)
    grounded = th.grounded_laplacians(lap)
    for k in (0, 2):
        for tick in (0, 100, 500):
            w = grounded[k] @ expm(-2.0 * grounded[k] * tick * 0.02)
            assert np.allclose(terms.initial[tick, :, k], np.linalg.norm(w, axis=1), rtol=1e-9)
    # integrals against a fine independent quadrature
    s = np.linspace(0, 10, 20001)
    w_of_s = np.array([grounded[1] @ expm(-2.0 * grounded[1] * si) for si in s])
    eta = np.trapezoid(np.abs(w_of_s.sum(axis=2)), s, axis=0)
    nu = np.trapezoid(np.abs(w_of_s[:, :, 1]), s, axis=0)
    assert np.allclose(terms.eta_integral[500, :, 1], eta, rtol=2e-3)
    assert np.allclose(terms.nu_integral[500, :, 1], nu, rtol=2e-3)


@pytest.mark.parametrize("kind, count", [("directed_ring", 5), ("ring", 6), ("complete", 4), ("line", 5)])
def test_exact_threshold_is_never_above_the_papers(kind, count):
    lap = laplacian(adjacency(named_arcs(kind, count), count))
    times = np.arange(1500) * 0.02
    paper = th.paper_threshold(lap, 2.0, 0.05, 0.05, 5.0, times, range(count))
    terms = th.exact_terms(lap, 2.0, 0.02, len(times), range(count))
    exact = th.exact_threshold(terms, range(count), 2.0, 0.05, 0.05, 5.0)
    assert (exact <= paper + 1e-12).all()
    assert (exact[-1] < paper[-1] / 10).all()  # and far tighter at steady state


def test_exact_steady_threshold_has_the_analytic_floor():
    # int_0^inf M e^{-k_o M s} ds = I / k_o, so int |rho . 1| >= 1/k_o and int |rho_k| >= 1/k_o for i = k;
    # the trapezoidal quadrature may sit below the exact integral by its own error (1e-4 relative here)
    lap = laplacian(adjacency(named_arcs("ring", 5), 5))
    terms = th.exact_terms(lap, 2.0, 0.02, 3000, range(5))
    assert (terms.eta_integral[-1] >= 0.5 * (1 - 1e-4)).all()
    assert (np.diagonal(terms.nu_integral[-1]) >= 0.5 * (1 - 1e-4)).all()
    assert (terms.nu_integral[-1] > 0).all()  # off-diagonal: int of |.| although the signed integral is 0


def test_alarm_raises_at_once_and_clears_after_the_hold():
    state = initial_alarm_state(2)
    state, raised, cleared = decide_alarms(state, np.array([2.0, 0.0]), np.ones(2), 0.1, 0.3)
    assert raised.tolist() == [True, False] and not cleared.any()
    for _ in range(2):
        state, raised, cleared = decide_alarms(state, np.array([0.5, 0.0]), np.ones(2), 0.1, 0.3)
        assert not cleared.any() and state.active[0]
    state, raised, cleared = decide_alarms(state, np.array([0.5, 0.0]), np.ones(2), 0.1, 0.3)
    assert cleared.tolist() == [True, False] and not state.active[0]


def test_a_quiet_tick_is_one_that_raises_and_clears_nothing():
    # quiet (the agents skip alarm messages then) exactly when no residual is over and no alarm is up
    rng = np.random.default_rng(7)
    state = initial_alarm_state((3, 4))
    for _ in range(300):
        residuals, thresholds = rng.random((3, 4)), np.full((3, 4), 0.97)
        new, raised, cleared = decide_alarms(state, residuals, thresholds, 0.1, 0.25)
        quiet = new is state
        assert quiet == (not (residuals > thresholds).any() and not state.active.any())
        if quiet:
            assert not raised.any() and not cleared.any()
        state = new


def test_bounded_noise_stays_in_the_disc_and_fills_it():
    noise = bounded_noise(np.random.default_rng(0), 0.05, 20000)
    radius = np.linalg.norm(noise, axis=1)
    assert radius.max() <= 0.05
    assert np.isclose(np.mean(radius <= 0.05 / np.sqrt(2)), 0.5, atol=0.02)  # uniform in area


def test_unicycle_low_level_controller_tracks_the_point_velocity():
    heading = np.array([0.3, -2.0])
    u = np.array([[0.2, -0.1], [0.05, 0.3]])
    v, w = unicycle_commands(heading, u, 0.05)
    point_velocity = np.column_stack([v * np.cos(heading), v * np.sin(heading)]) + 0.05 * w[:, None] * np.column_stack(
        [-np.sin(heading), np.cos(heading)]
    )
    assert np.allclose(point_velocity, u)
    state = PlantState(points=np.zeros((2, 2)), heading=heading)
    # exact arc integration: the point moves u dt up to a second-order term in dt
    assert np.allclose(unicycle_step(state, u, 0.05, 1e-4).points, 1e-4 * u, atol=1e-8, rtol=0)


def test_the_one_robot_arc_is_the_batch_arc():
    rng = np.random.default_rng(7)
    heading = rng.uniform(-np.pi, np.pi, 400)
    velocity = rng.normal(scale=0.5, size=(400, 2))
    velocity[:50] = 0.0  # standing still
    velocity[50:100] = 0.3 * np.column_stack([np.cos(heading[50:100]), np.sin(heading[50:100])])  # straight ahead
    velocity[100:110] *= 1e3  # large turns, up to the back of the robot
    velocity[110:115] = -20.0 * np.column_stack([np.cos(heading[110:115]), np.sin(heading[110:115])])  # behind
    drive, turn = unicycle_arc(heading, velocity, 0.05, 0.02)
    one = np.array([unicycle_arc_of(th, ux, uy, 0.05, 0.02) for th, (ux, uy) in zip(heading, velocity, strict=True)])
    assert np.allclose(one[:, 1], turn, rtol=1e-12, atol=1e-15)
    # near a whole turn, turn / sin(turn) magnifies the trigonometric functions' last-bit differences
    assert np.allclose(one[:, 0], drive, rtol=1e-9, atol=1e-15)
    assert np.count_nonzero(np.abs(turn) < STRAIGHT_TURN) >= 50 and np.abs(turn).max() > np.pi


def test_calibration_made_for_another_rate_is_refused(tmp_path):
    scenario = scenario_variant("paper-experiment", agents__rate=25.0, plant__rate=200.0)
    with pytest.raises(CalibrationError, match=r"made for agent_rate=50.0 but the scenario has 25.0"):
        load_calibration(scenario.calibration_path(), scenario)
    missing = scenario_variant("paper-experiment", thresholds__calibration=str(tmp_path / "none.json"))
    with pytest.raises(CalibrationError, match="zenfdi calibrate"):
        load_calibration(missing.calibration_path(), missing)
