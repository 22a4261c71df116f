"""The lag window of fixed-lag reception against an adversary: every link's lag anywhere in [D, D + K]
(random, the largest, sawtooth, stale then fresh: what loss does to a playout buffer), noise at its
bounds, the real agent core. No fault-free residual may exceed the window's thresholds, and the plain
fixed-lag thresholds must be crossed by the same adversary (the window term is needed)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import scenario_variant
from tests.support import adversary
from tests.unit.agents.thresholds.test_age_bound import QUIET_START, fixed_lag_aligned
from zenfdi.agents.thresholds.age import admit, widest_window_lags
from zenfdi.agents.thresholds.continuous import exact_threshold
from zenfdi.agents.thresholds.discrete import bootstrapped_threshold, lagged_terms, residual_kernels
from zenfdi.agents.thresholds.window import window_kernels, window_threshold
from zenfdi.errors import ScenarioError
from zenfdi.graph import laplacian


def windowed(max_age: float, window: float, **overrides: object):
    return scenario_variant(
        **{
            **QUIET_START,
            "agents__reception": "fixed_lag",
            "thresholds__max_age": max_age,
            "thresholds__lag_window": window,
            **overrides,
        }
    )


def shifted(base: int, pattern: adversary.Lag) -> adversary.Lag:
    return lambda n, j, i: base + pattern(n, j, i)


def test_with_no_base_lag_the_window_is_the_newest_message_bootstrap():
    # two routes to one number: the window over the constant-lag-0 kernels, and discrete.py's bootstrap
    adjacency, k_o, dt, ticks = scenario_variant().adjacency(), 2.0, 0.02, 800
    exact = exact_threshold(lagged_terms(adjacency, k_o, dt, 0, ticks, range(5)), range(5), k_o, 0.05, 0.05, 1.0)
    old = bootstrapped_threshold(exact, residual_kernels(laplacian(adjacency), k_o, dt), adjacency, k_o, dt, 4)
    new = window_threshold(exact, window_kernels(adjacency, k_o, dt, 0), adjacency, k_o, dt, 4)
    assert np.allclose(new, old, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    "pattern",
    [adversary.random_lags(2, seed=4), adversary.always(2), adversary.sawtooth(2), adversary.stale_then_fresh(2, 3)],
    ids=["random", "always-widest", "sawtooth", "stale-then-fresh"],
)
@pytest.mark.parametrize("noise", ["aligned", "bang-bang"])
def test_the_window_bound_holds_for_every_lag_in_the_window(pattern, noise):
    scenario = windowed(0.08, 0.04, duration=20.0)  # D = 3, K = 2
    age = admit(scenario, "lockstep")
    assert age.proven and (age.lags, age.window) == (3, 2)
    attack = adversary.aligned(scenario, 0, 1, 900) if noise == "aligned" else adversary.bang_bang(scenario, seed=6)
    outcome = adversary.run(scenario, shifted(3, pattern), attack, 1000, age)
    assert outcome.worst <= 1.0, np.unravel_index(outcome.ratio.argmax(), outcome.ratio.shape)


def test_the_plain_fixed_lag_bound_is_broken_by_what_the_window_covers():
    # lost messages that hold a link at D + K, then one arriving in time, against the thresholds of
    # lag D alone: they are crossed; those of the window are not
    scenario = windowed(0.08, 0.1, duration=20.0)  # D = 3, K = 5
    attack = shifted(3, adversary.stale_then_fresh(5, 6))
    noise = adversary.aligned(scenario, 0, 1, 900)
    plain = admit(windowed(0.08, 0.0, duration=20.0), "lockstep")
    assert plain.window == 0
    broken = adversary.run(scenario, attack, noise, 1000, plain)
    assert broken.worst > 1.02
    held = adversary.run(scenario, attack, noise, 1000, admit(scenario, "lockstep"))
    assert held.worst <= 1.0


@pytest.mark.parametrize("count, seed", [(8, 1), (12, 2)])
def test_random_graphs_hold_the_window_bound(count, seed):
    arcs = adversary.strongly_connected(count, seed)
    scenario = scenario_variant(
        "paper-simulation",
        **QUIET_START,
        duration=12.0,
        robots__count=count,
        agents__reception="fixed_lag",
        thresholds__max_age=0.1,
        thresholds__lag_window=0.02,
        graph={"kind": "arcs", "arcs": [list(a) for a in arcs]},
        task__formation=[{"kind": "line", "spacing": 0.4, "direction": [0.0, 1.0]}],
    )
    age = admit(scenario, "lockstep")
    assert (age.lags, age.window) == (4, 1)
    outcome = adversary.run(
        scenario, shifted(4, adversary.random_lags(1, seed)), adversary.bang_bang(scenario, seed), 600
    )
    assert outcome.worst <= 1.0


def test_the_window_is_about_a_tenth_of_a_second_at_any_base_lag_and_a_wider_one_is_refused():
    lossy = {"network__default__loss": 0.1}  # a window is for a late or lost Y
    scenario = windowed(0.5, "auto", **lossy)
    widest = [widest_window_lags(windowed(age, "auto"), lags) for age, lags in [(0.02, 0), (0.1, 4), (0.5, 24)]]
    assert widest == [5, 6, 5]
    with pytest.raises(ScenarioError, match=r"thresholds\.lag_window: expected at most 0\.1 s \(5 agent periods"):
        admit(windowed(0.5, 0.2), "lockstep")
    age = admit(scenario, "lockstep")
    assert age.proven and age.lags == 24 and age.window == 2  # auto: loop gain at most 1/2
    assert age.limit == pytest.approx(0.54)


@pytest.mark.parametrize(
    ("impairment", "window"),
    [
        ({"network__default__delay": 0.1}, 0),  # a constant lag: a window would only delay detection
        ({"network__default__duplicate": 0.2}, 0),  # a playout buffer holds each Y once
        ({"network__default__loss": 0.1}, 3),
        ({"network__default__jitter": {"kind": "uniform", "scale": 0.05}}, 3),
        ({"network__default__reorder": 0.1}, 3),
        ({"network__default__burst": {"p_good_to_bad": 0.01, "p_bad_to_good": 0.5}}, 3),
        ({"network__down": [{"from": 1, "to": 2, "start": 10.0, "end": 11.0}]}, 3),
        ({"network__links": [{"from": 1, "to": 2, "loss": 0.1}]}, 3),
    ],
)
def test_auto_opens_a_window_only_where_a_link_can_lose_jitter_reorder_or_be_cut(impairment, window):
    age = admit(windowed(0.1, "auto", **impairment), "lockstep")
    assert age.proven and age.lags == 4
    assert age.window == window


def test_a_violation_beyond_the_window_is_bounded_by_its_error_term_and_the_guarantee_comes_back():
    # every link in the window, except bursts held far beyond it (lost messages): mu + E, with E the
    # error term of the recorded violations (agents/window.py), is never crossed by worst-case noise;
    # E decays, and the ticks at which it is below the margin are inside the (1 + margin) thresholds
    from zenfdi.agents.thresholds.tables import age_aware_threshold, every_tick, scenario_error_bound

    scenario = windowed(0.08, 0.02, duration=20.0, thresholds__reentry_margin=0.05)  # D = 3, K = 1
    age = admit(scenario, "lockstep")
    base, window, ticks = age.lags, age.window, 1000
    inside = adversary.random_lags(window, seed=8)

    def lag(n: int, j: int, i: int) -> int:
        burst = (300 <= n < 306 and (j, i) == (0, 1)) or (600 <= n < 603 and (j, i) == (3, 1))
        return base + window + (n - 297 if n < 400 else n - 597) if burst else base + inside(n, j, i)

    outcome = adversary.run(scenario, lag, fixed_lag_aligned(scenario, 1, 1, 306, base), ticks, age)
    runs = [
        (i, j, n - lag(n, j, i), n, n)
        for n in range(ticks)
        for i in range(5)
        for j in range(5)
        if scenario.adjacency()[i, j] and lag(n, j, i) > base + window
    ]
    assert len(runs) == 9
    mu = every_tick(age_aware_threshold(scenario, range(5), age, scenario_error_bound(scenario), "window"), ticks)
    adjacency = scenario.adjacency()
    kernels = window_kernels(adjacency, 2.0, 0.02, base)
    error = window_threshold(np.zeros_like(mu), kernels, adjacency, 2.0, 0.02, window, runs, mu)
    assert (outcome.residual <= mu + error).all()
    assert np.allclose(outcome.threshold, 1.05 * mu)
    outside = (error > 0.05 * mu).any(axis=(1, 2))
    assert outside[300] and outside[600] and not outside[:300].any()
    assert not outside[450:600].any() and not outside[800:].any()  # restored after each burst
    assert (outcome.ratio[~outside] <= 1.0).all()


def test_the_thresholds_command_prints_the_widest_window_for_the_scenarios_base_lag(capsys):
    from tests.conftest import CONFIGS
    from zenfdi.cli import main

    path = str(CONFIGS / "paper-simulation.yaml")
    overrides = ["--set", "agents.reception=fixed_lag", "--set", "network.default.delay=0.48", "--set", "duration=5"]
    overrides += ["--set", "network.default.loss=0.1"]  # a window is taken where a Y can be lost
    assert main(["thresholds", path, *overrides]) == 0
    out = capsys.readouterr().out
    assert "widest admissible lag window above the base lag 0.5 s (fixed-lag reception): 0.1 s (5 agent periods)" in out
    assert "in use: 0.04 s" in out
