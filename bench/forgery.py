"""Benchmark: the load of forged and flooded traffic a live run holds (issue 20). The same N-robot run
(default 25, with its default access control from `zenfdi acl`) twice, A/B in one invocation: clean, then
with an attacker holding robot 1's credentials who, for the whole run,

- forges alarms of 3 other observers, alarms at impossible times and sequence numbers, communication
  alarms of another observer, early final statistics and commands with an impossible sequence number,
  20 rounds a second;
- floods robot 1's estimate key with junk at up to ``--flood`` messages a second for ``--flood-seconds``.

It prints, for both runs, what the honest robots detected (who flagged each fault, the median delay),
their false alarms, and what the receivers dropped by cause, with the flood sent and counted.

    python bench/forgery.py                  # N = 25, 30 s, flood 10 000/s for 2 s
    python bench/forgery.py --flood 1000 --flood-seconds 26   # a flood for the whole run
"""

from __future__ import annotations

import argparse
import json
import os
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

from zenfdi.access import robot_user
from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
from zenfdi.deployment import read_acl
from zenfdi.orchestrator.run.status import START_LOG, wall_of
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import Header
from zenfdi.wire.keys import Keys

RUN = "forgery"


def scenario(robots: int, duration: float) -> dict:
    return {
        "name": f"forgery-{robots}",
        "duration": duration,
        "robots": {"count": robots, "placement": {"kind": "uniform_box", "center": [0.0, 0.0], "size": [4.0, 4.0]}},
        "graph": {"kind": "ring"},
        "plant": {"rate": 100.0},
        "agents": {"rate": 20.0},
        "task": {
            "centroid": {"kind": "sinusoid", "center": [0.0, 0.0], "velocity": [0.05, 0.0], "amplitude": [0.0, 0.5],
                         "omega": 0.157},
            "formation": [{"kind": "line", "spacing": 0.4, "direction": [0.0, 1.0]}],
        },
        "faults": [
            {"robot": robots // 2, "kind": "additive", "vector": [0.3, 0.3], "start": duration * 0.4},
            {"robot": 3, "kind": "stop", "start": duration * 0.6},
        ],
    }  # fmt: skip


def free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def attack(
    endpoint: str, login, dt: float, start_wall: float, end_wall: float, flood_rate: float, flood_s: float
) -> dict:
    keys, sent = Keys(RUN), {"forged": 0, "flood": 0}
    bus = ZenohBus.open(zenoh_config("client", connect=[endpoint], login=login), wait=30.0)
    for key in (keys.alarm(1), keys.link_alarm(1), keys.stats(1), keys.cmd(1)):
        bus.advertise(key, must_arrive=True)
    bus.advertise(keys.y(1))
    stop = threading.Event()

    def flood() -> None:
        begin = time.monotonic()
        while not stop.is_set() and time.monotonic() < begin + flood_s:
            bus.publish(keys.y(1), b"\xc1 junk")
            sent["flood"] += 1
            if sent["flood"] % 100 == 0:
                time.sleep(max(0.0, begin + sent["flood"] / flood_rate - time.monotonic()))

    while time.time() < start_wall + 2.0:
        time.sleep(0.01)
    flooder = threading.Thread(target=flood, daemon=True)
    flooder.start()
    while time.time() < end_wall - 1.5:
        tick = round((time.time() - start_wall) / dt)
        now = time.time()
        forged = [
            *(msg.AlarmChange(Header(o, tick + 1, tick * dt, now), 1, True, 9.0, 0.1) for o in (2, 4, 5)),
            msg.AlarmChange(Header(1, 1, -1000.0, now), 2, True, 9.0, 0.1),
            msg.AlarmChange(Header(1, tick + 1, (tick + 500) * dt, now), 2, True, 9.0, 0.1),
            msg.AlarmChange(Header(1, 2**64 - 1, tick * dt, now), 2, True, 9.0, 0.1),
        ]
        for change in forged:
            bus.publish(keys.alarm(1), msg.encode(change))
        link = msg.LinkAlarmChange(Header(3, tick, tick * dt, now), source=2, raised=True, age=9.0)
        bus.publish(keys.link_alarm(1), msg.encode(link))
        bus.publish(keys.cmd(1), msg.encode(msg.Command(Header(1, 2**64 - 1, tick * dt, now), np.zeros(2))))
        sent["forged"] += 8
        time.sleep(0.05)
    stop.set()
    flooder.join()
    bus.close()
    return sent


def one(path: Path, acl: Path, out: Path, attacked: bool, flood_rate: float, flood_s: float) -> tuple[dict, dict]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    process = subprocess.Popen(
        [sys.executable, "-m", "zenfdi", "run", str(path), "--acl", str(acl), "--listen", endpoint, "--out", str(out),
         "--no-figures", "--wait", "120"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    started = threading.Event()
    start_wall = [0.0]
    lines: list[str] = []

    def pump() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.append(line)
            if m := re.search(START_LOG, line):
                start_wall[0] = wall_of(m.group(1))
                started.set()

    threading.Thread(target=pump, daemon=True).start()
    sent: dict = {}
    if not started.wait(600):
        process.kill()
        raise SystemExit("no start:\n" + "".join(lines[-20:]))
    spec = yaml.safe_load(path.read_text())
    if attacked:
        login = read_acl(acl).login(robot_user(1))
        dt = 1.0 / spec["agents"]["rate"]
        sent = attack(endpoint, login, dt, start_wall[0], start_wall[0] + spec["duration"], flood_rate, flood_s)
    if process.wait(timeout=600) != 0:
        raise SystemExit("run failed:\n" + "".join(lines[-20:]))
    return json.loads((out / "summary.json").read_text()), sent


def report(label: str, summary: dict, sent: dict, flood_s: float) -> None:
    for fault in summary["faults"]:
        flagged = sorted(int(i) for i, t in fault["detected_by"].items() if t is not None)
        print(
            f"  {label}: robot {fault['robot']} {fault['kind']}: flagged by {len(flagged)} observers "
            f"{flagged}, median delay {fault['delay']['median'] or float('nan'):.2f} s",
        )
    print(
        f"  {label}: false alarms {len(summary['false_alarms'])}, communication alarms {summary['link_alarms_total']}"
    )
    dropped = summary["dropped"]
    print(f"  {label}: recorder dropped {dropped['recorder']['by_cause']}")
    print(f"  {label}: plant dropped {dropped['plant']['by_cause'] if dropped['plant'] else None}")
    y_counted = {
        r: sum(v for k, v in d["by_cause"].items() if k.startswith("y: ")) for r, d in dropped["agents"].items()
    }
    busy = {r: n for r, n in y_counted.items() if n}
    if sent:
        print(
            f"  {label}: forged {sent['forged']} messages; flood {sent['flood']} junk estimates "
            f"(for {flood_s:g} s), dropped and counted by robots {busy}"
        )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--robots", type=int, default=25)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--flood", type=float, default=10_000.0, help="junk estimates a second at most")
    parser.add_argument("--flood-seconds", type=float, default=2.0, help="s the flood lasts, from t = 2 s")
    args = parser.parse_args()
    print(describe())
    with tempfile.TemporaryDirectory(prefix="zenfdi-forgery-") as folder:
        path = Path(folder) / "scenario.yaml"
        path.write_text(yaml.safe_dump(scenario(args.robots, args.duration)))
        acl = Path(folder) / "acl"
        subprocess.run(
            [sys.executable, "-m", "zenfdi", "acl", str(path), "--run-id", RUN, "--out", str(acl)],
            check=True, capture_output=True,
        )  # fmt: skip
        for label, attacked in (("clean", False), ("attacked", True)):
            summary, sent = one(path, acl, Path(folder) / f"out-{label}", attacked, args.flood, args.flood_seconds)
            print(f"N = {args.robots}, {args.duration:g} s, {label}:", flush=True)
            report(label, summary, sent, args.flood_seconds)


if __name__ == "__main__":
    main()
