"""Campaign throughput, local (``--jobs 2``) against a 2-worker Dask cluster on loopback, in one run.

    python bench/campaign_throughput.py [--runs 8] [--runner lockstep|emulator] [--duration 26]

The same campaign (the paper simulation, ``--runs`` seeds) runs twice through ``zenfdi campaign``:
with ``--jobs 2``, then with ``--scheduler`` on a scheduler and two workers (``runs=1`` each)
started as processes on 127.0.0.1. It prints each one's wall time (report included) and runs per
minute, their ratio, the cluster's start-up time (not counted), and whether the two tables agree.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from zenfdi.orchestrator.campaign.loopback import LoopbackCluster

ROOT = Path(__file__).resolve().parent.parent
FAULTS = [
    {"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 10.0},
    {"robot": 2, "kind": "stop", "start": 12.0},
]


def campaign_seconds(campaign: Path, out: Path, *options: str) -> float:
    started = time.monotonic()
    argv = [sys.executable, "-m", "zenfdi", "campaign", str(campaign), "--out", str(out), *options]
    subprocess.run(argv, check=True, capture_output=True, text=True, timeout=3600)
    return time.monotonic() - started


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--runner", choices=("lockstep", "emulator"), default="lockstep")
    parser.add_argument("--duration", type=float, default=26.0, help="s of scenario time per run")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        campaign = folder / "throughput.yaml"
        spec = {
            "name": "throughput",
            "base": str(ROOT / "configs" / "paper-simulation.yaml"),
            "runner": args.runner,
            "seeds": list(range(args.runs)),
            "set": {"duration": args.duration, "faults": FAULTS},
            "margins": [1.0],
        }
        campaign.write_text(yaml.safe_dump(spec))
        local = campaign_seconds(campaign, folder / "local", "--jobs", "2")
        started = time.monotonic()
        with LoopbackCluster(folder / "cluster", workers=2) as cluster:
            start_up = time.monotonic() - started
            remote = campaign_seconds(campaign, folder / "remote", "--scheduler", cluster.address)
        same = (folder / "local" / "campaign.csv").read_text() == (folder / "remote" / "campaign.csv").read_text()
    print(f"{args.runs} {args.runner} runs of {args.duration:g} s (paper simulation), report included:")
    for label, seconds in (("local, --jobs 2", local), ("2-worker loopback Dask cluster", remote)):
        print(f"  {label + ':':<32}{seconds:6.1f} s  {60 * args.runs / seconds:5.1f} runs/min")
    print(f"  cluster / local throughput: {local / remote:.2f}; cluster start-up (not counted) {start_up:.1f} s")
    if args.runner == "lockstep":  # the emulator's delays move from run to run
        print(f"  same campaign.csv: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
