"""Benchmark: what access control costs, ACL on and off side by side in one run.

    python bench/acl.py                         # N=5 at 50 Hz, then N=50 at 10 Hz, 30 s runs, off/on twice
    python bench/acl.py --case 5:50 --duration 20 --repeat 1 --round-trip 0

Each case (robots:agent rate) runs the fault-free scenario of bench/emulator.py through ``zenfdi run``
with ``--no-acl`` and with the default (usrpwd + access control generated from the graph, fresh
credentials), alternating off, on, off, on, ... so that drifts of the machine's load hit both alike.
From each run it reads the start-up time (launch to every process ready, from the orchestrator's log)
and, from its summary.json: y transport latency publish -> receipt (median of the links'
p50, worst link's p99), agent CPU per tick (median agent's p50), the orchestrator's CPU (it is the
router: every message goes through it, so that is where the ACL is evaluated), the total CPU in cores
(children + orchestrator over the run's wall time) and missed ticks; then the medians of the repeats
beside every run's figure, whose spread shows what the machine's noise is.

Then the router alone, where the noise of 50 processes on 2 cores does not drown it: a round trip
robot 1 -> router -> robot 2 (which echoes) -> router -> robot 3 at 500 msg/s through a ``zenfdi
router`` with and without the paper scenario's access control, and the router's CPU.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import yaml
from emulator import scenario  # bench/emulator.py: the same scenarios as the emulator benchmark

from zenfdi.orchestrator.results.summary import read_summary


@dataclass(frozen=True)
class Figures:
    startup_s: float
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
    declared = re.search(r"every process declared its liveliness ([0-9.]+) s after launch", done.stderr)
    return Figures(
        startup_s=float(declared.group(1)) if declared else float("nan"),
        latency_p50_ms=statistics.median(p.p50 or 0.0 for p in links) * 1e3,
        latency_p99_ms=max(p.p99 or 0.0 for p in links) * 1e3,
        agent_cpu_ms=statistics.median(loop.cpu_per_step_s.p50 or 0.0 for loop in loops) * 1e3,
        router_cpu_cores=timing.cpu_s.orchestrator / timing.wall_s,
        total_cpu_cores=(timing.cpu_s.children + timing.cpu_s.orchestrator) / timing.wall_s,
        missed_percent=100 * (timing.missed_tick_fraction or 0.0),
    )


ROWS = (
    ("start-up, launch to all ready (s)", "startup_s", "{:.1f}"),
    ("y latency p50 (ms)", "latency_p50_ms", "{:.3f}"),
    ("y latency worst p99 (ms)", "latency_p99_ms", "{:.2f}"),
    ("agent CPU per tick p50 (ms)", "agent_cpu_ms", "{:.3f}"),
    ("orchestrator+router CPU (cores)", "router_cpu_cores", "{:.4f}"),
    ("total CPU (cores)", "total_cpu_cores", "{:.3f}"),
    ("missed ticks (%)", "missed_percent", "{:.3f}"),
)


def report(robots: int, rate: float, duration: float, off: list[Figures], on: list[Figures]) -> None:
    """Medians of the repeats, side by side, and every run's figure (the spread is the noise)."""
    print(f"N={robots} agents at {rate:g} Hz, {duration:g} s runs, {len(off)} off / {len(on)} on:")
    print(f"  {'':32} {'off':>8} {'on':>8} {'on-off':>8}   each run: off | on")
    for label, name, fmt in ROWS:
        a = statistics.median(getattr(f, name) for f in off)
        b = statistics.median(getattr(f, name) for f in on)
        runs = " ".join(fmt.format(getattr(f, name)) for f in off) + " | "
        runs += " ".join(fmt.format(getattr(f, name)) for f in on)
        print(f"  {label:32} {fmt.format(a):>8} {fmt.format(b):>8} {fmt.format(b - a):>8}   {runs}")


ROUND_TRIP_SCENARIO = Path(__file__).resolve().parent.parent / "configs" / "paper-simulation.yaml"
ROUND_TRIP_RATE = 500.0  # msg/s sent by robot 1: 1000 routed per second, each through the rules


def echo(endpoint: str, acl_dir: str) -> None:
    """``--echo``: robot 2 sends every Y_1 it gets straight back as its own Y_2 (1 -> 2 and 2 -> 3 are arcs)."""
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
    from zenfdi.deployment import read_acl
    from zenfdi.wire.keys import Keys

    keys = Keys("rtt")
    login = read_acl(Path(acl_dir)).login("robot-2") if acl_dir else None
    with ZenohBus.open(zenoh_config("client", connect=[endpoint], login=login)) as bus:
        bus.advertise(keys.y(2))
        bus.session.declare_subscriber(keys.y(1), lambda sample: bus.publish(keys.y(2), sample.payload.to_bytes()))
        print("ready", flush=True)
        sys.stdin.read()  # until the benchmark closes our stdin


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def round_trip(acl: bool, seconds: float, rate: float) -> tuple[list[float], float]:
    """Robot 1 -> router -> robot 2 (echo) -> router -> robot 3, through a ``zenfdi router`` with or
    without the access control of the paper scenario: every round trip (s) and the router's CPU (cores)."""
    from zenfdi.access import Mesh
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
    from zenfdi.deployment import write_acl
    from zenfdi.endpoints import loopback_endpoint
    from zenfdi.scenario import load_scenario
    from zenfdi.wire.keys import Keys

    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-rtt-") as tmp:
        folder = write_acl(Path(tmp) / "acl", load_scenario(ROUND_TRIP_SCENARIO), "rtt", Mesh())
        keys, endpoint = Keys("rtt"), loopback_endpoint()
        policing = ["--acl", str(folder.path)] if acl else []
        router = subprocess.Popen(
            [sys.executable, "-m", "zenfdi", "router", "--listen", endpoint, *policing],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        echoer = subprocess.Popen(
            [sys.executable, __file__, "--echo", endpoint, str(folder.path) if acl else ""],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            assert router.stdout is not None and echoer.stdout is not None
            router.stdout.readline()  # router | listening on ...
            login1, login3 = (folder.login("robot-1"), folder.login("robot-3")) if acl else (None, None)
            with (
                ZenohBus.open(zenoh_config("client", connect=[endpoint], login=login1)) as robot1,
                ZenohBus.open(zenoh_config("client", connect=[endpoint], login=login3)) as robot3,
            ):
                echoed = robot3.subscribe(keys.y(2), depth=100_000)
                robot1.advertise(keys.y(1))
                echoer.stdout.readline()  # ready
                while not echoed.drain():  # until the loop is closed: declarations have gone round
                    robot1.publish(keys.y(1), struct.pack("d", time.time()))
                    time.sleep(0.05)
                before, began = cpu_seconds(router.pid), time.time()
                sent = 0
                while time.time() < began + seconds:
                    robot1.publish(keys.y(1), struct.pack("d", time.time()))
                    sent += 1
                    time.sleep(max(0.0, began + sent / rate - time.time()))
                time.sleep(0.2)
                cores = (cpu_seconds(router.pid) - before) / (time.time() - began)
                trips = [received - struct.unpack("d", payload)[0] for _, payload, received in echoed.drain()]
        finally:
            for process in (echoer, router):
                if process.stdin is not None:
                    process.stdin.close()
                process.terminate()
                process.wait(timeout=10)
    return trips, cores


def report_round_trips(seconds: float, rate: float, repeat: int) -> None:
    trips: dict[bool, list[float]] = {False: [], True: []}
    cores: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(repeat):
        for acl in (False, True):
            got, used = round_trip(acl, seconds, rate)
            trips[acl] += got
            cores[acl].append(used)
    print(f"the router alone: robot 1 -> robot 2 (echo) -> robot 3, {rate:g} msg/s, {repeat} x {seconds:g} s each:")
    print(f"  {'':32} {'off':>8} {'on':>8} {'on-off':>8}")
    for label, q in (("round trip p50 (ms)", 0.5), ("round trip p90 (ms)", 0.9)):
        a, b = (1e3 * statistics.quantiles(trips[acl], n=100)[round(100 * q) - 1] for acl in (False, True))
        print(f"  {label:32} {a:8.3f} {b:8.3f} {b - a:8.3f}")
    a, b = statistics.median(cores[False]), statistics.median(cores[True])
    each = " ".join(f"{c:.4f}" for c in cores[False]) + " | " + " ".join(f"{c:.4f}" for c in cores[True])
    print(f"  {'router CPU (cores)':32} {a:8.4f} {b:8.4f} {b - a:8.4f}   each run: off | on: {each}")


def main() -> None:
    if sys.argv[1:2] == ["--echo"]:
        echo(sys.argv[2], sys.argv[3])
        return
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", action="append", help="ROBOTS:RATE_HZ (repeatable)")
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--repeat", type=int, default=2, help="off/on pairs per case")
    parser.add_argument("--round-trip", type=float, default=10.0, help="s per round-trip measurement (0: none)")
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
    if args.round_trip > 0:
        report_round_trips(args.round_trip, ROUND_TRIP_RATE, max(args.repeat, 3))


if __name__ == "__main__":
    main()
