"""The link model (pure) does what each impairment says, measured on many messages."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tests.conftest import scenario_variant
from zenfdi.errors import ScenarioError
from zenfdi.network import LinkModel, cut_windows, link_rng
from zenfdi.scenario import BurstLoss, Jitter, LinkSettings, Network


def drive(model: LinkModel, count: int, period: float = 0.02) -> list[tuple[float, int]]:
    """Offer ``count`` messages one period apart; return (release time, message number) in release order."""
    released = []
    for n in range(count):
        model.offer(n, n * period)
        released += model.release(n * period)
    released += model.release(float("inf"))
    return released


def model(settings: LinkSettings, cuts=(), seed: int = 0) -> LinkModel:
    return LinkModel(1, 2, settings, list(cuts), link_rng(seed, 1, 2))


def test_bernoulli_loss_rate_is_what_was_asked():
    link = model(LinkSettings(loss=0.3))
    released = drive(link, 20000)
    assert abs(1 - len(released) / 20000 - 0.3) < 0.015
    assert link.counters.dropped_loss == 20000 - len(released)


def test_gilbert_elliott_loss_comes_in_bursts_at_the_stationary_rate():
    burst = BurstLoss(p_good_to_bad=0.05, p_bad_to_good=0.25, loss_good=0.0, loss_bad=1.0)
    link = model(LinkSettings(burst=burst))
    received = {n for _, n in drive(link, 40000)}
    lost = np.array([n not in received for n in range(40000)])
    stationary_bad = 0.05 / (0.05 + 0.25)
    assert abs(lost.mean() - stationary_bad) < 0.03
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]  # lengths of loss runs
    assert runs.mean() > 3.0  # mean burst 1 / p_bad_to_good = 4 messages, far above Bernoulli's ~1.2


def test_fixed_delay_and_jitter():
    released = drive(model(LinkSettings(delay=0.1)), 100)
    assert all(abs(t - (n * 0.02 + 0.1)) < 1e-9 for t, n in released)
    released = drive(model(LinkSettings(delay=0.1, jitter=Jitter(kind="uniform", scale=0.04))), 5000)
    extra = np.array([t - n * 0.02 - 0.1 for t, n in released])
    assert extra.min() >= 0 and extra.max() <= 0.04 and abs(extra.mean() - 0.02) < 0.002


def test_duplication_and_reordering():
    link = model(LinkSettings(duplicate=0.2))
    released = drive(link, 10000)
    assert abs(len(released) / 10000 - 1.2) < 0.02 and link.counters.duplicated == len(released) - 10000
    released = drive(model(LinkSettings(reorder=0.2, reorder_delay=0.05)), 10000)
    order = [n for _, n in released]
    overtaken = sum(1 for a, b in itertools.pairwise(order) if b < a)
    assert overtaken > 1000 and sorted(order) == list(range(10000))


def test_down_windows_partitions_and_switching_arcs_cut_exactly_their_windows():
    network = Network.model_validate(
        {
            "down": [{"from": 1, "to": 2, "start": 1.0, "end": 2.0}],
            "partitions": [{"groups": [[1], [2, 3]], "start": 4.0, "end": 5.0}],
            "switching": [{"arc": [3, 1], "present": [[0.0, 1.0], [3.0, 4.0]]}],
        }
    )
    assert cut_windows(network, 1, 2) == [(1.0, 2.0), (4.0, 5.0)]
    assert cut_windows(network, 2, 1) == [(4.0, 5.0)]  # a partition cuts both ways
    assert cut_windows(network, 3, 1) == [(4.0, 5.0), (1.0, 3.0), (4.0, float("inf"))]
    assert cut_windows(network, 2, 3) == []
    link = LinkModel.for_link(network, 0, 1, 2)
    released = {n for _, n in drive(link, 300)}  # messages at n * 0.02 s
    assert {n for n in range(300) if n not in released} == set(range(50, 100)) | set(range(200, 250))


def test_settings_for_a_link_fall_back_to_the_default():
    network = Network.model_validate({"default": {"delay": 0.05}, "links": [{"from": 1, "to": 2, "loss": 0.3}]})
    assert network.settings(1, 2).loss == 0.3 and network.settings(1, 2).delay == 0.0
    assert network.settings(2, 3).delay == 0.05


@pytest.mark.parametrize(
    "network, field",
    [
        ({"links": [{"from": 1, "to": 9, "loss": 0.1}]}, "network.links.0"),
        ({"default": {"loss": 1.5}}, "network.default.loss"),
        ({"partitions": [{"groups": [[1, 2], [2, 3]], "start": 1.0}]}, "network.partitions.0.groups"),
        ({"default": {"jitter": {"kind": "pareto", "scale": 0.1}}}, "network.default.jitter.kind"),
    ],
)
def test_bad_network_settings_name_the_field(network, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        scenario_variant(network=network)
