"""Benchmark: how long a stop takes. SIGINT (or SIGTERM) to the orchestrator of a ``zenfdi run`` at
three moments of the run, and the wall time until it has exited and until every process it spawned is
gone (issue 20: within 1 s at N = 5, within 3 s at N = 100).

    python bench/stop.py                        # N = 5 and N = 100, SIGINT, each moment twice
    python bench/stop.py --robots 5 --repeat 5 --signal TERM

Moments: ``start-up`` (as soon as the children are spawned, before t = 0), ``middle`` (2 s of run time
in), ``final write`` (once the run's duration has passed, while the orchestrator collects the final
statistics and writes the results). A run is started with ``--no-figures`` on a fault-free ring.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml
from machine import describe

from zenfdi.orchestrator.run.status import START_LOG, wall_of

MOMENTS = ("start-up", "middle", "final write")


def scenario(robots: int, duration: float) -> dict:
    return {
        "name": f"stop-{robots}",
        "duration": duration,
        "robots": {"count": robots, "placement": {"kind": "uniform_box", "center": [0.0, 0.0], "size": [2.0, 2.0]}},
        "graph": {"kind": "ring"},
        "plant": {"rate": 100.0 if robots <= 10 else 20.0},
        "agents": {"rate": 50.0 if robots <= 10 else 10.0},
        "task": {"centroid": {"kind": "constant", "position": [0.0, 0.0]},
                 "formation": [{"kind": "line", "spacing": 0.4, "direction": [0.0, 1.0]}]},
        "faults": [],
    }  # fmt: skip


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def one(path: Path, out: Path, moment: str, sig: int, duration: float) -> tuple[float, float, bool]:
    """(s to the orchestrator's exit, s until every child is gone, whether the run reported the signal)."""
    process = subprocess.Popen(
        [sys.executable, "-m", "zenfdi", "run", str(path), "--out", str(out), "--no-figures", "--force"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    lines: list[str] = []
    events = {name: threading.Event() for name in ("spawned", "start")}
    children: list[int] = []
    start_wall = [0.0]

    def pump() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.append(line)
            if m := re.search(r"spawned (.*)", line):
                children.extend(int(item.split("=")[1]) for item in m.group(1).split())
                events["spawned"].set()
            if m := re.search(START_LOG, line):
                start_wall[0] = wall_of(m.group(1))
                events["start"].set()

    threading.Thread(target=pump, daemon=True).start()
    if not events["spawned"].wait(300):
        process.kill()
        raise SystemExit("no children spawned:\n" + "".join(lines[-20:]))
    if moment != "start-up":
        if not events["start"].wait(300):
            process.kill()
            raise SystemExit("no start:\n" + "".join(lines[-20:]))
        at = start_wall[0] + (2.0 if moment == "middle" else duration + 0.25)
        time.sleep(max(0.0, at - time.time()))
    sent = time.monotonic()
    process.send_signal(sig)
    process.wait(timeout=120)
    exited = time.monotonic() - sent
    while any(alive(pid) for pid in children) and time.monotonic() - sent < 60:
        time.sleep(0.005)
    gone = time.monotonic() - sent
    name = signal.Signals(sig).name
    reported = moment == "final write" or any(name in line or "before the start" in line for line in lines)
    return exited, gone, reported


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--robots", type=int, nargs="+", default=[5, 100])
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--signal", choices=("INT", "TERM"), default="INT")
    parser.add_argument("--duration", type=float, default=6.0)
    args = parser.parse_args()
    sig = getattr(signal, f"SIG{args.signal}")
    print(describe())
    with tempfile.TemporaryDirectory(prefix="zenfdi-stop-") as folder:
        for robots in args.robots:
            path = Path(folder) / f"stop-{robots}.yaml"
            path.write_text(yaml.safe_dump(scenario(robots, args.duration)))
            for moment in MOMENTS:
                exits, gones, acted = [], [], 0
                for k in range(args.repeat):
                    exited, gone, reported = one(path, Path(folder) / f"out-{robots}-{k}", moment, sig, args.duration)
                    exits.append(exited)
                    gones.append(gone)
                    acted += reported
                print(
                    f"N = {robots:3d}  SIG{args.signal} at {moment:11s}: orchestrator exited in "
                    f"median {statistics.median(exits):.2f} s (max {max(exits):.2f}), every process gone in "
                    f"median {statistics.median(gones):.2f} s (max {max(gones):.2f}); acted on {acted}/{args.repeat}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
