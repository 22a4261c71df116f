"""What the lag window costs to compute, against today's fixed-lag tables, A/B in one run.

    python bench/window_tables.py [--duration 60] [--lags 4 24] [--window 2] [--repeats 3]

For the paper graph (k_o = 2, 50 Hz) and each base lag D it times, interleaved and repeated (the
median is printed), with the cache off:

- A, fixed-lag: the exact constant-lag-D tables of every observer (``discrete.lagged_terms``), what a
  fixed-lag run computes today;
- B, window: the same tables, then the window's kernels and its bootstrapped thresholds over the whole
  run (``window.window_kernels``, ``window.window_threshold``), what a run with ``lag_window`` computes.

The target of issue 19: B at most 2 A.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from zenfdi.agents.thresholds.continuous import exact_threshold
from zenfdi.agents.thresholds.discrete import Weights, lagged_terms
from zenfdi.agents.thresholds.tables import every_tick
from zenfdi.agents.thresholds.window import window_kernels, window_threshold
from zenfdi.graph import adjacency

PAPER_ARCS = [(1, 2), (2, 3), (3, 4), (4, 5), (5, 1), (4, 2)]
K_O, DT, NU, ETA, Y0 = 2.0, 0.02, 0.05, 0.05, 2.9


def fixed_lag(adj: np.ndarray, lags: int, ticks: int) -> np.ndarray:
    everyone = range(adj.shape[0])
    terms = lagged_terms(adj, K_O, DT, lags, ticks, everyone, Weights(Y0, ETA, NU))
    return every_tick(exact_threshold(terms, everyone, K_O, NU, ETA, Y0), ticks)


def windowed(adj: np.ndarray, lags: int, window: int, ticks: int) -> np.ndarray:
    exact = fixed_lag(adj, lags, ticks)
    return window_threshold(exact, window_kernels(adj, K_O, DT, lags), adj, K_O, DT, window)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--lags", type=int, nargs="+", default=[4, 24])
    parser.add_argument("--window", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    adj = adjacency(PAPER_ARCS, 5)
    ticks = round(args.duration / DT) + 1
    print(f"paper graph, {args.duration:g} s at {1 / DT:g} Hz ({ticks} ticks), window K = {args.window}")
    print("base lag D | A fixed-lag s | B window s | B / A")
    for lags in args.lags:
        a, b = [], []
        for _ in range(args.repeats):
            start = time.perf_counter()
            fixed_lag(adj, lags, ticks)
            a.append(time.perf_counter() - start)
            start = time.perf_counter()
            windowed(adj, lags, args.window, ticks)
            b.append(time.perf_counter() - start)
        ta, tb = statistics.median(a), statistics.median(b)
        print(f"{lags:10d} | {ta:13.3f} | {tb:10.3f} | {tb / ta:5.2f}")


if __name__ == "__main__":
    main()
