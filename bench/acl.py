"""Benchmark: what access control costs, ACL on and off side by side in one run.

    python bench/acl.py                         # N=5 at 50 Hz, then N=50 at 10 Hz, 30 s runs, off/on twice
    python bench/acl.py --case 5:50 --duration 20 --repeat 1

Each case (robots:agent rate) runs the fault-free scenario of bench/emulator.py through ``zenfdi run``
with ``--no-acl`` and with the default (usrpwd + access control generated from the graph, fresh
credentials), alternating off, on, off, on, ... so that drifts of the machine's load hit both alike.
From each run's summary.json it reads: y transport latency publish -> receipt (median of the links'
p50, worst link's p99), agent CPU per tick (median agent's p50), the orchestrator's CPU (it is the
router: every message goes through it, so that is where the ACL is evaluated), the total CPU in cores
(children + orchestrator over the run's wall time) and missed ticks; then the medians of the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import yaml
from emulator import scenario  # bench/emulator.py: the same scenarios as the emulator benchmark

from zenfdi.orchestrator.results import read_summary


@dataclass(frozen=True)
class Figures:
    latency_p50_ms: float
    latency_p99_ms: float
    agent_cpu_ms: float
    router_cpu_cores: float
    total_cpu_cores: float
    missed_percent: float


def run(robots: int, rate: float, duration: float, acl: bool) -> Figures | str:
    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-acl-") as tmp:
        path = Path(tmp) / "scenario.yaml"
        path.write_text(yaml.safe_dump(scenario(robots, rate, duration)))
        out = Path(tmp) / "out"
        argv = [sys.executable, "-m", "zenfdi", "run", str(path), "--out", str(out), "--wait", "300", "--no-figures"]
        if not acl:
            argv.append("--no-acl")
        done = subprocess.run(argv, capture_output=True, text=True, timeout=duration + 600, check=False)
        if done.returncode != 0:
            return f"run failed ({done.returncode}): {done.stdout[-600:]}{done.stderr[-600:]}"
        summary = read_summary(out / "summary.json")
    timing = summary.timing
    if timing is None:
        return "the summary has no timing"
    links = [link.latency_s for link in summary.network.links.values() if link.latency_s]
    loops = [a.loop for a in summary.agents.values() if a.loop is not None]
    return Figures(
        latency_p50_ms=statistics.median(p.p50 or 0.0 for p in links) * 1e3,
        latency_p99_ms=max(p.p99 or 0.0 for p in links) * 1e3,
        agent_cpu_ms=statistics.median(loop.cpu_per_step_s.p50 or 0.0 for loop in loops) * 1e3,
        router_cpu_cores=timing.cpu_s.orchestrator / timing.wall_s,
        total_cpu_cores=(timing.cpu_s.children + timing.cpu_s.orchestrator) / timing.wall_s,
        missed_percent=100 * (timing.missed_tick_fraction or 0.0),
    )


ROWS = (
    ("y latency p50 (ms)", "latency_p50_ms", "{:.3f}"),
    ("y latency worst p99 (ms)", "latency_p99_ms", "{:.2f}"),
    ("agent CPU per tick p50 (ms)", "agent_cpu_ms", "{:.3f}"),
    ("orchestrator+router CPU (cores)", "router_cpu_cores", "{:.3f}"),
    ("total CPU (cores)", "total_cpu_cores", "{:.3f}"),
    ("missed ticks (%)", "missed_percent", "{:.3f}"),
)


def report(robots: int, rate: float, duration: float, off: list[Figures], on: list[Figures]) -> None:
    print(f"N={robots} agents at {rate:g} Hz, {duration:g} s runs, {len(off)} off / {len(on)} on (medians):")
    print(f"  {'':34} {'ACL off':>9} {'ACL on':>9} {'on - off':>9}")
    for label, name, fmt in ROWS:
        a = statistics.median(getattr(f, name) for f in off)
        b = statistics.median(getattr(f, name) for f in on)
        change = f" ({100 * (b - a) / a:+.1f} %)" if name.endswith("cores") and a > 0 else ""
        print(f"  {label:34} {fmt.format(a):>9} {fmt.format(b):>9} {fmt.format(b - a):>9}{change}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", action="append", help="ROBOTS:RATE_HZ (repeatable)")
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--repeat", type=int, default=2, help="off/on pairs per case")
    args = parser.parse_args()
    for case in args.case or ["5:50", "50:10"]:
        robots, rate = int(case.split(":")[0]), float(case.split(":")[1])
        results: dict[bool, list[Figures]] = {False: [], True: []}
        for _ in range(args.repeat):
            for acl in (False, True):
                figures = run(robots, rate, args.duration, acl)
                if isinstance(figures, str):
                    print(f"N={robots} at {rate:g} Hz, ACL {'on' if acl else 'off'}: {figures}")
                    continue
                results[acl].append(figures)
        if results[False] and results[True]:
            report(robots, rate, args.duration, results[False], results[True])


if __name__ == "__main__":
    main()
