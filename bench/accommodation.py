"""Lockstep run time with accommodation off and on (A/B in one run, interleaved): the paper's faults on
configs/accommodation.yaml, ``none`` against ``both``; prints seconds per simulated second.

    python bench/accommodation.py [--repeats 3] [--duration 60]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "accommodation.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=60.0)
    args = parser.parse_args()
    times: dict[str, list[float]] = {"none": [], "both": []}
    for _ in range(args.repeats):
        for mode, values in times.items():
            scenario = load_scenario(CONFIG, {"accommodation.mode": mode, "duration": args.duration})
            with tempfile.TemporaryDirectory() as out:
                start = time.perf_counter()
                simulate(scenario, Path(out), figures=False)
                values.append(time.perf_counter() - start)
    for mode, values in times.items():
        best = min(values)
        print(f"{mode:5s}: best {best:.2f} s of {len(values)} ({best / args.duration * 1e3:.1f} ms per simulated s)")


if __name__ == "__main__":
    main()
