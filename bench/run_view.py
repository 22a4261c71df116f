"""Benchmark: what run.mcap and the live view cost, A/B in one invocation (feature off, then on).

    python bench/run_view.py                                  # everything below, default sizes
    python bench/run_view.py --only record --case 5:50 --case 100:10 --duration 20
    python bench/run_view.py --only live --case 5:50
    python bench/run_view.py --only export                    # zenfdi export of the 60 s paper run
    python bench/run_view.py --only size --hour 3600          # run.mcap of the paper run, of N = 10 for an hour
    python bench/run_view.py --only encode                    # a residual message: JSON against protobuf

- record: for each case (robots:agent rate), an emulator run (``zenfdi run``, real processes and Zenoh,
  the fault-free ring of bench/emulator.py) with ``--no-mcap`` and one without; the run's CPU is the
  summary's (children + orchestrator over the whole command); the recording's cost is the difference of
  the orchestrator's CPU (the only process that records), as a share of the run's CPU without it.
- live: the same with ``--live 0`` and one viewer in this process subscribed to every channel, reading
  and decoding nothing, against a run without ``--live`` (both record run.mcap).
- export: ``zenfdi export`` (in process) of a lockstep paper run's folder: wall and CPU time.
- size: run.mcap of the 60 s paper run (lockstep); of N = 10 at 50 Hz (plant 200 Hz) for ``--hour`` s,
  lockstep (the channels and rates are the emulator's), and of the same for 300 s, to say how it grows.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from emulator import scenario
from machine import describe

from zenfdi.orchestrator.results.summary import read_summary

ROOT = Path(__file__).resolve().parent.parent


def viewer(url: str, stop: threading.Event, counts: dict[str, int]) -> None:
    """One Foxglove viewer: subscribes to everything, reads every frame, decodes nothing."""
    from websockets.sync.client import connect

    with contextlib.suppress(Exception), connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        subscribed = False
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(frame, bytes):
                counts["frames"] = counts.get("frames", 0) + 1
                counts["bytes"] = counts.get("bytes", 0) + len(frame)
                continue
            message = json.loads(frame)
            if message.get("op") == "advertise" and not subscribed:
                channels = [c["id"] for c in message["channels"]]
                subs = [{"id": n, "channelId": c} for n, c in enumerate(channels)]
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                subscribed = True


def emulator_run(robots: int, rate: float, duration: float, extra: list[str], watch_live: bool) -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-fox-") as tmp:
        path = Path(tmp) / "scenario.yaml"
        path.write_text(yaml.safe_dump(scenario(robots, rate, duration)))
        out = Path(tmp) / "out"
        argv = [sys.executable, "-m", "zenfdi", "run", str(path), "--out", str(out), "--wait", "300", "--no-figures"]
        process = subprocess.Popen(
            [*argv, *extra], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        stop, counts, lines = threading.Event(), {}, []
        viewers: list[threading.Thread] = []
        assert process.stdout is not None
        for raw in process.stdout:
            lines.append(raw.rstrip("\n"))
            if watch_live and (found := re.search(r"live view: (ws://\S+)", raw)):
                thread = threading.Thread(target=viewer, args=(found.group(1), stop, counts), daemon=True)
                thread.start()
                viewers.append(thread)
        code = process.wait()
        stop.set()
        for thread in viewers:
            thread.join(timeout=5)
        if code != 0:
            raise SystemExit(f"run failed ({code}):\n" + "\n".join(lines[-15:]))
        summary = read_summary(out / "summary.json")
        size = (out / "run.mcap").stat().st_size if (out / "run.mcap").exists() else 0
        view_cpu, live_dropped = 0.0, 0
        if size:
            from mcap.reader import make_reader

            with (out / "run.mcap").open("rb") as stream:
                for record in make_reader(stream).iter_metadata():
                    if record.name == "summary":
                        view_cpu = float(record.metadata.get("view_cpu_s", 0.0))
                        live_dropped = int(record.metadata.get("live_dropped", 0))
    timing = summary.timing
    assert timing is not None
    return {
        "total": timing.cpu_s.children + timing.cpu_s.orchestrator,
        "orchestrator": timing.cpu_s.orchestrator,
        "missed": 100 * (timing.missed_tick_fraction or 0.0),
        "mcap_mb": size / 1e6,
        "view_cpu": view_cpu,
        "live_dropped": live_dropped,
        "frames": counts.get("frames", 0),
        "viewer_mb": counts.get("bytes", 0) / 1e6,
    }


def line(label: str, r: dict[str, float]) -> str:
    return (
        f"    {label:<22} run CPU {r['total']:7.2f} s, orchestrator {r['orchestrator']:6.2f} s, "
        f"missed ticks {r['missed']:.3f} %, run.mcap {r['mcap_mb']:.1f} MB"
        + (f" (the view's own CPU {r['view_cpu']:.2f} s)" if r["view_cpu"] else "")
        + (f", viewer got {r['frames']} frames ({r['viewer_mb']:.1f} MB)" if r["frames"] else "")
        + (f", {r['live_dropped']} dropped in the live queue" if r["frames"] else "")
    )


def ab(robots: int, rate: float, duration: float, off: list[str], on: list[str], what: str, live: bool) -> None:
    print(f"  N = {robots} at {rate:g} Hz, {duration:g} s: {what}")
    a = emulator_run(robots, rate, duration, off, watch_live=False)
    print(line("off", a))
    b = emulator_run(robots, rate, duration, on, watch_live=live)
    print(line("on", b))
    cost = b["orchestrator"] - a["orchestrator"]
    print(
        f"    cost: orchestrator +{cost:.2f} s CPU = {100 * cost / a['total']:.1f} % of the run's CPU "
        f"({cost / duration:.3f} cores); whole run {100 * (b['total'] - a['total']) / a['total']:+.1f} % (noisier)"
    )
    if b["view_cpu"] and not live:
        print(f"    the view's own CPU (thread time in it): {100 * b['view_cpu'] / a['total']:.1f} % of the run's CPU")


def lockstep(overrides: dict, out: Path, mcap: bool = True) -> float:
    from zenfdi.orchestrator.lockstep.runner import simulate
    from zenfdi.scenario import read_yaml, scenario_from_dict, set_dotted

    data = read_yaml(ROOT / "configs" / "paper-simulation.yaml")
    for key, value in overrides.items():
        data = set_dotted(data, key.replace("__", "."), value)
    started = time.process_time()
    simulate(scenario_from_dict(data, base_dir=ROOT / "configs"), out, figures=False, mcap=mcap)
    return time.process_time() - started


def bench_export() -> None:
    from zenfdi.orchestrator.foxglove.export import export

    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-fox-") as tmp:
        folder = Path(tmp) / "paper"
        lockstep({}, folder)
        (folder / "run.mcap").unlink()
        for attempt in range(3):
            wall, cpu = time.perf_counter(), time.process_time()
            export(folder)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            size = (folder / "run.mcap").stat().st_size / 1e6
            print(
                f"  export of the 60 s paper run, try {attempt + 1}: {wall:.2f} s wall, {cpu:.2f} s CPU, {size:.1f} MB"
            )
            (folder / "run.mcap").unlink()


def bench_size(hour: float) -> None:
    ring = {"robots__count": 10, "graph": {"kind": "ring"}, "faults": [], "robots__placement__size": [3.0, 3.0]}
    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-fox-") as tmp:
        cpu = lockstep({}, Path(tmp) / "paper")
        size = (Path(tmp) / "paper" / "run.mcap").stat().st_size / 1e6
        off = lockstep({}, Path(tmp) / "paper-off", mcap=False)
        print(f"  60 s paper run (lockstep): run.mcap {size:.2f} MB; the run {cpu:.1f} s CPU, {off:.1f} s without it")
        for duration in (300.0, hour):
            folder = Path(tmp) / f"ring-{duration:g}"
            cpu = lockstep({**ring, "duration": duration}, folder)
            size = (folder / "run.mcap").stat().st_size / 1e6
            traces = sum(p.stat().st_size for p in (folder / "traces").glob("*.npz")) / 1e6
            print(
                f"  N = 10 ring at 50 Hz (plant 200 Hz), {duration:g} s (lockstep): run.mcap {size:.1f} MB "
                f"({size / duration * 3600:.0f} MB an hour at this rate), traces {traces:.1f} MB; {cpu:.0f} s CPU"
            )


def bench_encode() -> None:
    """One observer's residual message at N = 100, JSON (the issue's default) against zenfdi.Residuals."""
    import numpy as np

    from zenfdi.orchestrator.foxglove import proto

    rng = np.random.default_rng(0)
    residual, threshold = rng.random(100), rng.random(100)
    count = 5000
    started = time.perf_counter()
    for n in range(count):
        json.dumps({"t": n * 0.1, "observer": 1, "residual": residual.tolist(), "threshold": threshold.tolist()})
    as_json = (time.perf_counter() - started) / count
    started = time.perf_counter()
    for n in range(count):
        proto.residuals(n * 0.1, 1, residual.astype("<f4"), threshold.astype("<f4"))
    as_proto = (time.perf_counter() - started) / count
    print(
        f"  residual message, N = 100: JSON {1e6 * as_json:.0f} us, protobuf {1e6 * as_proto:.1f} us (float32 cast in)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", choices=("record", "live", "export", "size", "encode"), action="append")
    parser.add_argument("--case", action="append", help="robots:agent rate (default 5:50 and 100:10)")
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--hour", type=float, default=3600.0, help="s of the long N = 10 run")
    args = parser.parse_args()
    only = set(args.only or ("encode", "record", "live", "export", "size"))
    cases = [tuple(map(float, c.split(":"))) for c in (args.case or ["5:50", "100:10"])]
    print(describe())
    print("$ python bench/run_view.py " + " ".join(sys.argv[1:]))
    if "encode" in only:
        bench_encode()
    for robots, rate in cases:
        if "record" in only:
            ab(int(robots), rate, args.duration, ["--no-mcap"], [], "recording run.mcap", live=False)
        if "live" in only:
            ab(int(robots), rate, args.duration, [], ["--live", "0"], "live server, one viewer on everything", True)
    if "export" in only:
        bench_export()
    if "size" in only:
        bench_size(args.hour)


if __name__ == "__main__":
    main()
