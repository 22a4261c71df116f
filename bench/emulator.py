"""Benchmark: the emulator on this machine (real processes, real Zenoh).

    python bench/emulator.py                      # N=5 at 50 Hz, then N=50 at 10 Hz
    python bench/emulator.py --case 5:50 --case 30:10 --duration 20

For each case (robots:agent rate) it runs a fault-free scenario on an undirected ring through
``zenfdi run`` and prints, from the run's summary.json: missed-tick fraction (mean and worst agent),
y transport latency publish -> receipt (median of the links' p50, worst link's p99), y age at use
publish -> the tick that uses it (same), agent CPU per tick (median agent's p50/p99) and total CPU
in cores (all children + orchestrator, over the run's wall time).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from zenfdi.orchestrator.results import read_summary


def scenario(robots: int, rate: float, duration: float) -> dict:
    plant_rate = 200.0 if robots <= 10 else 2 * rate  # 200 Hz poses for 50 robots would be 10k msg/s on 2 cores
    return {
        "name": f"bench-{robots}-at-{rate:g}hz",
        "duration": duration,
        "robots": {"count": robots, "placement": {"kind": "uniform_box", "center": [0.0, 0.0], "size": [2.0, 2.0]}},
        "graph": {"kind": "ring"},
        "plant": {"rate": plant_rate},
        "agents": {"rate": rate},
        "task": {
            "centroid": {
                "kind": "sinusoid",
                "center": [0.0, 0.0],
                "velocity": [0.05, 0.0],
                "amplitude": [0.0, 0.5],
                "omega": 0.157,
            },
            "formation": [{"kind": "line", "spacing": 0.4, "direction": [0.0, 1.0]}],
        },
        "thresholds": {"mode": "exact"},
    }


def run_case(robots: int, rate: float, duration: float) -> None:
    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-") as tmp:
        path = Path(tmp) / "scenario.yaml"
        spec = scenario(robots, rate, duration)
        path.write_text(yaml.safe_dump(spec))
        out = Path(tmp) / "out"
        argv = [sys.executable, "-m", "zenfdi", "run", str(path), "--out", str(out), "--wait", "120"]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=duration + 300, check=False)
        if done.returncode != 0:
            print(
                f"N={robots} at {rate:g} Hz: run failed ({done.returncode}): {done.stdout[-800:]}{done.stderr[-800:]}"
            )
            return
        summary = read_summary(out / "summary.json")
    loops = [a.loop for a in summary.agents.values() if a.loop is not None]
    missed = [loop.missed / max(1, loop.scheduled) for loop in loops]
    links = [link for link in summary.network.links.values() if link.latency_s and link.age_s]
    lat50 = statistics.median(link.latency_s.p50 or 0.0 for link in links if link.latency_s) * 1e3
    lat99 = max(link.latency_s.p99 or 0.0 for link in links if link.latency_s) * 1e3
    age50 = statistics.median(link.age_s.p50 or 0.0 for link in links if link.age_s) * 1e3
    age99 = max(link.age_s.p99 or 0.0 for link in links if link.age_s) * 1e3
    cpu50 = statistics.median(loop.cpu_per_step_s.p50 or 0.0 for loop in loops) * 1e3
    cpu99 = statistics.median(loop.cpu_per_step_s.p99 or 0.0 for loop in loops) * 1e3
    timing = summary.timing
    if timing is None:
        print(f"N={robots} at {rate:g} Hz: the summary has no timing")
        return
    cores = (timing.cpu_s.children + timing.cpu_s.orchestrator) / timing.wall_s
    links_all = summary.network.links.values()
    delivered = sum(link.delivered or 0 for link in links_all) / max(1, sum(link.sent or 0 for link in links_all))
    plant_rate = spec["plant"]["rate"]
    print(
        f"N={robots:>3} agents at {rate:g} Hz (plant {plant_rate:g} Hz), {duration:g} s run, "
        f"{timing.wall_s:.1f} s wall:"
    )
    print(f"  missed ticks: mean {100 * statistics.mean(missed):.3f} %, worst agent {100 * max(missed):.3f} %")
    print(
        f"  y latency publish->receipt: p50 {lat50:.2f} ms, worst link p99 {lat99:.2f} ms; "
        f"delivered {100 * delivered:.2f} %"
    )
    print(f"  y age at use: p50 {age50:.2f} ms, worst link p99 {age99:.2f} ms (agent period {1e3 / rate:.0f} ms)")
    print(
        f"  agent CPU per tick: p50 {cpu50:.3f} ms, p99 {cpu99:.3f} ms; total CPU {cores:.2f} cores "
        f"(children + orchestrator, start-up included)"
    )
    print(f"  false alarms: {len(summary.false_alarms)}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", action="append", help="ROBOTS:RATE_HZ (repeatable)")
    parser.add_argument("--duration", type=float, default=30.0)
    args = parser.parse_args()
    for case in args.case or ["5:50", "50:10"]:
        robots, rate = case.split(":")
        run_case(int(robots), float(rate), args.duration)


if __name__ == "__main__":
    main()
