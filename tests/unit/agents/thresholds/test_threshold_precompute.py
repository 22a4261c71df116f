"""The shipped threshold precompute (each observer's rows, matrix powers, a closed-form tail) against the
fine-grid one (every tick, every observer, no tail: tests/support/reference_thresholds.py): never below it,
and above it by at most the tail's tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from tests.support.adversary import strongly_connected
from tests.support.reference_thresholds import fine_lagged_terms
from zenfdi.agents.thresholds.continuous import exact_threshold, grounded_laplacians
from zenfdi.agents.thresholds.discrete import TAIL_TOLERANCE, Weights, lagged_terms
from zenfdi.graph import adjacency, laplacian, named_arcs

K_O, DT = 2.0, 0.02
NU, ETA, Y0 = 0.05, 0.05, 5.0
ROUNDING = 1e-12  # relative: the two compute the same sums in a different order

GRAPHS = {
    "paper": (adjacency([(1, 2), (2, 3), (3, 4), (4, 5), (5, 1), (4, 2)], 5), range(5), 6001),
    "complete-10": (adjacency(named_arcs("complete", 10), 10), range(10), 6001),
    "random-12": (adjacency(strongly_connected(12, 3), 12), range(12), 6001),
    "line-8": (adjacency(named_arcs("line", 8), 8), range(8), 4001),
    "ring-20": (adjacency(named_arcs("ring", 20), 20), [0, 9, 19], 3001),
    "directed-ring-50": (adjacency(named_arcs("directed_ring", 50), 50), [0, 17, 49], 2001),
    "random-50": (adjacency(strongly_connected(50, 1, 0.02), 50), [0, 21, 38], 2001),  # M_k nearly defective
}
TAILS = {("paper", 0), ("paper", 3), ("complete-10", 0)}  # where a tail is reached within the ticks


def thresholds(terms, observers):
    return exact_threshold(terms, list(observers), K_O, NU, ETA, Y0)


@pytest.mark.parametrize("lags", [0, 3])
@pytest.mark.parametrize("graph", list(GRAPHS))
def test_the_fast_precompute_is_never_below_the_fine_grid_one_and_tight(graph, lags):
    matrix, observers, ticks = GRAPHS[graph]
    fine = thresholds(fine_lagged_terms(matrix, K_O, DT, lags, ticks, list(observers)), observers)
    fast_terms = lagged_terms(matrix, K_O, DT, lags, ticks, observers, Weights(Y0, ETA, NU))
    fast = thresholds(fast_terms, observers)
    assert len(fast) <= ticks
    stands_for = fast[np.minimum(np.arange(ticks), len(fast) - 1)]  # the last row holds for every later tick
    assert (stands_for >= fine * (1 - ROUNDING)).all()
    assert (stands_for <= fine * (1 + TAIL_TOLERANCE + ROUNDING)).all()
    if (graph, lags) in TAILS:
        assert len(fast) < ticks  # a tail was reached: what is checked above includes it


def test_the_random_graph_of_50_has_nearly_defective_grounded_laplacians():
    # what makes an eigen-decomposition lose every digit, and what the precompute must survive
    grounded = grounded_laplacians(laplacian(GRAPHS["random-50"][0]))
    worst = max(np.linalg.cond(np.linalg.eig(grounded[k])[1]) for k in GRAPHS["random-50"][1])
    assert worst > 1e6


def test_without_noise_there_is_no_tail_to_take():
    # the thresholds decay to zero: no constant tail is within a relative tolerance of them
    matrix, observers, ticks = GRAPHS["paper"]
    fast = lagged_terms(matrix, K_O, DT, 0, ticks, observers, Weights(Y0, 0.0, 0.0))
    fine = fine_lagged_terms(matrix, K_O, DT, 0, ticks, list(observers))
    assert len(fast.initial) == ticks
    assert np.allclose(fast.initial, fine.initial, rtol=1e-12, atol=0)


def test_one_observer_alone_gets_its_row_of_the_team():
    matrix, _, ticks = GRAPHS["random-12"]
    team = lagged_terms(matrix, K_O, DT, 2, ticks, range(12), Weights(Y0, ETA, NU))
    alone = lagged_terms(matrix, K_O, DT, 2, ticks, [7], Weights(Y0, ETA, NU))
    rows = thresholds(team, range(12))[:, 7]
    mine = thresholds(alone, [7])[:, 0]
    last = max(len(rows), len(mine))
    assert np.allclose(
        rows[np.minimum(np.arange(last), len(rows) - 1)], mine[np.minimum(np.arange(last), len(mine) - 1)], rtol=1e-12
    )
