"""The emulator beside the lockstep runner on the same scenario and seeds (the README's table).

    python bench/compare_runners.py [--scenario configs/paper-simulation.yaml] [--seeds 0 1 2]

For each seed it runs ``zenfdi simulate`` and ``zenfdi run`` (real processes over Zenoh) with the
exact thresholds and prints one Markdown row per seed and fault: who detected it, median and last
detection delay in each runner, and the false alarms of each.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from zenfdi.orchestrator.results.summary import FaultScore, Summary, read_summary


def run(command: str, scenario: str, seed: int, out: Path, threshold: str) -> Summary:
    extra = ["--no-figures"] if command == "simulate" else []
    argv = [sys.executable, "-m", "zenfdi", command, scenario, "--out", str(out), "--seed", str(seed)]
    subprocess.run([*argv, "--threshold", threshold, *extra], check=True, capture_output=True, text=True, timeout=900)
    return read_summary(out / "summary.json")


def fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def detected(fault: FaultScore) -> str:
    return f"{sum(t is not None for t in fault.detected_by.values())}/{len(fault.detected_by)}"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenario", default="configs/paper-simulation.yaml")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--threshold", default="exact")
    args = parser.parse_args()
    print(
        "| seed | robot | fault | detected by (lockstep / emulator) | median delay s (lockstep / emulator) "
        "| last delay s | false alarms |"
    )
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            lock = run("simulate", args.scenario, seed, Path(tmp) / f"l{seed}", args.threshold)
            emu = run("run", args.scenario, seed, Path(tmp) / f"e{seed}", args.threshold)
            for fl, fe in zip(lock.faults, emu.faults, strict=True):
                print(
                    f"| {seed} | {fl.robot} | {fl.kind} | {detected(fl)} / {detected(fe)} "
                    f"| {fmt(fl.delay.median)} / {fmt(fe.delay.median)} | {fmt(fl.delay.last)} / {fmt(fe.delay.last)} "
                    f"| {len(lock.false_alarms)} / {len(emu.false_alarms)} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
