"""Benchmark: the emulator on this machine (real processes, real Zenoh).

    python bench/emulator.py                      # N=5 at 50 Hz, then N=50 at 10 Hz
    python bench/emulator.py --case 5:50 --case 30:10 --duration 20

For each case (robots:agent rate) it runs a fault-free scenario on an undirected ring through
``zenfdi run`` and prints, first the machine (cores, CPU model), date, commit and command, then per run:

- launch -> t = 0: from starting the command to the run's t = 0 (its start message's start_wall,
  which includes ``emulator.start_delay``), and the CPU each process had used by then;
- steady CPU by process type (the orchestrator, which is the router and the recorder; the plant; the
  agents; a launcher if there is one), sampled from /proc between t = 3 s and 1 s before the end;
- from the run's summary.json: missed-tick fraction (mean and worst agent), y transport latency
  publish -> receipt (median of the links' p50, median and worst link's p99), y age at use publish ->
  the tick that uses it, agent CPU per tick (median agent's p50/p99) and total CPU in cores (all
  children + orchestrator, over the command's wall time, start-up included).

    python bench/emulator.py --case 100:10 --duration 20 --repeat 3 --set emulator.tick_phase=aligned
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import psutil
import yaml

from zenfdi.orchestrator.results.summary import read_summary
from zenfdi.orchestrator.run.status import START_LOG, wall_of

WARMUP_S = 3.0  # s after t = 0 before the steady CPU window opens
END_MARGIN_S = 1.0  # s before the end of the run where it closes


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


@dataclass
class Watched:
    """What the bench reads from the run's output while it runs: the children's PIDs and t = 0."""

    pids: dict[str, int] = field(default_factory=dict)
    start_wall: float | None = None
    lines: list[str] = field(default_factory=list)
    started: threading.Event = field(default_factory=threading.Event)


def watch_output(process: subprocess.Popen[str], watched: Watched) -> None:
    if process.stdout is None:
        return
    for raw in process.stdout:
        line = raw.rstrip("\n")
        watched.lines.append(line)
        if spawned := re.search(r"orchestrator \| spawned (.*)", line):
            watched.pids = {name: int(pid) for name, pid in (item.split("=") for item in spawned.group(1).split())}
        elif zero := re.search(START_LOG, line):
            watched.start_wall = wall_of(zero.group(1))
            watched.started.set()
    watched.started.set()


def launch(argv: list[str]) -> tuple[subprocess.Popen[str], Watched, threading.Thread]:
    """Start ``zenfdi run`` and wait (10 min at most) until its output says t = 0, or it ends."""
    process = subprocess.Popen(
        argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    watched = Watched()
    reader = threading.Thread(target=watch_output, args=(process, watched), daemon=True)
    reader.start()
    watched.started.wait(timeout=600)
    return process, watched, reader


def kind_of(name: str) -> str:
    return "agents" if name.startswith("agent-") else name


def cpu_seconds(pids: dict[str, int]) -> dict[str, float]:
    """CPU (user + system, s) of each named process so far; the ones gone are left out."""
    out = {}
    for name, pid in pids.items():
        try:
            times = psutil.Process(pid).cpu_times()
        except psutil.Error:
            continue
        out[name] = times.user + times.system
    return out


def by_kind(seconds: dict[str, float]) -> dict[str, float]:
    kinds: dict[str, float] = {}
    for name, value in seconds.items():
        kinds[kind_of(name)] = kinds.get(kind_of(name), 0.0) + value
    return kinds


def run_case(robots: int, rate: float, duration: float, settings: list[str], listen: str | None = None) -> None:
    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-") as tmp:
        path = Path(tmp) / "scenario.yaml"
        spec = scenario(robots, rate, duration)
        path.write_text(yaml.safe_dump(spec))
        out = Path(tmp) / "out"
        sets = [arg for setting in settings for arg in ("--set", setting)]
        argv = [sys.executable, "-m", "zenfdi", "run", str(path), "--out", str(out), "--wait", "300", *sets]
        argv.append("--no-figures")
        if listen is not None:
            argv += ["--listen", listen.replace("{tmp}", tmp)]
        load = os.getloadavg()[0]
        launched = time.time()
        process, watched, reader = launch(argv)
        steady: dict[str, float] = {}
        startup_cpu: dict[str, float] = {}
        window = 0.0
        if watched.start_wall is not None:
            pids = {"orchestrator": process.pid, **watched.pids}
            pids.update({f"launcher-{pid}": pid for pid in launchers_of(process.pid, watched.pids)})
            time.sleep(max(0.0, watched.start_wall - time.time()))
            startup_cpu = cpu_seconds(pids)  # at t = 0: what the start-up took
            warmup = min(WARMUP_S, duration / 4)
            time.sleep(warmup)
            first, t0 = cpu_seconds(pids), time.monotonic()
            time.sleep(max(0.0, duration - warmup - END_MARGIN_S))
            last, window = cpu_seconds(pids), time.monotonic() - t0
            steady = {name: (last[name] - first[name]) / window for name in last if name in first}
        code = process.wait(timeout=duration + 600)
        reader.join(timeout=5)
        if code != 0 or watched.start_wall is None:
            print(f"N={robots} at {rate:g} Hz: run failed ({code}): " + "\n".join(watched.lines[-15:]))
            return
        summary = read_summary(out / "summary.json")
    loops = [a.loop for a in summary.agents.values() if a.loop is not None]
    missed = [loop.missed / max(1, loop.scheduled) for loop in loops]
    links = [link for link in summary.network.links.values() if link.latency_s and link.age_s]
    lat50 = statistics.median(link.latency_s.p50 or 0.0 for link in links if link.latency_s) * 1e3
    lat99_median = statistics.median(link.latency_s.p99 or 0.0 for link in links if link.latency_s) * 1e3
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
        f"{timing.wall_s:.1f} s wall, load average {load:.2f} before:"
    )
    print(f"  launch -> t = 0: {watched.start_wall - launched:.2f} s (start_delay included)")
    agent_startup = [v for k, v in startup_cpu.items() if k.startswith("agent-")]
    if agent_startup:
        kinds = by_kind(startup_cpu)
        print(
            f"  start-up CPU to t = 0: per agent median {statistics.median(agent_startup):.2f} s, "
            + ", ".join(f"{kind} {value:.2f} s" for kind, value in sorted(kinds.items()))
        )
    if steady:
        kinds = by_kind(steady)
        agent_steady = [v for k, v in steady.items() if k.startswith("agent-")]
        print(
            f"  steady CPU over {window:.0f} s: total {sum(steady.values()):.3f} cores; "
            + ", ".join(f"{kind} {value:.3f}" for kind, value in sorted(kinds.items()))
            + (f"; per agent median {1e3 * statistics.median(agent_steady):.1f} millicores" if agent_steady else "")
        )
    print(f"  missed ticks: mean {100 * statistics.mean(missed):.3f} %, worst agent {100 * max(missed):.3f} %")
    print(
        f"  y latency publish->receipt: p50 {lat50:.2f} ms, p99 median link {lat99_median:.2f} ms, "
        f"worst link {lat99:.2f} ms; delivered {100 * delivered:.2f} %"
    )
    print(f"  y age at use: p50 {age50:.2f} ms, worst link p99 {age99:.2f} ms (agent period {1e3 / rate:.0f} ms)")
    print(
        f"  agent CPU per tick: p50 {cpu50:.3f} ms, p99 {cpu99:.3f} ms; total CPU {cores:.2f} cores "
        f"(children + orchestrator over the whole command, start-up included)"
    )
    print(
        f"  false alarms: {len(summary.false_alarms)}; communication alarms: {summary.link_alarm_count} "
        "(a Y or pose older than the age bound at use)"
    )


def launchers_of(orchestrator: int, children: dict[str, int]) -> list[int]:
    """The orchestrator's own children that are not a named one (a launcher the agents are forked from)."""
    named = set(children.values())
    try:
        return [p.pid for p in psutil.Process(orchestrator).children() if p.pid not in named]
    except psutil.Error:
        return []


def machine() -> str:
    model = "unknown CPU"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    describe = ["git", "describe", "--always", "--dirty"]
    commit = subprocess.run(describe, capture_output=True, text=True, check=False, cwd=Path(__file__).parent).stdout
    commit = commit.strip()
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    return f"{os.cpu_count()} cores, {model}; {when}; commit {commit or '?'}; python {platform.python_version()}"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", action="append", help="ROBOTS:RATE_HZ (repeatable)")
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--repeat", type=int, default=1, help="runs of each case")
    parser.add_argument("--set", action="append", default=[], help="KEY=VALUE handed to zenfdi run --set")
    parser.add_argument(
        "--listen", help="the router's endpoint, handed to zenfdi run; {tmp} is the run's temporary folder"
    )
    args = parser.parse_args()
    print(f"machine: {machine()}")
    print(f"command: {' '.join(['python', *sys.argv])}")
    for case in args.case or ["5:50", "50:10"]:
        robots, rate = case.split(":")
        for _ in range(args.repeat):
            run_case(int(robots), float(rate), args.duration, args.set, args.listen)


if __name__ == "__main__":
    main()
