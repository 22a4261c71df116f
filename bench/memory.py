"""Benchmark: memory of every process of a long emulator run, to show it stays flat.

    python bench/memory.py                          # N = 10 at 50 Hz for 30 minutes
    python bench/memory.py --robots 10 --rate 50 --minutes 3 --every 5

It runs ``zenfdi run`` on a fault-free ring (the emulator benchmark's scenario), reads the resident
memory (VmRSS in /proc) of the orchestrator and of every child it spawned, by PID, every ``--every``
seconds, and prints for each process type the RSS at the first sample after the warm-up and at the
end, and the slope of a least-squares line through the samples after the warm-up, in MB per minute.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml
from machine import describe

WARM_UP_S = 60.0  # s of run time before the slope is measured: start-up, tables, first checkpoints


def scenario(robots: int, rate: float, duration: float) -> dict:
    return {
        "name": f"memory-{robots}-at-{rate:g}hz",
        "duration": duration,
        "robots": {"count": robots, "placement": {"kind": "uniform_box", "center": [0.0, 0.0], "size": [2.0, 2.0]}},
        "graph": {"kind": "ring"},
        "plant": {"rate": 200.0 if robots <= 10 else 2 * rate},
        "agents": {"rate": rate},
        "task": {
            "centroid": {"kind": "sinusoid", "center": [0.0, 0.0], "velocity": [0.05, 0.0], "amplitude": [0.0, 0.5],
                         "omega": 0.157},
            "formation": [{"kind": "line", "spacing": 0.4, "direction": [0.0, 1.0]}],
        },
        "faults": [],
    }  # fmt: skip


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--every", type=float, default=10.0, help="s between samples")
    args = parser.parse_args()
    duration = args.minutes * 60.0
    print(describe())
    with tempfile.TemporaryDirectory(prefix="zenfdi-memory-") as tmp:
        path = Path(tmp) / "scenario.yaml"
        path.write_text(yaml.safe_dump(scenario(args.robots, args.rate, duration)))
        argv = [sys.executable, "-m", "zenfdi", "run", str(path), "--out", str(Path(tmp) / "out"), "--no-figures"]
        print("command: " + " ".join(argv[1:]))
        run = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        pids: dict[str, int] = {"orchestrator": run.pid}
        started = threading.Event()
        tail: list[str] = []

        def read() -> None:
            assert run.stdout is not None
            for line in run.stdout:
                tail[:] = [*tail[-20:], line.rstrip()]
                if spawned := re.search(r"orchestrator \| spawned (.*)", line):
                    pids.update((n, int(p)) for n, p in (item.split("=") for item in spawned.group(1).split()))
                if re.search(r"t = 0 at ", line):
                    started.set()

        threading.Thread(target=read, daemon=True).start()
        samples: dict[str, list[tuple[float, float]]] = {}
        try:
            if not started.wait(300):
                sys.exit("the run did not start within 300 s:\n" + "\n".join(tail))
            start = time.monotonic()
            while run.poll() is None:
                now = time.monotonic() - start
                for name, pid in list(pids.items()):
                    if (mb := rss_mb(pid)) is not None:
                        samples.setdefault(name, []).append((now, mb))
                time.sleep(args.every)
        except KeyboardInterrupt:
            run.terminate()
        run.wait()
    print(f"N = {args.robots} at {args.rate:g} Hz for {args.minutes:g} min; exit {run.returncode}")
    kinds: dict[str, list[str]] = {}
    for name in samples:
        kinds.setdefault(re.sub(r"-\d+$", "", name), []).append(name)
    for kind, names in kinds.items():
        slopes, firsts, lasts = [], [], []
        for name in names:
            points = np.array([p for p in samples[name] if p[0] >= WARM_UP_S])
            if len(points) < 3:
                continue
            slopes.append(np.polyfit(points[:, 0] / 60.0, points[:, 1], 1)[0])
            firsts.append(points[0, 1])
            lasts.append(points[-1, 1])
        if slopes:
            print(
                f"{kind:>12} ({len(slopes)}): RSS {np.median(firsts):.1f} -> {np.median(lasts):.1f} MB (median), "
                f"slope median {np.median(slopes):+.3f} MB/min, worst {max(slopes, key=abs):+.3f} MB/min"
            )


if __name__ == "__main__":
    main()
