"""How much message age costs the thresholds, route by route, and what no route can beat.

    python bench/age_routes.py [--graphs paper directed_ring] [--horizon 120] [--ages 0.05 0.1 0.2 0.5]

For each graph (k_o = 2, 50 Hz, nu_bar = eta_bar = 0.05) it prints, with the project's own functions:

- the largest max_age the newest-message observer admits (the small-gain condition of the bootstrap);
- the steady inflation mu(tau)/mu(0) of the bootstrapped bound (newest-message reception) and of the
  exact fixed-lag bound (agents.reception: fixed_lag), min-max over observers and targets, at the
  horizon (s);
- a lower bound on ANY sound threshold of the newest-message observer at that age: the worst-case
  (sign-aligned) noise response to one observer's residual, for an admissible age pattern found by a
  search over "hold every link stale, then release links fresh one after another" patterns; its
  l1 norm is evaluated exactly by one backward (adjoint) pass of the delayed observer. Reported as
  LB/mu(0) for the most exposed observer, and the LB in m for targets 2 and 3 of the paper graph.

Initial errors are left out (noise-only, steady); y_bar_0 does not change the steady values.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repository: tests/support has the limits
from tests.support.age_limits import lower_bound
from zenfdi.agents.thresholds.continuous import exact_threshold
from zenfdi.agents.thresholds.discrete import (
    bootstrapped_threshold,
    lag_gain,
    lagged_terms,
    largest_admissible_lags,
    residual_kernels,
)
from zenfdi.graph import adjacency, laplacian, named_arcs

PAPER_ARCS = [(1, 2), (2, 3), (3, 4), (4, 5), (5, 1), (4, 2)]
K_O, DT, NU, ETA = 2.0, 0.02, 0.05, 0.05


def graph(name: str) -> np.ndarray:
    if name == "paper":
        return adjacency(PAPER_ARCS, 5)
    return adjacency(named_arcs(name, 5), 5)


def steady(adj: np.ndarray, lags: int, ticks: int, fixed: bool, kernels=None) -> np.ndarray:
    """(observer, target) m at the horizon: fixed-lag exact, or the bootstrap over lags (newest)."""
    count = adj.shape[0]
    observers = range(count)
    if fixed or lags == 0:
        terms = lagged_terms(adj, K_O, DT, lags, ticks, observers)
        return exact_threshold(terms, observers, K_O, NU, ETA, 0.0)[-1]
    base = exact_threshold(lagged_terms(adj, K_O, DT, 0, ticks, observers), observers, K_O, NU, ETA, 0.0)
    return bootstrapped_threshold(base, kernels, adj, K_O, DT, lags)[-1]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--graphs", nargs="+", default=["paper", "directed_ring"])
    parser.add_argument("--horizon", type=float, default=120.0, help="s: where the steady values are read")
    parser.add_argument("--ages", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.5])
    parser.add_argument("--search-horizon", type=float, default=30.0, help="s of the lower-bound runs")
    parser.add_argument("--lower-bound-from", type=float, default=0.1, help="s: search lower bounds from this age")
    args = parser.parse_args()
    ticks = int(args.horizon / DT) + 1
    targets = {"paper": (1, 2), "directed_ring": (0,)}  # robots 2 and 3 of the paper; any robot of the ring
    for name in args.graphs:
        adj = graph(name)
        kernels = residual_kernels(laplacian(adj), K_O, DT)
        largest = largest_admissible_lags(lag_gain(kernels, adj, K_O, DT))
        base = steady(adj, 0, ticks, fixed=True)
        print(
            f"{name} graph, 50 Hz, k_o = 2: newest-message bootstrap admits max_age up to "
            f"{(largest + 1) * DT:g} s ({largest} lags); fixed-lag reception admits any"
        )
        for tau in args.ages:
            lags = int(np.floor(tau / DT + 1e-9)) - 1
            fixed = steady(adj, lags, ticks, fixed=True) / base
            boot = steady(adj, lags, ticks, fixed=False, kernels=kernels) / base if lags <= largest else None
            boot_text = f"{boot.min():.2f}-{boot.max():.2f}" if boot is not None else "not admissible"
            print(
                f"  max_age {tau:g} s ({lags} lags): inflation mu(tau)/mu(0), min-max over observers and targets: "
                f"bootstrap (newest) {boot_text}, fixed lag {fixed.min():.2f}-{fixed.max():.2f}"
            )
            if tau < args.lower_bound_from:
                continue
            started = time.perf_counter()
            search_ticks = int(args.search_horizon / DT)
            for k in targets[name]:
                bound = lower_bound(adj, k, lags, search_ticks, K_O, DT, NU, ETA)
                print(
                    f"    target {k + 1}: any sound threshold (newest) >= {' '.join(f'{v:.3f}' for v in bound)} m "
                    f"(x{' '.join(f'{v:.2f}' for v in bound / base[:, k])} mu(0)); fixed lag "
                    f"{' '.join(f'{v:.3f}' for v in (fixed * base)[:, k])} m"
                )
            print(f"    (lower-bound search {time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
