"""Benchmark: the lockstep runner and the threshold precompute, as a user meets them.

    python bench/lockstep.py [--repeats 3] [--skip-campaign]

Prints, with the machine: the floor of any such command (the interpreter's start and the imports,
measured alone); the whole ``zenfdi simulate configs/paper-simulation.yaml`` command
(interpreter start and imports included) with and without figures, its real-time factor; the same
at N = 50 (bench ring, 10 Hz, 60 s); the wall time of ``zenfdi campaign configs/campaigns/delay-loss.yaml
--runner lockstep``; and the exact-threshold precompute of one agent at N = 100 (its own row, what
every agent process computes at start-up), without the host's cache and from it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from machine import ROOT, describe

PAPER = ROOT / "configs" / "paper-simulation.yaml"
N50 = ["--set", "robots.count=50", "--set", "graph={kind: ring}", "--set", "agents.rate=10", "--set", "faults=[]"]


def command_seconds(argv: list[str], env: dict[str, str] | None = None) -> float:
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "zenfdi", *argv], capture_output=True, text=True, env=env, check=False)
    elapsed = time.perf_counter() - started
    if done.returncode != 0:
        sys.exit(f"zenfdi {' '.join(argv)} failed ({done.returncode}): {done.stderr[-600:]}")
    return elapsed


FLOOR_IMPORTS = (
    "import zenfdi.cli, zenfdi.cli.runs, zenfdi.orchestrator.lockstep.runner, zenfdi.orchestrator.run.folders"
)


def python_seconds(code: str) -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    return time.perf_counter() - started


def median_seconds(argv: list[str], repeats: int, env: dict[str, str] | None = None) -> tuple[float, float, float]:
    walls = [command_seconds(argv, env) for _ in range(repeats)]
    return statistics.median(walls), min(walls), max(walls)


def precompute_seconds(robots: int, rate: float, duration: float, cache: str | None) -> float:
    code = (
        "import time\n"
        "from zenfdi.agents.thresholds.age import admit\n"
        "from zenfdi.agents.thresholds.tables import thresholds_for\n"
        "from zenfdi.scenario import load_scenario\n"
        f"s = load_scenario({str(PAPER)!r}, overrides={{'robots.count': {robots}, 'graph': {{'kind': 'ring'}}, "
        f"'agents.rate': {rate}, 'duration': {duration}, 'faults': []}})\n"
        "age = admit(s, 'emulator')\n"
        "t = time.perf_counter(); thresholds_for(s, [0], age); print(time.perf_counter() - t)\n"
    )
    env = {**os.environ, "ZENFDI_CACHE_DIR": cache} if cache else {**os.environ, "ZENFDI_CACHE": "off"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return float(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-campaign", action="store_true")
    args = parser.parse_args()
    print(describe())
    floors = []
    for code in ("pass", "import numpy, pydantic, yaml, msgpack, ddsketch", FLOOR_IMPORTS):
        walls = [python_seconds(code) for _ in range(args.repeats)]
        floors.append(f"{statistics.median(walls):.2f} s")
    print(
        f"floor of the whole command: interpreter start {floors[0]}, with the third-party imports {floors[1]}, "
        f"with everything zenfdi simulate imports before it simulates {floors[2]} (medians of {args.repeats})"
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = ["--out", f"{tmp}/out", "--force"]
        for label, extra, scenario_s in (
            ("paper simulation (N = 5, 60 s), --no-figures", ["--no-figures"], 60.0),
            ("paper simulation (N = 5, 60 s), with figures", [], 60.0),
            ("N = 50 ring at 10 Hz, 60 s, --no-figures", ["--no-figures", *N50], 60.0),
        ):
            argv = ["simulate", str(PAPER), *out, *extra]
            median, low, high = median_seconds(argv, args.repeats)
            print(
                f"zenfdi simulate, {label}: {median:.2f} s (min {low:.2f}, max {high:.2f}, {args.repeats} runs) "
                f"-> {scenario_s / median:.0f}x real time"
            )
        if not args.skip_campaign:
            campaign = ROOT / "configs" / "campaigns" / "delay-loss.yaml"
            seconds = command_seconds(["campaign", str(campaign), "--runner", "lockstep", "--out", f"{tmp}/campaign"])
            print(f"zenfdi campaign configs/campaigns/delay-loss.yaml --runner lockstep: {seconds:.1f} s (one run)")
        for rate, duration in ((10.0, 20.0), (10.0, 60.0), (50.0, 60.0)):
            cold = precompute_seconds(100, rate, duration, None)
            cache = f"{tmp}/cache-{rate:g}-{duration:g}"
            precompute_seconds(100, rate, duration, cache)  # fills the cache
            warm = precompute_seconds(100, rate, duration, cache)
            print(
                f"exact threshold precompute, one agent, N = 100 ring at {rate:g} Hz for {duration:g} s: "
                f"{cold:.3f} s without the cache, {warm:.3f} s from it"
            )


if __name__ == "__main__":
    main()
