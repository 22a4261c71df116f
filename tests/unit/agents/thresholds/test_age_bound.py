"""The age-aware thresholds against an adversary: fault-free runs of the real agent core with noise at
its bounds (aligned with the worst-case kernel, or bang-bang against the residuals) and message ages
anywhere in the bound (always the largest, random per message, sawtooth, stale then fresh), on several
graphs. No residual may ever exceed its threshold; where the adversary is the worst case, it must come
close (the bound is tight, not just safe)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import scenario_variant
from tests.support import adversary
from zenfdi.agents.thresholds.age import admit
from zenfdi.agents.thresholds.continuous import exact_threshold
from zenfdi.agents.thresholds.discrete import lagged_terms
from zenfdi.errors import ScenarioError

QUIET_START = {"robots__placement__size": [0.2, 0.2], "faults": []}  # a small start box: thresholds settle fast


def paper(**overrides) -> object:
    return scenario_variant(**{**QUIET_START, **overrides})


def test_with_no_lag_the_worst_case_noise_reaches_the_bound_and_never_crosses_it():
    scenario = paper(duration=31.0)
    observer, target, at = 1, 2, 1500  # observer 2 on robot 3, at t = 30 s
    outcome = adversary.run(scenario, adversary.always(0), adversary.aligned(scenario, observer, target, at), at + 1)
    assert outcome.worst <= 1.0 + 1e-9
    assert outcome.ratio[at, observer, target] > 0.97  # attained: no sound threshold could be lower


@pytest.mark.parametrize(
    "pattern",
    [adversary.always(2), adversary.random_lags(2, seed=1), adversary.sawtooth(2), adversary.stale_then_fresh(2, 3)],
    ids=["always-largest", "random", "sawtooth", "stale-then-fresh"],
)
@pytest.mark.parametrize("noise", ["aligned", "bang-bang"])
def test_the_newest_message_bound_holds_for_every_age_pattern(pattern, noise):
    scenario = paper(duration=20.0, thresholds__max_age=0.06)  # ages up to 3 periods: lags 0..2
    age = admit(scenario, "lockstep")
    assert age.proven and age.lags == 2
    adversary_noise = (
        adversary.aligned(scenario, 0, 1, 900) if noise == "aligned" else adversary.bang_bang(scenario, seed=3)
    )
    outcome = adversary.run(scenario, pattern, adversary_noise, 1000, age)
    assert outcome.worst <= 1.0, np.unravel_index(outcome.ratio.argmax(), outcome.ratio.shape)


def fixed_lag_aligned(scenario, observer: int, target: int, at: int, lags: int) -> adversary.Noise:
    """Worst-case noise of the constant-lag observer: the signs of its exact kernels (docs/math.md)."""
    adjacency = scenario.adjacency()
    count, k_o, dt = scenario.robots.count, scenario.agents.k_o, scenario.agent_dt
    alpha = 1.0 - k_o * dt * (adjacency.sum(axis=1) + np.eye(count)[target])
    gamma = [np.eye(count)[target]]
    for s in range(at + 1):
        late = gamma[s - lags] if s >= lags else np.zeros(count)
        gamma.append(alpha * gamma[s] + k_o * dt * adjacency @ late)
    response = np.array([g[observer] for g in gamma])  # Gamma_i(s), s = 0..at+1
    steps = np.diff(np.concatenate([[0.0], response]))  # Gamma_i(s) - Gamma_i(s-1)
    nu_bar, eta_bar = scenario.plant.measurement_noise, scenario.plant.model_uncertainty

    def noise(n, y, estimates):
        nu, w = np.zeros((count, 2)), np.zeros((count, 2))
        if n <= at:
            nu[target, 0] = nu_bar * np.sign(steps[at - n])
            w[target, 0] = eta_bar  # its kernel dt Gamma >= 0
        return nu, w

    return noise


def test_fixed_lag_reception_holds_at_half_a_second_and_is_tight():
    scenario = paper(duration=40.0, thresholds__max_age=0.5, agents__reception="fixed_lag", thresholds__lag_window=0.0)
    age = admit(scenario, "lockstep")
    assert age.proven and age.lags == 24
    at = 1900
    outcome = adversary.run(scenario, adversary.always(24), fixed_lag_aligned(scenario, 2, 1, at, 24), at + 1, age)
    assert outcome.worst <= 1.0 + 1e-9
    assert outcome.ratio[at, 2, 1] > 0.97
    # and it is about the instant-communication bound: a constant lag costs almost nothing
    ticks = scenario.ticks + 1
    synchronous = exact_threshold(
        lagged_terms(scenario.adjacency(), 2.0, 0.02, 0, ticks, range(5)), range(5), 2.0, 0.05, 0.05, 1.0
    )
    assert np.all(outcome.threshold[at] / synchronous[at] < 1.15)


@pytest.mark.parametrize("count, seed", [(5, 0), (8, 1), (12, 2), (20, 3)])
def test_random_graphs_hold_their_bounds_under_random_ages_and_bang_bang_noise(count, seed):
    arcs = adversary.strongly_connected(count, seed)
    scenario = scenario_variant(
        "paper-simulation",
        **QUIET_START,
        duration=12.0,
        robots__count=count,
        thresholds__max_age=0.04,
        graph={"kind": "arcs", "arcs": [list(a) for a in arcs]},
        task__formation=[{"kind": "line", "spacing": 0.4, "direction": [0.0, 1.0]}],
    )
    outcome = adversary.run(scenario, adversary.random_lags(1, seed), adversary.bang_bang(scenario, seed), 600)
    assert outcome.worst <= 1.0
    fixed = scenario.model_copy(update={"agents": scenario.agents.model_copy(update={"reception": "fixed_lag"})})
    outcome = adversary.run(fixed, adversary.always(1), adversary.bang_bang(fixed, seed + 1), 600)
    assert outcome.worst <= 1.0


def test_a_fault_still_moves_only_its_own_robots_residuals_when_messages_are_old():
    # Lemma 3.1 with ages: the same lags and noise with and without a fault on robot 3
    scenario = paper(duration=20.0, thresholds__max_age=0.06)
    lags = adversary.random_lags(2, seed=5)
    clean = adversary.run(scenario, lags, adversary.bang_bang(scenario, seed=9), 800)
    faulty = adversary.run(scenario, lags, adversary.bang_bang(scenario, seed=9), 800, fault=(2, np.array([0.3, 0.3])))
    others = [0, 1, 3, 4]
    assert np.allclose(clean.residual[:, :, others], faulty.residual[:, :, others], rtol=0, atol=1e-12)
    assert np.abs(clean.residual[:, :, 2] - faulty.residual[:, :, 2]).max() > 0.1


def test_an_explicit_max_age_beyond_the_small_gain_limit_is_refused_naming_the_largest():
    with pytest.raises(ScenarioError, match=r"thresholds\.max_age: expected at most 0\.12 s .* but found 0\.3"):
        admit(paper(thresholds__max_age=0.3), "lockstep")
    with pytest.raises(ScenarioError, match=r"expected at least one agent period \(0\.02 s"):
        admit(paper(thresholds__max_age=0.01), "lockstep")
    assert admit(paper(thresholds__max_age=0.3, agents__reception="fixed_lag"), "lockstep").proven


def test_a_derived_bound_beyond_the_limit_falls_back_and_says_so():
    age = admit(paper(network__default__delay=0.2, agents__reception="newest"), "lockstep")
    assert age.requested == "derived" and age.max_age == pytest.approx(0.22) and not age.proven
    assert "above the largest admissible 0.12 s" in age.note
    jitter = {"kind": "exponential", "scale": 0.01}
    assert admit(paper(network__default__jitter=jitter, agents__reception="newest"), "lockstep").unbounded
    # the default under delay is fixed-lag reception, whose bound exists at any age
    default = paper(network__default__delay=0.2)
    assert default.agents.reception == "fixed_lag" and admit(default, "lockstep").proven


def test_the_same_adversary_breaks_a_bound_that_ignores_message_age():
    # the instant-communication (lag-0) bound, hit by ages of up to 5 periods: stale values released
    # all at once push the residual 5-10 % over it; the age-aware bound of the same ages holds
    scenario = paper(duration=20.0)
    unaware = admit(
        scenario.model_copy(update={"thresholds": scenario.thresholds.model_copy(update={"max_age": 0.02})}), "lockstep"
    )
    attack = adversary.stale_then_fresh(4, 5)
    broken = adversary.run(scenario, attack, adversary.aligned(scenario, 0, 1, 900), 1000, unaware)
    assert broken.worst > 1.05
    aware_scenario = paper(duration=20.0, thresholds__max_age=0.1)
    aware = admit(aware_scenario, "lockstep")
    assert aware.lags == 4
    held = adversary.run(aware_scenario, attack, adversary.aligned(aware_scenario, 0, 1, 900), 1000, aware)
    assert held.worst <= 1.0


def test_fixed_lag_reception_at_half_a_second_flags_both_paper_faults_everywhere(tmp_path):
    # the paper simulation with 0.48 s of delay on every link: max_age 0.5 s, proven, and every
    # observer flags both faulty robots with no false alarm; every Y was used exactly 0.5 s old
    from zenfdi.orchestrator.lockstep.runner import simulate

    summary = simulate(
        scenario_variant(network__default__delay=0.48, agents__reception="fixed_lag", thresholds__lag_window=0.0),
        tmp_path,
        figures=False,
    )
    assert summary.age_bound is not None and summary.age_bound.proven and summary.age_bound.lags == 24
    assert summary.false_alarms == [] and summary.link_alarms == []
    assert all(fault.detected_by_all for fault in summary.faults), [f.detected_by for f in summary.faults]
    ages = [link.age_s for agent in summary.agents.values() for link in agent.links.values()]
    assert all(a.p50 == pytest.approx(0.5, rel=2e-3) and a.max == pytest.approx(0.5) for a in ages)


@pytest.mark.parametrize("lags", [0, 3, 12])
def test_the_fixed_lag_bound_equals_the_worst_case_of_the_update_rule_run_backwards(lags):
    # two derivations of the same number: the forward positive recursion of the residuals (lagged_terms)
    # and the l1 norm of the observer's own update rule with every link exactly `lags` ticks stale,
    # differentiated backwards (tests/support/age_limits.py)
    from tests.support.age_limits import worst_response

    scenario = paper()
    adjacency, ticks = scenario.adjacency(), 400
    stale = {(j, i): ticks for i in range(5) for j in range(5) if adjacency[i, j]}
    for target in range(5):
        backwards = worst_response(adjacency, target, stale, lags, ticks, 2.0, 0.02, 0.05, 0.05)
        forward = exact_threshold(
            lagged_terms(adjacency, 2.0, 0.02, lags, ticks, range(5)), range(5), 2.0, 0.05, 0.05, 0.0
        )
        assert np.allclose(backwards, forward[ticks - 1, :, target], rtol=1e-12, atol=1e-15)
