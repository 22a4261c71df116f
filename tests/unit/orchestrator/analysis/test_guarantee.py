"""The expected fraction of ticks beyond the bound (orchestrator/analysis/guarantee.py) against the
project's own link model: messages sent on the tick grid through a seeded link, and for each tick
whether any of the Y the playout buffer may use within the bound had been released by then."""

from __future__ import annotations

import pytest

from tests.conftest import scenario_variant
from zenfdi.network import LinkModel
from zenfdi.orchestrator.analysis.guarantee import expected_violation_fraction, unavailable_in_a_row

DT = 0.02
GE = {"p_good_to_bad": 0.025, "p_bad_to_good": 0.25}


def measured(network: dict, base: int, window: int, ticks: int = 40_000) -> float:
    scenario = scenario_variant(network__default=network)
    link = LinkModel.for_link(scenario.network, 7, 1, 2)
    released: set[int] = set()
    beyond = 0
    for n in range(1, ticks):
        link.offer(n, (n - 1) * DT)  # Y^n, sent at tick n - 1
        released.update(seq for _, seq in link.release(n * DT))
        first, last = n - base - window, n - base
        if first >= 1 and not any(seq in released for seq in range(first, last + 1)):
            beyond += 1
    return beyond / (ticks - 1 - base - window)


@pytest.mark.parametrize(
    "network, base, window",
    [
        ({"loss": 0.3}, 0, 2),
        ({"delay": 0.48, "loss": 0.3}, 24, 2),
        ({"jitter": {"kind": "uniform", "scale": 0.05}, "loss": 0.1}, 0, 4),  # jitter makes the newest ones late
        ({"delay": 0.03, "burst": GE}, 1, 3),
        ({"jitter": {"kind": "exponential", "scale": 0.02}, "loss": 0.2, "burst": GE}, 2, 2),
        ({"delay": 0.01, "reorder": 0.3, "reorder_delay": 0.04, "loss": 0.2}, 0, 2),
    ],
    ids=["bernoulli", "bernoulli-delayed", "jitter", "gilbert-elliott", "ge-exponential", "reorder"],
)
def test_the_expected_fraction_is_what_the_link_model_does(network, base, window):
    scenario = scenario_variant(network__default=network)
    slacks = [(d + 1) * DT for d in range(base, base + window + 1)]
    expected = unavailable_in_a_row(scenario.network.settings(1, 2), slacks)
    got = measured(network, base, window)
    assert got == pytest.approx(expected, rel=0.12, abs=2e-3), (got, expected)
    links = len(scenario.listened_arcs())
    assert expected_violation_fraction(scenario, base, window) == pytest.approx(1 - (1 - expected) ** links)
