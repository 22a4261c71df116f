"""Benchmark: the lockstep runner's real-time factor and the threshold precompute time.

    python bench/lockstep.py [--repeats 3]

Prints the real-time factor (scenario seconds per wall second) on the paper simulation and the time
to precompute the exact thresholds at N = 5, 20, 50 on a directed ring: for one agent (its own row,
what each agent process computes at start-up) and for all observers (what the lockstep runner does).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from zenfdi.agents import thresholds as th
from zenfdi.graph import adjacency, laplacian, named_arcs
from zenfdi.orchestrator.lockstep import simulate
from zenfdi.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    scenario = load_scenario(ROOT / "configs" / "paper-simulation.yaml")
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            start = time.perf_counter()
            simulate(scenario, Path(tmp) / str(r), figures=False)
            walls.append(time.perf_counter() - start)
    wall = statistics.median(walls)
    print(
        f"lockstep paper-simulation: {scenario.duration:.0f} s simulated in {wall:.2f} s (median of {args.repeats}) "
        f"-> real-time factor {scenario.duration / wall:.1f}x"
    )

    for count in (5, 20, 50):
        lap = laplacian(adjacency(named_arcs("directed_ring", count), count))
        ticks = (60 * 50) + 1
        for label, observers in (("one agent", [0]), ("all observers", list(range(count)))):
            start = time.perf_counter()
            terms = th.exact_terms(lap, 2.0, 0.02, ticks, observers)
            th.exact_threshold(terms, observers, 2.0, 0.05, 0.05, 5.0)
            elapsed = time.perf_counter() - start
            print(f"exact threshold precompute N={count:>2} ({label:>13}, 60 s at 50 Hz): {elapsed:.3f} s")


if __name__ == "__main__":
    main()
